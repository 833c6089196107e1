"""The client against live servers (conftest.py): the same numbers as the
CLI, streaming order and window, retries after RESOURCE_EXHAUSTED,
deadlines, tokens over TLS, and bad input naming its field."""

from __future__ import annotations

import json
import threading
import time

import grpc
import numpy as np
import pytest

from conftest import TOKEN, TINY_MODEL, run_cli
from plpp_client import NO_RETRY, Client, Frame, PlppError, RetryPolicy, Sweep


@pytest.fixture
def client(server):
    with Client(server.grpc, timeout=60) as c:
        yield c


def test_model_info_and_health(client):
    info = client.model_info()
    assert info.backend == "ort"
    assert info.model_file == TINY_MODEL.name
    assert info.gdc_workers == 1
    assert info.stream_window >= 1
    assert client.health() == "SERVING"
    assert client.health(service="") == "SERVING"


def test_estimate_and_correct_equal_the_cli(client, server, frame_files, tmp_path):
    f = frame_files
    cli_depth = tmp_path / "depth.npy"
    run_cli(
        "estimate", "--left", str(f["left"]), "--right", str(f["right"]), "--calib", str(f["calib"]),
        "--out", str(cli_depth), "--model", str(TINY_MODEL), "--backend", "ort", "--intra-op-threads", "1",
    )
    want = np.load(cli_depth)
    r = client.estimate(f["left"], f["right"], f["calib"], request_id="py-cli-1")
    assert r.request_id == "py-cli-1"
    assert r.depth.dtype == np.float32 and r.depth.shape == want.shape == (370, 1226)
    assert r.corrected_depth is None  # no LiDAR, no GDC
    np.testing.assert_array_equal(r.depth, want)

    # GDC alone on the CLI's depth, 4 beams kept of the scan: the same map
    cli_corr = tmp_path / "corrected.npy"
    run_cli(
        "correct", "--depth", str(cli_depth), "--lidar", str(f["lidar"]), "--calib", str(f["calib"]),
        "--beams", "4", "--out", str(cli_corr),
    )
    c = client.correct(want, f["calib"], f["lidar"], simulate_beams=4, cloud=True)
    np.testing.assert_array_equal(c.corrected_depth, np.load(cli_corr))
    assert c.cloud.dtype == np.float32 and c.cloud.shape[1] == 3 and len(c.cloud) > 10_000
    assert c.cloud_frame == "lidar"

    # the self-check: the one `plpp correct --self-check` reports
    report = run_cli(
        "correct", "--depth", str(cli_depth), "--lidar", str(f["lidar"]), "--calib", str(f["calib"]),
        "--beams", "4", "--out", str(cli_corr), "--self-check",
    ).stderr
    lines = report.splitlines()
    want_check = json.loads("\n".join(lines[lines.index("{"):]))["self_check"]
    got_check = c.self_check
    assert got_check is not None and got_check.hold_out == want_check["hold_out"] == "column_blocks"
    assert len(got_check.bins) == len(want_check["bins"]) == 8
    for b, w in zip(got_check.bins, want_check["bins"]):
        assert (b.lo, b.hi, b.points, b.harm) == (w["lo"], w["hi"], w["points"], w["harm"])
        for k in ("stereo_median", "corrected_median", "change", "change_low", "change_high", "band_share", "pixel_change"):
            assert (getattr(b, k) is None) == (w[k] is None), (b.label, k)
            if w[k] is not None:
                assert getattr(b, k) == pytest.approx(w[k], rel=1e-12), (b.label, k)
    assert sum(b.change is not None for b in got_check.bins) >= 2
    assert c.timings.self_check_ms > 0
    with Client(client.target, client_tag="py-drive-1") as tagged:
        tagged.correct(want, f["calib"], f["lidar"], simulate_beams=4)
    assert 'client="py-drive-1"' in server.metrics()
    off = client.correct(want, f["calib"], f["lidar"], simulate_beams=4, self_check=False)
    assert off.self_check is None and off.timings.self_check_ms == 0
    np.testing.assert_array_equal(off.corrected_depth, c.corrected_depth)

    # the per-range statistics: those `plpp stats` prints for the same maps
    stats = json.loads(
        run_cli("stats", "--depth", str(cli_depth), "--lidar", str(f["lidar"]), "--calib", str(f["calib"]), "--json").stdout
    )
    e = client.estimate(f["left"], f["right"], f["calib"], lidar=f["lidar"], gdc=False)
    got = e.stats.stereo_vs_lidar
    assert got is not None and e.stats.corrected_vs_ground_truth is None
    assert [b.count for b in got.bins] == [b["count"] for b in stats["bins"]]
    assert got.all.count == stats["all"]["count"]
    for b, w in zip((*got.bins, got.all), (*stats["bins"], stats["all"])):
        for k in ("median", "mae", "bias"):
            if w[k] is None:
                assert getattr(b, k) is None
            else:
                assert getattr(b, k) == pytest.approx(w[k], rel=1e-9, abs=1e-12), (b.label, k)
    assert got.by_range()["10-20"].lo == 10


def test_stream_keeps_order_and_window(client, frame_files):
    f = frame_files
    n, window = 7, 2
    taken = []

    def frames():
        for i in range(n):
            taken.append(i)
            calib = f["calib"] if i != 4 else "P2: not a calibration\n"
            yield Frame(f["left"], f["right"], calib, tag=i)

    seen = []
    for r in client.stream(frames(), window=window, errors="yield"):
        # at most `window` frames taken and not yet answered
        assert len(taken) - len(seen) <= window, (len(taken), len(seen))
        seen.append(r)
    assert [r.tag for r in seen] == list(range(n))
    bad = seen[4]
    assert isinstance(bad, PlppError) and bad.code == grpc.StatusCode.INVALID_ARGUMENT
    assert bad.field.startswith("calib"), bad
    good = [r for i, r in enumerate(seen) if i != 4]
    assert len({r.request_id for r in good}) == n - 1
    for r in good[1:]:
        np.testing.assert_array_equal(r.depth, good[0].depth)

    # errors="raise" (the default) raises the failed frame's error in its place
    got = []
    with pytest.raises(PlppError) as e:
        for r in client.stream(frames(), window=window):
            got.append(r.tag)
    assert got == [0, 1, 2, 3] and e.value.tag == 4


def _concurrent(fn, n):
    out = [None] * n
    go = threading.Barrier(n)

    def run(i):
        go.wait()
        try:
            out[i] = fn()
        except Exception as e:  # PlppError expected; anything else fails below
            out[i] = e

    ts = [threading.Thread(target=run, args=(i,)) for i in range(n)]
    for t in ts:
        t.start()
    for t in ts:
        t.join()
    return out


def test_retries_after_resource_exhausted(overloaded, frame_files):
    f = frame_files
    with Client(overloaded.grpc, retry=NO_RETRY, timeout=60) as c:
        d = c.estimate(f["left"], f["right"], f["calib"]).depth
        # one GDC request at a time and none waiting: of 6 at once, most are refused
        results = _concurrent(lambda: c.correct(d, f["calib"], f["lidar"]), 6)
    assert not [r for r in results if isinstance(r, Exception) and not isinstance(r, PlppError)], results
    refused = [r for r in results if isinstance(r, PlppError)]
    assert refused, "the overloaded server refused nothing"
    for e in refused:
        assert e.code == grpc.StatusCode.RESOURCE_EXHAUSTED, e
        assert e.retry_after == 1.0  # the server's retry-after metadata
        assert e.attempts == 1

    events = []
    lock = threading.Lock()

    def on_retry(ev):
        with lock:
            events.append(ev)

    policy = RetryPolicy(max_attempts=20, initial_backoff=0.05, max_backoff=2.0)
    with Client(overloaded.grpc, retry=policy, on_retry=on_retry, timeout=120) as c:
        t0 = time.monotonic()
        results = _concurrent(lambda: c.correct(d, f["calib"], f["lidar"], simulate_beams=4), 6)
        elapsed = time.monotonic() - t0
    assert all(not isinstance(r, PlppError) for r in results), results
    assert len({r.corrected_depth.tobytes() for r in results}) == 1
    assert events, "no retry was needed"
    for ev in events:
        assert ev.error.code == grpc.StatusCode.RESOURCE_EXHAUSTED
        # the server's hint (1 s) is honoured, above the 0.05 s backoff
        assert 1.0 <= ev.delay <= 1.0 * (1 + policy.jitter), ev
    assert elapsed >= 1.0


def test_a_deadline_ends_the_call(overloaded, frame_files):
    f = frame_files
    with Client(overloaded.grpc, timeout=0.05) as c:
        t0 = time.monotonic()
        with pytest.raises(PlppError) as e:
            c.estimate(f["left"], f["right"], f["calib"], lidar=f["lidar"], simulate_beams=4)
        assert time.monotonic() - t0 < 2.0
    assert e.value.code == grpc.StatusCode.DEADLINE_EXCEEDED
    # a per-call timeout overrides the client's
    with Client(overloaded.grpc, timeout=0.05) as c:
        assert c.estimate(f["left"], f["right"], f["calib"], timeout=60).depth is not None


def test_tokens_over_tls(secured, tls_files, frame_files):
    cert, _ = tls_files
    f = frame_files
    kw = dict(tls=cert, tls_server_name="localhost", timeout=60)
    with Client(secured.grpc, **kw) as c:
        with pytest.raises(PlppError) as e:
            c.model_info()
        assert e.value.code == grpc.StatusCode.UNAUTHENTICATED
        with pytest.raises(PlppError) as e:
            c.estimate(f["left"], f["right"], f["calib"])
        assert e.value.code == grpc.StatusCode.UNAUTHENTICATED
        assert c.health() == "SERVING"  # probes stay open (--auth-health-open)
    with Client(secured.grpc, token="not-the-token-but-long-enough", **kw) as c:
        with pytest.raises(PlppError) as e:
            c.model_info()
        assert e.value.code == grpc.StatusCode.UNAUTHENTICATED
    with Client(secured.grpc, token=TOKEN, **kw) as c:
        assert c.model_info().backend == "ort"
        assert c.estimate(f["left"], f["right"], f["calib"]).depth.shape == (370, 1226)
    # plain text to a TLS port: no answer, UNAVAILABLE, not a hang
    with Client(secured.grpc, token=TOKEN, timeout=5, retry=NO_RETRY) as c:
        with pytest.raises(PlppError) as e:
            c.model_info()
        assert e.value.code in (grpc.StatusCode.UNAVAILABLE, grpc.StatusCode.DEADLINE_EXCEEDED)


def test_bad_input_names_the_field(client, frame_files):
    f = frame_files
    cases = [
        (dict(simulate_beams=3), "options.simulate_beams"),
        (dict(gdc_options={"no_such_option": 1}), "options.gdc_json"),
    ]
    for kw, field in cases:
        with pytest.raises(PlppError) as e:
            client.estimate(f["left"], f["right"], f["calib"], lidar=f["lidar"], **kw)
        assert e.value.code == grpc.StatusCode.INVALID_ARGUMENT, e.value
        assert e.value.field.startswith(field), e.value
        assert e.value.attempts == 1  # never retried
    with pytest.raises(PlppError) as e:
        client.estimate(b"not a png", f["right"], f["calib"])
    assert (e.value.code, e.value.field) == (grpc.StatusCode.INVALID_ARGUMENT, "left")
    # found before sending: an array of the wrong shape
    with pytest.raises(PlppError) as e:
        client.estimate(np.zeros((4, 4), np.uint8), f["right"], f["calib"])
    assert (e.value.code, e.value.field) == (grpc.StatusCode.INVALID_ARGUMENT, "left")
    with pytest.raises(TypeError):
        client.estimate(f["left"], f["right"], f["calib"], simulate_beam=4)


def test_sweeps_reach_the_server_and_a_bad_one_is_named(client, frame_files):
    f = frame_files
    scan = np.fromfile(f["lidar"], dtype="<f4").reshape(-1, 4)
    # The frame's own scan again, moved 1 m forward: a past sweep of a
    # car that drove 1 m.
    moved = np.eye(4)
    moved[0, 3] = -1.0
    past = Sweep(points=scan, transform=moved, time_lag=0.1)
    r = client.estimate(f["left"], f["right"], f["calib"], lidar=f["lidar"], simulate_beams=4, sweeps=[past])
    assert r.corrected_depth is not None
    mirror = np.eye(4)
    mirror[2, 2] = -1.0
    bad = Sweep(points=scan, transform=mirror, time_lag=0.1)
    with pytest.raises(PlppError) as e:
        client.estimate(f["left"], f["right"], f["calib"], lidar=f["lidar"], sweeps=[past, bad])
    assert (e.value.code, e.value.field) == (grpc.StatusCode.INVALID_ARGUMENT, "sweeps[1].transform")
    with pytest.raises(PlppError) as e:
        client.estimate(f["left"], f["right"], f["calib"], lidar=f["lidar"], sweeps=[Sweep(scan, np.eye(3), 0.1)])
    assert e.value.field == "sweeps[0].transform"

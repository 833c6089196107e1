"""The client against an in-process gRPC server made from the same stubs,
scripted to fail in given ways: deadlines on every call, which codes are
retried and how long the client waits, and a stream that loses its
connection. No plpp server needed."""

from __future__ import annotations

import random
import threading
import time
from concurrent import futures

import grpc
import numpy as np
import pytest

from plpp_client import Client, Frame, PlppError, RetryPolicy
from plpp_client._proto import plpp_pb2 as pb
from plpp_client._proto import plpp_pb2_grpc as pb_grpc
from plpp_client.errors import field_from_message


def depth_response(request_id: str, value: float = 1.0) -> pb.EstimateResponse:
    d = np.full((2, 3), value, np.float32)
    return pb.EstimateResponse(
        request_id=request_id,
        depth=pb.DepthMap(width=3, height=2, format=pb.DEPTH_FORMAT_FLOAT32, data=d.tobytes()),
    )


class Scripted(pb_grpc.PlppServicer):
    """Answers per a script: `failures` is a list of (code, metadata) the
    next Estimate calls fail with, then they succeed."""

    def __init__(self):
        self.lock = threading.Lock()
        self.failures = []
        self.calls = []  # (method, time_remaining)
        self.stream_drops = []  # answers to give before dropping each stream attempt
        self.stream_requests = []
        self.stream_silent = False  # read requests, never answer

    def _record(self, method, context):
        with self.lock:
            self.calls.append((method, context.time_remaining()))

    def Estimate(self, request, context):
        self._record("Estimate", context)
        with self.lock:
            fail = self.failures.pop(0) if self.failures else None
        if fail:
            code, md = fail
            context.set_trailing_metadata(md)
            context.abort(code, "scripted")
        return depth_response(request.request_id)

    def Correct(self, request, context):
        self._record("Correct", context)
        return pb.CorrectResponse(request_id=request.request_id)

    def GetModelInfo(self, request, context):
        self._record("GetModelInfo", context)
        return pb.ModelInfo(name="scripted", stream_window=3)

    def EstimateStream(self, request_iterator, context):
        with self.lock:
            drop_after = self.stream_drops.pop(0) if self.stream_drops else None
        for n, req in enumerate(request_iterator):
            if self.stream_silent:
                time.sleep(5)
                continue
            with self.lock:
                self.stream_requests.append(req.request_id)
            if drop_after is not None and n == drop_after:
                context.abort(grpc.StatusCode.UNAVAILABLE, "scripted drop")
            yield depth_response(req.request_id, float(len(self.stream_requests)))


@pytest.fixture
def scripted():
    server = grpc.server(futures.ThreadPoolExecutor(max_workers=8))
    svc = Scripted()
    pb_grpc.add_PlppServicer_to_server(svc, server)
    port = server.add_insecure_port("127.0.0.1:0")
    server.start()
    yield svc, f"127.0.0.1:{port}"
    server.stop(0)


FRAME = Frame(b"L", b"R", "P2: 1 0 0 0 0 1 0 0 0 0 1 0\n")


def test_every_call_has_a_deadline(scripted):
    svc, target = scripted
    with Client(target, timeout=7.5) as c:
        c.estimate_frame(FRAME)
        c.correct(np.ones((2, 2), np.float32), FRAME.calib, b"")
        c.model_info()
        c.estimate_frame(FRAME, timeout=2.0)
    methods = [m for m, _ in svc.calls]
    assert methods == ["Estimate", "Correct", "GetModelInfo", "Estimate"]
    for (_, left), bound in zip(svc.calls, [7.5, 7.5, 7.5, 2.0]):
        # grpc-timeout travels rounded: a few ms over is the same deadline
        assert left is not None and 0 < left <= bound + 0.05
    with pytest.raises(ValueError):
        Client(target, timeout=None)


def test_retry_waits_for_the_servers_hint(scripted):
    svc, target = scripted
    hint = (("retry-after", "0.3"),)
    svc.failures = [(grpc.StatusCode.RESOURCE_EXHAUSTED, hint)] * 2
    events = []
    policy = RetryPolicy(initial_backoff=0.01, jitter=0.5)
    with Client(target, retry=policy, on_retry=events.append, timeout=10) as c:
        t0 = time.monotonic()
        r = c.estimate_frame(FRAME)
        elapsed = time.monotonic() - t0
    assert r.depth.shape == (2, 3)
    assert [e.retry for e in events] == [1, 2]
    assert all(0.3 <= e.delay <= 0.45 and e.error.retry_after == 0.3 for e in events)
    assert elapsed >= 0.6
    assert len(svc.calls) == 3


def test_which_codes_are_retried(scripted):
    svc, target = scripted
    policy = RetryPolicy(initial_backoff=0.01, max_backoff=0.02)
    cases = [
        (grpc.StatusCode.UNAVAILABLE, (), 2),
        (grpc.StatusCode.INVALID_ARGUMENT, (("plpp-error-field", "calib: P2"),), 1),
        (grpc.StatusCode.INTERNAL, (), 1),
        # no hint: a size limit, not a full queue
        (grpc.StatusCode.RESOURCE_EXHAUSTED, (), 1),
        (grpc.StatusCode.DEADLINE_EXCEEDED, (), 1),
    ]
    for code, md, calls in cases:
        svc.calls.clear()
        svc.failures = [(code, md)]
        with Client(target, retry=policy, timeout=10) as c:
            if calls == 1:
                with pytest.raises(PlppError) as e:
                    c.estimate_frame(FRAME)
                assert e.value.code == code and e.value.attempts == 1
                if code == grpc.StatusCode.INVALID_ARGUMENT:
                    assert e.value.field == "calib: P2"  # the metadata, exactly
            else:
                c.estimate_frame(FRAME)
        assert len(svc.calls) == calls, code


def test_retries_stop_at_the_deadline(scripted):
    svc, target = scripted
    svc.failures = [(grpc.StatusCode.RESOURCE_EXHAUSTED, (("retry-after", "5"),))]
    with Client(target, timeout=1.0) as c:
        t0 = time.monotonic()
        with pytest.raises(PlppError) as e:
            c.estimate_frame(FRAME)
        assert time.monotonic() - t0 < 0.5  # no 5 s sleep past a 1 s deadline
    assert e.value.code == grpc.StatusCode.RESOURCE_EXHAUSTED and "deadline" in e.value.message
    svc.failures = [(grpc.StatusCode.UNAVAILABLE, ())] * 10
    policy = RetryPolicy(max_attempts=3, initial_backoff=0.01)
    with Client(target, retry=policy, timeout=10) as c:
        with pytest.raises(PlppError) as e:
            c.estimate_frame(FRAME)
    assert e.value.attempts == 3


def test_a_stream_that_loses_its_connection_resends_what_was_unanswered(scripted):
    svc, target = scripted
    svc.stream_drops = [3, 2]  # first attempt: 3 answers then UNAVAILABLE; second: 2
    events = []
    with Client(target, retry=RetryPolicy(initial_backoff=0.01), on_retry=events.append, timeout=10) as c:
        frames = [Frame(b"L", b"R", FRAME.calib, request_id=f"f{i}", tag=i) for i in range(8)]
        got = list(c.stream(frames, window=2))
    assert [r.tag for r in got] == list(range(8))
    assert [r.request_id for r in got] == [f"f{i}" for i in range(8)]
    assert [e.error.code for e in events] == [grpc.StatusCode.UNAVAILABLE] * 2
    # every frame answered once; the server saw the unanswered ones again
    assert set(svc.stream_requests) == {f"f{i}" for i in range(8)}
    assert len(svc.stream_requests) > 8


def test_a_stream_answer_that_never_comes_is_a_deadline(scripted):
    svc, target = scripted
    svc.stream_silent = True
    with Client(target, timeout=0.3) as c:
        t0 = time.monotonic()
        with pytest.raises(PlppError) as e:
            list(c.stream([FRAME], window=1))
        assert time.monotonic() - t0 < 3
    assert e.value.code == grpc.StatusCode.DEADLINE_EXCEEDED


def test_backoff_grows_with_jitter_and_a_floor_at_the_hint():
    p = RetryPolicy(initial_backoff=0.1, max_backoff=1.0, multiplier=2.0, jitter=0.5)
    rng = random.Random(1)
    for retry, base in [(1, 0.1), (2, 0.2), (3, 0.4), (4, 0.8), (5, 1.0), (9, 1.0)]:
        ds = [p.delay(retry, None, rng) for _ in range(200)]
        assert all(base * 0.5 <= d <= base for d in ds)
        assert max(ds) - min(ds) > base * 0.3  # jittered, not fixed
    ds = [p.delay(1, 2.0, rng) for _ in range(200)]
    assert all(2.0 <= d <= 3.0 for d in ds)
    assert not p.retryable(grpc.StatusCode.RESOURCE_EXHAUSTED, None)
    assert p.retryable(grpc.StatusCode.RESOURCE_EXHAUSTED, 1.0)
    assert p.retryable(grpc.StatusCode.UNAVAILABLE, None)
    with pytest.raises(ValueError):
        RetryPolicy(max_attempts=0)


def test_the_field_in_a_message():
    assert field_from_message("invalid options.simulate_beams: 3 beams: expected 2 or 4") == "options.simulate_beams"
    assert field_from_message("overloaded: queue full") == ""

"""The client: one gRPC channel, deadlines and retries on every call."""

from __future__ import annotations

import dataclasses
import random
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable, Iterator, List, Optional, Sequence, Tuple, Union

import grpc
from grpc_health.v1 import health_pb2, health_pb2_grpc

from ._proto import plpp_pb2 as pb
from ._proto import plpp_pb2_grpc as pb_grpc
from .errors import PlppError
from .inputs import (
    CalibInput,
    DepthInput,
    Frame,
    ImageInput,
    LidarInput,
    Options,
    Sweep,
    calibration,
    depth_map,
    image,
    points,
    sweep_messages,
)
from .results import CorrectResult, EstimateResult, ModelInfo
from .retry import RetryPolicy

# The server's default --max-message-mb; requests and answers (a float32
# depth map is ~1.9 MB, a cloud up to ~7.5 MB) are far over grpc's 4 MiB.
DEFAULT_MAX_MESSAGE_BYTES = 64 << 20
# One call, retries included. A request may wait behind a full queue of
# model runs (seconds each on a CPU) before its own runs.
DEFAULT_TIMEOUT_S = 120.0
# The service whose health follows the server's readiness (model warmed
# up, not draining); "" is the process, SERVING as soon as it listens.
READY_SERVICE = "plpp.v1.Plpp"

TlsInput = Union[None, bool, str, Path, bytes, grpc.ChannelCredentials]


@dataclass(frozen=True)
class RetryEvent:
    """Passed to `on_retry` before each wait: which call, which retry
    (1-based), the error that caused it, and the wait in seconds."""

    method: str
    retry: int
    error: PlppError
    delay: float


def _credentials(tls: TlsInput) -> Optional[grpc.ChannelCredentials]:
    if tls is None or tls is False:
        return None
    if isinstance(tls, grpc.ChannelCredentials):
        return tls
    if tls is True:
        return grpc.ssl_channel_credentials()
    if isinstance(tls, (bytes, bytearray)):
        return grpc.ssl_channel_credentials(root_certificates=bytes(tls))
    try:
        pem = Path(tls).read_bytes()
    except OSError as e:
        raise PlppError(grpc.StatusCode.INVALID_ARGUMENT, f"tls: cannot read the CA file {tls}: {e}", "tls") from e
    return grpc.ssl_channel_credentials(root_certificates=pem)


class Client:
    """A plpp server at `target` ("host:port", or "http://" / "https://"
    in front; "https://" turns TLS on with the system's CA certificates).

    token: the bearer token the server's --auth-token-file accepts.
    tls: True (system CA certificates), a CA certificate file or its PEM
    bytes (a private CA or a self-signed certificate), or
    grpc.ChannelCredentials. tls_server_name: the name to check the
    certificate against, when it is not the target's host.
    timeout: each call's deadline in seconds, retries included (a method's
    own `timeout=` overrides it); a stream's is per answer.
    retry: a RetryPolicy (RetryPolicy(max_attempts=1) turns retries off).
    on_retry: called with a RetryEvent before each wait (logging, counts).
    client_tag: sent as `x-plpp-client` with every call: the server's
    self-check averages and alert follow it (a drive, vehicle or pipeline).

    Thread-safe: one Client may serve many threads. Close it (or use
    `with Client(...) as c:`) to close the channel.
    """

    def __init__(
        self,
        target: str,
        token: Optional[str] = None,
        tls: TlsInput = None,
        timeout: float = DEFAULT_TIMEOUT_S,
        retry: Optional[RetryPolicy] = None,
        on_retry: Optional[Callable[[RetryEvent], None]] = None,
        max_message_bytes: int = DEFAULT_MAX_MESSAGE_BYTES,
        tls_server_name: Optional[str] = None,
        rng: Optional[random.Random] = None,
        client_tag: Optional[str] = None,
    ):
        if timeout is None or timeout <= 0:
            raise ValueError("Client: timeout must be a positive number of seconds (every call has a deadline)")
        if target.startswith("https://"):
            target = target[len("https://") :]
            tls = True if tls is None else tls
        elif target.startswith("http://"):
            target = target[len("http://") :]
        self.target = target.rstrip("/")
        self.timeout = float(timeout)
        self.retry = retry or RetryPolicy()
        self.on_retry = on_retry
        self._rng = rng or random.Random()
        self._rng_lock = threading.Lock()
        self._metadata: Tuple[Tuple[str, str], ...] = ()
        if token is not None:
            token = token.strip()
            if not token:
                raise ValueError("Client: token is empty")
            self._metadata = (("authorization", f"Bearer {token}"),)
        if client_tag:
            self._metadata += (("x-plpp-client", client_tag),)
        options: List[Tuple[str, object]] = [
            ("grpc.max_send_message_length", max_message_bytes),
            ("grpc.max_receive_message_length", max_message_bytes),
        ]
        if tls_server_name:
            options.append(("grpc.ssl_target_name_override", tls_server_name))
        creds = _credentials(tls)
        if creds is None:
            self._channel = grpc.insecure_channel(self.target, options=options)
        else:
            self._channel = grpc.secure_channel(self.target, creds, options=options)
        self._stub = pb_grpc.PlppStub(self._channel)
        self._health = health_pb2_grpc.HealthStub(self._channel)

    # -- lifetime -----------------------------------------------------------
    def close(self) -> None:
        self._channel.close()

    def __enter__(self) -> "Client":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- the calls ----------------------------------------------------------
    def estimate(
        self,
        left: ImageInput,
        right: ImageInput,
        calib: CalibInput,
        lidar: Optional[LidarInput] = None,
        *,
        ground_truth: Optional[LidarInput] = None,
        sweeps: Sequence[Sweep] = (),
        request_id: str = "",
        timeout: Optional[float] = None,
        options: Optional[Options] = None,
        **option_fields,
    ) -> EstimateResult:
        """Stereo depth, GDC with `lidar` when given, statistics, outputs.

        Images: PNG/JPEG bytes, paths, or (H, W, 3) uint8 arrays. calib:
        KITTI text, a path, or a mapping (see inputs.calibration). lidar and
        ground_truth: KITTI .bin bytes, paths, or (N, 4) float32 arrays.
        sweeps: other sweeps of the LiDAR with their poses (see Sweep).
        Options as keyword arguments (see Options), e.g. simulate_beams=4.
        """
        frame = Frame(left, right, calib, lidar, ground_truth, request_id, tuple(sweeps))
        return self.estimate_frame(frame, timeout=timeout, options=options, **option_fields)

    def estimate_frame(
        self, frame: Frame, *, timeout: Optional[float] = None, options: Optional[Options] = None, **option_fields
    ) -> EstimateResult:
        """`estimate` for a Frame."""
        req = frame.request(_options(options, option_fields))
        r = self._unary("Estimate", self._stub.Estimate, req, req.request_id, timeout)
        return EstimateResult._from(r)

    def correct(
        self,
        depth: DepthInput,
        calib: CalibInput,
        lidar: LidarInput,
        *,
        ground_truth: Optional[LidarInput] = None,
        left: Optional[ImageInput] = None,
        sweeps: Sequence[Sweep] = (),
        request_id: str = "",
        timeout: Optional[float] = None,
        options: Optional[Options] = None,
        **option_fields,
    ) -> CorrectResult:
        """GDC alone on a depth map from any source: an (H, W) array in
        metres, or .npy / PNG16 bytes or path. `left` colours the cloud."""
        req = pb.CorrectRequest(
            request_id=request_id,
            depth=depth_map("depth", depth),
            calib=calibration("calib", calib),
            options=_options(options, option_fields).message(),
        )
        req.lidar.points = points("lidar", lidar)
        if ground_truth is not None:
            req.ground_truth_points = points("ground_truth_points", ground_truth)
        if left is not None:
            req.left.CopyFrom(image("left", left))
        req.sweeps.extend(sweep_messages(sweeps))
        r = self._unary("Correct", self._stub.Correct, req, request_id, timeout)
        return CorrectResult._from(r)

    def model_info(self, *, timeout: Optional[float] = None) -> ModelInfo:
        """The model, the runtime that runs it, batching and limits."""
        r = self._unary("GetModelInfo", self._stub.GetModelInfo, pb.GetModelInfoRequest(), "", timeout)
        return ModelInfo._from(r)

    def health(self, service: str = READY_SERVICE, *, timeout: Optional[float] = None) -> str:
        """The grpc.health.v1 status: "SERVING" once the model is warmed up
        (and while the server is not draining and its GDC workers are not
        stalled), else "NOT_SERVING". service="" asks whether the process
        is up. One attempt: an unreachable server raises PlppError
        (UNAVAILABLE) at once."""
        r = self._unary(
            "Health/Check",
            self._health.Check,
            health_pb2.HealthCheckRequest(service=service),
            "",
            timeout,
            retry=RetryPolicy(max_attempts=1),
        )
        return health_pb2.HealthCheckResponse.ServingStatus.Name(r.status)

    def wait_ready(self, timeout: float = 60.0, poll: float = 0.2) -> None:
        """Waits until health() is SERVING; PlppError(DEADLINE_EXCEEDED)
        naming the last status or error after `timeout` seconds."""
        end = time.monotonic() + timeout
        last = "no answer"
        while True:
            left = end - time.monotonic()
            if left <= 0:
                raise PlppError(grpc.StatusCode.DEADLINE_EXCEEDED, f"not ready after {timeout} s (last: {last})")
            try:
                last = self.health(timeout=max(0.05, min(left, 5.0)))
                if last == "SERVING":
                    return
            except PlppError as e:
                last = str(e)
            time.sleep(min(poll, max(0.0, end - time.monotonic())))

    def stream(
        self,
        frames: Iterable[Frame],
        window: Optional[int] = None,
        *,
        timeout: Optional[float] = None,
        errors: str = "raise",
        options: Optional[Options] = None,
        **option_fields,
    ) -> Iterator[EstimateResult]:
        """Frames over one EstimateStream, at most `window` in flight
        (default: the server's stream_window), results in frame order.

        `timeout`: how long each answer may take once its frame is the
        oldest unanswered one (the client's timeout by default); a stream
        has no overall deadline, since it may run for hours. A lost
        connection (UNAVAILABLE) reopens the stream and sends the
        unanswered frames again; a frame refused for a full queue is sent
        again on its own (with the retry policy) and keeps its place.
        errors="raise" raises the first failed frame's PlppError; "yield"
        yields the PlppError in its place and goes on. Each result carries
        its frame's `tag` as `result.tag`.
        """
        from .stream import run_stream

        if errors not in ("raise", "yield"):
            raise ValueError('stream: errors must be "raise" or "yield"')
        if window is None:
            window = max(1, self.model_info().stream_window)
        if window < 1:
            raise ValueError("stream: window must be at least 1")
        opts = _options(options, option_fields)
        return run_stream(self, frames, window, opts, self.timeout if timeout is None else timeout, errors)

    # -- the one call path --------------------------------------------------
    def _delay(self, retry: int, err: PlppError, policy: RetryPolicy) -> float:
        with self._rng_lock:
            return policy.delay(retry, err.retry_after, self._rng)

    def _unary(
        self,
        method: str,
        fn,
        request,
        request_id: str,
        timeout: Optional[float],
        retry: Optional[RetryPolicy] = None,
    ):
        """One unary call under a deadline, retried per the policy."""
        policy = retry or self.retry
        budget = self.timeout if timeout is None else float(timeout)
        if budget <= 0:
            raise ValueError("timeout must be positive")
        end = time.monotonic() + budget
        attempt = 1
        while True:
            left = end - time.monotonic()
            try:
                return fn(request, timeout=max(left, 0.001), metadata=self._metadata)
            except grpc.RpcError as e:
                err = PlppError.from_rpc(e, request_id)
            err.attempts = attempt
            if attempt >= policy.max_attempts or not policy.retryable(err.code, err.retry_after):
                raise err
            delay = self._delay(attempt, err, policy)
            if time.monotonic() + delay >= end:
                err.message += f" (no retry: the {budget:g} s deadline comes before the next attempt)"
                raise err
            if self.on_retry is not None:
                self.on_retry(RetryEvent(method, attempt, err, delay))
            time.sleep(delay)
            attempt += 1


def _options(options: Optional[Options], fields: dict) -> Options:
    base = options or Options()
    if not fields:
        return base
    known = {f.name for f in dataclasses.fields(Options)}
    unknown = sorted(set(fields) - known)
    if unknown:
        raise TypeError(f"unknown option(s) {', '.join(unknown)}; known: {', '.join(sorted(known))}")
    return dataclasses.replace(base, **fields)

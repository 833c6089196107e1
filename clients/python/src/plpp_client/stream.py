"""Client.stream: frames over one EstimateStream, a bounded window in flight,
results in frame order.

Three threads touch a stream: grpc's, which pulls requests from
`_Stream.requests` (blocking there while the window is full); a watchdog
that cancels the call when the oldest unanswered frame waits longer than
the timeout; and the caller's, which iterates `_Stream.results`. `pending`
holds every frame taken from the caller's iterator and not yet handed back,
in order; a frame holds one window permit from when it is taken until its
answer arrives. Invariant: answers arrive in the order frames were sent
(the server's guarantee, checked by request id).
"""

from __future__ import annotations

import collections
import dataclasses
import threading
import time
import uuid
from typing import Any, Iterator, List, Optional

import grpc

from .errors import PlppError
from .results import EstimateResult


class _Item:
    __slots__ = ("seq", "tag", "request", "request_id", "error", "sent_at")

    def __init__(self, seq, tag, request, request_id, error=None):
        self.seq = seq
        self.tag = tag
        self.request = request  # None when the frame could not be built
        self.request_id = request_id
        self.error: Optional[PlppError] = error
        self.sent_at: Optional[float] = None


class _Stream:
    def __init__(self, client, frames, window, options, timeout, errors):
        self.client = client
        self.source = iter(frames)
        self.window = window
        self.options = options
        self.timeout = float(timeout)
        self.errors = errors
        self.lock = threading.Lock()
        self.permits = threading.Semaphore(window)
        self.pending: "collections.deque[_Item]" = collections.deque()
        self.generation = 0
        self.next_seq = 0
        self.source_done = False
        self.source_error: Optional[BaseException] = None
        self.stop = threading.Event()
        self.prefix = uuid.uuid4().hex[:12]
        # watchdog state (under lock)
        self.call = None
        self.progress_at = time.monotonic()
        self.paused = False
        self.timed_out = False

    # -- grpc's thread: the requests of one attempt ---------------------------
    def requests(self, generation: int, replay: List[_Item]):
        for item in replay:
            with self.lock:
                if self.generation != generation:
                    return
                item.sent_at = time.monotonic()
            yield item.request
        while True:
            while not self.permits.acquire(timeout=0.05):
                if self.stop.is_set() or self.generation != generation:
                    return
            with self.lock:
                if self.stop.is_set() or self.generation != generation or self.source_done:
                    self.permits.release()
                    return
                item = self._take()
                if item is None:
                    self.permits.release()
                    return
                self.pending.append(item)
                if item.request is None:
                    # Not sent: handed back in its place without an answer.
                    self.permits.release()
                    continue
                item.sent_at = time.monotonic()
            yield item.request

    def _take(self) -> Optional[_Item]:
        """The next frame as an item (under lock); None at the end."""
        try:
            frame = next(self.source)
        except StopIteration:
            self.source_done = True
            return None
        except BaseException as e:  # the caller's iterator failed: raised in the caller's thread
            self.source_error = e
            self.source_done = True
            return None
        seq = self.next_seq
        self.next_seq += 1
        tag = getattr(frame, "tag", None)
        rid = getattr(frame, "request_id", "") or f"{self.prefix}-{seq}"
        try:
            request = dataclasses.replace(frame, request_id=rid).request(self.options)
        except PlppError as e:
            e.request_id = rid
            return _Item(seq, tag, None, rid, e)
        except TypeError as e:
            err = PlppError(grpc.StatusCode.INVALID_ARGUMENT, f"stream: expected plpp_client.Frame items: {e}")
            return _Item(seq, tag, None, rid, err)
        return _Item(seq, tag, request, rid)

    # -- the watchdog ---------------------------------------------------------
    def watchdog(self):
        tick = min(0.05, self.timeout / 10)
        while not self.stop.wait(tick):
            with self.lock:
                head = next((i for i in self.pending if i.request is not None and i.sent_at is not None), None)
                if self.paused or head is None or self.call is None:
                    continue
                since = max(head.sent_at, self.progress_at)
                if time.monotonic() - since > self.timeout:
                    self.timed_out = True
                    self.call.cancel()

    # -- the caller's thread --------------------------------------------------
    def _handed(self, item: _Item, result):
        """What the caller gets for an item: its result, or its error."""
        if isinstance(result, PlppError):
            result.tag = item.tag
            if self.errors == "raise":
                raise result
            return result
        result.tag = item.tag
        return result

    def _local_errors(self) -> List[_Item]:
        """Unsent items at the head of pending (under lock)."""
        out = []
        while self.pending and self.pending[0].request is None:
            out.append(self.pending.popleft())
        return out

    def _answer(self, item: _Item, resp):
        if resp.request_id != item.request_id:
            raise PlppError(
                grpc.StatusCode.INTERNAL,
                f"stream answer out of order: got {resp.request_id!r}, expected {item.request_id!r}",
                request_id=item.request_id,
            )
        if not resp.HasField("error"):
            return EstimateResult._from(resp)
        err = PlppError.from_detail(resp.error, item.request_id)
        policy = self.client.retry
        if err.code != grpc.StatusCode.RESOURCE_EXHAUSTED or policy.max_attempts < 2:
            return err
        # The server's queue was full for this frame: send it again on its
        # own, with backoff, and keep its place.
        with self.lock:
            self.paused = True
        try:
            time.sleep(self.client._delay(1, err, policy))
            r = self.client._unary("Estimate", self.client._stub.Estimate, item.request, item.request_id, self.timeout)
            return EstimateResult._from(r)
        except PlppError as e:
            return e
        finally:
            with self.lock:
                self.paused = False
                self.progress_at = time.monotonic()

    def results(self) -> Iterator[Any]:
        dog = threading.Thread(target=self.watchdog, name="plpp-stream-watchdog", daemon=True)
        dog.start()
        replay: List[_Item] = []
        failures = 0
        try:
            while True:
                with self.lock:
                    self.generation += 1
                    generation = self.generation
                    self.progress_at = time.monotonic()
                    self.timed_out = False
                    call = self.client._stub.EstimateStream(
                        self.requests(generation, replay), metadata=self.client._metadata
                    )
                    self.call = call
                error: Optional[PlppError] = None
                try:
                    for resp in call:
                        with self.lock:
                            self.progress_at = time.monotonic()
                            before = self._local_errors()
                            item = self.pending.popleft() if self.pending else None
                        for e in before:
                            yield self._handed(e, e.error)
                        if item is None:
                            raise PlppError(grpc.StatusCode.INTERNAL, "stream: an answer with no frame sent")
                        self.permits.release()
                        failures = 0
                        yield self._handed(item, self._answer(item, resp))
                except grpc.RpcError as e:
                    with self.lock:
                        timed_out = self.timed_out
                    if timed_out:
                        raise PlppError(
                            grpc.StatusCode.DEADLINE_EXCEEDED,
                            f"stream: no answer within {self.timeout:g} s",
                            request_id=self.pending[0].request_id if self.pending else "",
                        ) from None
                    error = PlppError.from_rpc(e)
                with self.lock:
                    self.generation += 1  # the old requests generator stops
                    self.call = None
                    unsent = self._local_errors()
                    unanswered = [i for i in self.pending if i.request is not None]
                    finished = self.source_done and not unanswered
                for e in unsent:
                    yield self._handed(e, e.error)
                if error is None and finished:
                    if self.source_error is not None:
                        raise self.source_error
                    return
                if error is None:
                    # Ended OK with frames left (a server that drains):
                    # like a lost connection, reopen.
                    error = PlppError(grpc.StatusCode.UNAVAILABLE, "stream ended by the server with frames left")
                failures += 1
                error.attempts = failures
                policy = self.client.retry
                if failures >= policy.max_attempts or not policy.retryable(error.code, error.retry_after):
                    raise error
                delay = self.client._delay(failures, error, policy)
                if self.client.on_retry is not None:
                    from .client import RetryEvent

                    self.client.on_retry(RetryEvent("EstimateStream", failures, error, delay))
                time.sleep(delay)
                replay = unanswered
        finally:
            self.stop.set()
            with self.lock:
                call, self.call = self.call, None
            if call is not None:
                call.cancel()
            dog.join(timeout=1.0)


def run_stream(client, frames, window, options, timeout, errors) -> Iterator[Any]:
    return _Stream(client, frames, window, options, timeout, errors).results()

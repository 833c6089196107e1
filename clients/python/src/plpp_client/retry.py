"""When and how long to wait before calling again."""

from __future__ import annotations

import random
from dataclasses import dataclass
from typing import Optional

import grpc


@dataclass(frozen=True)
class RetryPolicy:
    """Exponential backoff with jitter, on the codes that are safe to retry.

    Attempt n (1 = the first retry) waits `initial_backoff * multiplier**(n-1)`
    capped at `max_backoff`, less a random share of up to `jitter` of it (so
    clients told the same thing spread out), and never less than the
    server's retry hint plus a random share of up to `jitter` of the hint.
    Retried: UNAVAILABLE (no server, a connection lost), and
    RESOURCE_EXHAUSTED when the server sent a retry hint (its queue was
    full). RESOURCE_EXHAUSTED without one is a message size limit, which a
    retry does not change. Every plpp call is free of side effects, so a
    retry is always safe. `max_attempts` counts the first call; 1 turns
    retries off. A call never retries past its deadline.
    """

    max_attempts: int = 5
    initial_backoff: float = 0.2
    max_backoff: float = 10.0
    multiplier: float = 2.0
    jitter: float = 0.5

    def __post_init__(self):
        if self.max_attempts < 1:
            raise ValueError("RetryPolicy.max_attempts must be at least 1")
        if not 0 <= self.jitter <= 1:
            raise ValueError("RetryPolicy.jitter must be within [0, 1]")
        if self.initial_backoff < 0 or self.max_backoff < 0 or self.multiplier < 1:
            raise ValueError("RetryPolicy: backoffs must be >= 0 and multiplier >= 1")

    def retryable(self, code: grpc.StatusCode, retry_after: Optional[float]) -> bool:
        if code == grpc.StatusCode.UNAVAILABLE:
            return True
        return code == grpc.StatusCode.RESOURCE_EXHAUSTED and retry_after is not None

    def delay(self, retry: int, retry_after: Optional[float] = None, rng: Optional[random.Random] = None) -> float:
        """Seconds to wait before retry number `retry` (1-based)."""
        r = rng or random
        base = min(self.max_backoff, self.initial_backoff * self.multiplier ** (retry - 1))
        d = base * (1.0 - self.jitter * r.random())
        if retry_after is not None:
            d = max(d, retry_after * (1.0 + self.jitter * r.random()))
        return d


NO_RETRY = RetryPolicy(max_attempts=1)

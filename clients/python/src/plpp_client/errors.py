"""The client's one exception type."""

from __future__ import annotations

import re
from typing import Optional

import grpc

# The server's INVALID_ARGUMENT message reads "invalid FIELD: reason"
# (src/api/error.rs); the `plpp-error-field` metadata carries the field
# exactly and wins when present.
_FIELD_IN_MESSAGE = re.compile(r"^invalid ([^:]+):")
FIELD_METADATA = "plpp-error-field"
RETRY_AFTER_METADATA = "retry-after"


def _code_by_name(name: str) -> grpc.StatusCode:
    for c in grpc.StatusCode:
        if c.name == name:
            return c
    return grpc.StatusCode.UNKNOWN


def _retry_after(value: Optional[str]) -> Optional[float]:
    if value is None:
        return None
    try:
        s = float(value.strip())
    except ValueError:
        return None
    return s if s >= 0 and s != float("inf") else None


class PlppError(Exception):
    """A failed call: the gRPC status code, the request field the server
    named (INVALID_ARGUMENT; else ""), the server's message, the request id,
    and the server's retry hint in seconds (RESOURCE_EXHAUSTED), if any.

    `code` is a `grpc.StatusCode`; `tag` is the frame's tag in
    `Client.stream(..., errors="yield")`. Errors the client finds itself (an input
    it cannot send, a deadline that passed between retries) use the same
    type, with the field named where there is one.
    """

    tag = None

    def __init__(
        self,
        code: grpc.StatusCode,
        message: str,
        field: str = "",
        request_id: str = "",
        retry_after: Optional[float] = None,
        attempts: int = 1,
    ):
        self.code = code
        self.message = message
        self.field = field
        self.request_id = request_id
        self.retry_after = retry_after
        self.attempts = attempts
        super().__init__(str(self))

    def __str__(self) -> str:
        where = f" [field {self.field}]" if self.field else ""
        rid = f" (request {self.request_id})" if self.request_id else ""
        tries = f" after {self.attempts} attempts" if self.attempts > 1 else ""
        return f"{self.code.name}{where}: {self.message}{rid}{tries}"

    @classmethod
    def from_rpc(cls, e: grpc.RpcError, request_id: str = "") -> "PlppError":
        """From a grpc error raised by a call."""
        code = e.code() if hasattr(e, "code") else grpc.StatusCode.UNKNOWN
        message = (e.details() if hasattr(e, "details") else None) or str(e)
        md = {}
        # A trailers-only answer (every plpp error) carries its metadata
        # there; look at both to be safe.
        for getter in ("initial_metadata", "trailing_metadata"):
            f = getattr(e, getter, None)
            try:
                for k, v in (f() if f else None) or ():
                    md.setdefault(k, v)
            except Exception:  # a call that never connected has none
                pass
        field = md.get(FIELD_METADATA, "")
        if not field and code == grpc.StatusCode.INVALID_ARGUMENT:
            field = field_from_message(message)
        return cls(code, message, field, request_id, _retry_after(md.get(RETRY_AFTER_METADATA)))

    @classmethod
    def from_detail(cls, detail, request_id: str = "") -> "PlppError":
        """From the `error` of an EstimateStream response (plpp.v1.ErrorDetail)."""
        return cls(_code_by_name(detail.code), detail.message, detail.field, request_id)


def field_from_message(message: str) -> str:
    """The field an INVALID_ARGUMENT message names ("invalid left: ..." -> "left")."""
    m = _FIELD_IN_MESSAGE.match(message)
    return m.group(1) if m else ""

"""The request id: one per request, on its access line, on every log line written while serving it, in its errors.

A client may send its own ``X-Request-ID`` (a proxy's, to follow a request across services); one that is not
1-64 characters of letters, digits, ``.``, ``_`` and ``-`` is replaced, so that log lines stay one line each.
"""

from __future__ import annotations

import contextvars
import logging
import re
import uuid

HEADER = "x-request-id"
_SANE = re.compile(r"[A-Za-z0-9._-]{1,64}")
#: the id of the request being served in this task (or thread, when work is offloaded with its context)
REQUEST_ID: contextvars.ContextVar[str | None] = contextvars.ContextVar("easnet_request_id", default=None)


def request_id_for(header: bytes | None) -> str:
    """The client's ``X-Request-ID`` when it is sane, else a fresh random id."""
    if header:
        text = header.decode("latin-1")
        if _SANE.fullmatch(text):
            return text
    return uuid.uuid4().hex[:16]


def current_request_id() -> str | None:
    """The id of the request being served here, if any."""
    return REQUEST_ID.get()


class RequestIdFilter(logging.Filter):
    """Adds ``request_id`` to every record ("-" outside a request), for ``%(request_id)s`` in a log format."""

    def filter(self, record: logging.LogRecord) -> bool:
        """Never drops a record; only annotates it."""
        record.request_id = REQUEST_ID.get() or "-"
        return True

"""What ``easnet serve`` asks of uvicorn, through its public settings only (``uvicorn_options``), and the count of
the requests uvicorn refused over the connection limit (``RefusalCounter``, reported by ``/readyz``). uvicorn has
no deadline on a request head still arriving: the reverse proxy provides it (service/README.md, "Behind a proxy").
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from easnet_search.service.settings import Settings

log = logging.getLogger(__name__)

#: at most one warning line per kind of event in this many seconds: a flood of refusals must not flood the log
LOG_EVERY_S = 10.0
#: the logger and message of uvicorn's refusal over ``limit_concurrency`` (the audit test pins both)
UVICORN_LOGGER = "uvicorn.error"
REFUSAL_MESSAGE = "Exceeded concurrency limit."


def uvicorn_options(settings: Settings) -> dict[str, Any]:
    """The keyword arguments of ``uvicorn.run`` / ``uvicorn.Config`` that carry the service's limits."""
    return {
        "http": settings.http_parser,
        "timeout_keep_alive": settings.keep_alive_s,
        "limit_concurrency": settings.max_connections,
        "h11_max_incomplete_event_size": settings.max_header_bytes,
        # forwarded headers only from the proxies named (uvicorn would believe any from 127.0.0.1)
        "proxy_headers": settings.forwarded_allow_ips is not None,
        "forwarded_allow_ips": settings.forwarded_allow_ips or "",
        "timeout_graceful_shutdown": 30,
    }


@dataclass
class RateLimitedCounter:
    """A running count of one kind of event, with a WARNING (naming the count) at most once per ``every_s``."""

    what: str
    every_s: float = LOG_EVERY_S
    clock: Callable[[], float] = time.monotonic
    count: int = 0
    _logged_at: float | None = field(default=None, repr=False)
    _logged_count: int = field(default=0, repr=False)

    def add(self, detail: str = "") -> bool:
        """Count one event; True when this one was logged (the first, then at most one per ``every_s``)."""
        self.count += 1
        now = self.clock()
        if self._logged_at is not None and now - self._logged_at < self.every_s:
            return False
        since = self.count - self._logged_count
        log.warning(
            "%s (%d in this server process so far, %d since the last such line)%s",
            self.what,
            self.count,
            since,
            f": {detail}" if detail else "",
        )
        self._logged_at, self._logged_count = now, self.count
        return True


class RefusalCounter(logging.Filter):
    """Counts uvicorn's refusals over ``limit_concurrency`` from its log records (uvicorn says each one, uncounted,
    at WARNING) and replaces its line per refusal by one counted line per ``LOG_EVERY_S``."""

    def __init__(self) -> None:
        super().__init__()
        self.refused = RateLimitedCounter(
            "refused a request over the connection limit with 503 (EASNET_MAX_CONNECTIONS)"
        )

    def filter(self, record: logging.LogRecord) -> bool:
        """Drop (after counting) uvicorn's refusal lines; pass every other record."""
        if record.name == UVICORN_LOGGER and record.getMessage() == REFUSAL_MESSAGE:
            self.refused.add()
            return False
        return True

    def install(self) -> None:
        """Start counting (the app's lifespan: one counter per app)."""
        logging.getLogger(UVICORN_LOGGER).addFilter(self)

    def uninstall(self) -> None:
        """Stop counting."""
        logging.getLogger(UVICORN_LOGGER).removeFilter(self)

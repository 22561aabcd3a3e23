"""Counts of the connections the server process turned away (over ``EASNET_MAX_CONNECTIONS``) or closed because
their request head did not arrive in time (``EASNET_HEADER_TIMEOUT_S``), logged at WARNING at most once per
``LOG_EVERY_S`` with the running count, and reported by ``/readyz``.

Kept apart from ``protocol`` (the uvicorn side) so that the app reads the counts without importing uvicorn.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field

log = logging.getLogger(__name__)

#: at most one warning line per kind of event in this many seconds: a flood of refusals must not flood the log
LOG_EVERY_S = 10.0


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


#: this process's counts (one event loop per server process: no lock needed)
REJECTED = RateLimitedCounter("refused a request over the connection limit with 503 (EASNET_MAX_CONNECTIONS)")
HEAD_TIMEOUTS = RateLimitedCounter(
    "closed a connection whose request head did not arrive in time (EASNET_HEADER_TIMEOUT_S)"
)


def connection_counts() -> dict[str, int]:
    """This server process's refused requests and timed-out request heads so far."""
    return {"rejected_connections": REJECTED.count, "header_timeouts": HEAD_TIMEOUTS.count}

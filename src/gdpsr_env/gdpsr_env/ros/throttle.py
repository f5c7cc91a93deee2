"""Rate-limited log lines that cost nothing when they are not due.

rclpy's ``logger.warning(..., throttle_duration_sec=T)`` inspects the caller's frame on every
call, due or not (about a millisecond per call on this machine, more than an env<->agent step):
a node counting a flood of rejected messages would spend its time there and fall behind its
peer. :class:`Throttle` decides with one clock read whether a line is due; the node builds and
logs the line only then.
"""

from __future__ import annotations

import time

__all__ = ["Throttle"]


class Throttle:
    """At most one ``True`` per ``period`` seconds for each key.

    Parameters
    ----------
    period : float
        Seconds between two due lines of the same key.

    """

    def __init__(self, period: float) -> None:
        self.period = float(period)
        self._last: dict[str, float] = {}

    def due(self, key: str) -> bool:
        """Whether a line of ``key`` is due now (if so, the next one is due a period later)."""
        now = time.monotonic()
        if now - self._last.get(key, -float("inf")) < self.period:
            return False
        self._last[key] = now
        return True

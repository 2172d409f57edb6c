"""Per-reason throttled logging with counts, for nodes that reject frames at camera rate.

rclpy's own ``throttle_duration_sec`` throttles per call site, so one ``_reject`` helper
logging five different reasons would show only the first. ``ThrottledLog`` throttles per
reason key, says how many of that kind happened since its last line, and keeps the counts and
the last message of every key for diagnostics and tests.
"""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Callable
from typing import Any


class ThrottledLog:
    """Log at most one line per ``period_s`` for each key.

    :param logger: an rclpy logger (anything with ``warning``/``error``/``info`` methods).
    :param period_s: shortest time between two lines of one key, seconds (0: log every time).
    :param clock: monotonic time source in seconds.
    """

    def __init__(self, logger: Any, period_s: float,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self._logger = logger
        self._period_s = float(period_s)
        self._clock = clock
        self._last_logged: dict[str, float] = {}
        self._unlogged: Counter[str] = Counter()
        self.counts: Counter[str] = Counter()
        self.last: dict[str, str] = {}

    def report(self, key: str, message: str, level: str = "warning") -> bool:
        """Count one event of ``key``; log ``message`` unless a line for ``key`` went out less
        than ``period_s`` ago.

        :param level: ``"warning"``, ``"error"`` or ``"info"``.

        :returns: whether a line was logged.
        """
        self.counts[key] += 1
        self.last[key] = message
        now = self._clock()
        last = self._last_logged.get(key)
        if last is not None and now - last < self._period_s:
            self._unlogged[key] += 1
            return False
        suppressed = self._unlogged.pop(key, 0)
        suffix = f" ({suppressed} more like it since the last report)" if suppressed else ""
        text = f"{message}{suffix}"
        # One call site per severity: rclpy remembers the severity of each call site and
        # raises if one line logs at two severities.
        if level == "error":
            self._logger.error(text)
        elif level == "info":
            self._logger.info(text)
        else:
            self._logger.warning(text)
        self._last_logged[key] = now
        return True

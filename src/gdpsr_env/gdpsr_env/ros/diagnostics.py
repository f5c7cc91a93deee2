"""``/diagnostics`` of the gdpsr nodes: one ``DiagnosticStatus`` per node, once a second.

What ``diagnostic_updater`` would publish, without it (it is not on PyPI): every node sends a
``diagnostic_msgs/DiagnosticArray`` on the absolute topic ``/diagnostics`` (where
``diagnostic_aggregator``, ``rqt_robot_monitor`` and Foxglove look) with one status named
``<node's full name>: <task>``, level OK / WARN / ERROR, a one-line message and its figures as
key/value pairs. The node gives a function returning a :class:`Report`; this module adds the
timer, the message and the helpers the nodes share: rates of counters and a "recent bad inputs"
window. A managed node's lifecycle state is one of the values (``lifecycle_state``), and a node
that is not active says so in the message (level unchanged).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from gdpsr_env.ros import interface as itf

#: The topic every ROS 2 diagnostics tool reads (absolute: a namespace does not move it).
DIAGNOSTICS_TOPIC = "/diagnostics"
#: Seconds between two publications (diagnostic_updater's default rate, 1 Hz).
DIAGNOSTICS_PERIOD = 1.0
#: Seconds a rejected input keeps its node at WARN: long enough for a 1 Hz monitor to see it.
WARN_WINDOW = 5.0
#: As diagnostic_updater publishes: reliable, volatile, a short backlog.
DIAGNOSTICS_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=10,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)

OK, WARN, ERROR = DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR
_LEVEL_ORDER = {OK: 0, WARN: 1, ERROR: 2, DiagnosticStatus.STALE: 3}


@dataclass
class Report:
    """What a node says of itself: the worst level found, why, and its figures."""

    level: bytes = OK
    messages: list[str] = field(default_factory=list)
    values: dict[str, str] = field(default_factory=dict)

    def raise_to(self, level: bytes, message: str) -> None:
        """Record a finding: the report's level becomes the worse of the two."""
        if _LEVEL_ORDER[level] > _LEVEL_ORDER[self.level]:
            self.level = level
        self.messages.append(message)

    @property
    def message(self) -> str:
        """The findings, worst first (``ok`` when there are none)."""
        return "; ".join(self.messages) if self.messages else "ok"


class Rate:
    """Events per second of a growing counter, between two readings (steady clock)."""

    def __init__(self, clock: Callable[[], float] = time.monotonic) -> None:
        self._clock = clock
        self._last: tuple[float, int] | None = None

    def update(self, total: int) -> float:
        """Return the rate since the previous reading (0 on the first)."""
        now = self._clock()
        last, self._last = self._last, (now, int(total))
        if last is None or now <= last[0]:
            return 0.0
        return max(0, int(total) - last[1]) / (now - last[0])


class RecentCount:
    """How many events a growing counter gained in the last ``window`` seconds."""

    def __init__(self, window: float = WARN_WINDOW, clock: Callable[[], float] = time.monotonic):
        self.window = float(window)
        self._clock = clock
        self._total: int | None = None
        self._events: list[tuple[float, int]] = []

    def update(self, total: int) -> int:
        """Read the counter; return what it gained within the window."""
        now, total = self._clock(), int(total)
        if self._total is not None and total > self._total:
            self._events.append((now, total - self._total))
        if self._total is None and total > 0:
            self._events.append((now, total))  # counted before the first reading: recent too
        self._total = total
        self._events = [(t, n) for t, n in self._events if now - t <= self.window]
        return sum(n for _, n in self._events)


def counts_text(counts: Mapping[str, int]) -> str:
    """``kind=n, ...`` of the non-zero counts, or ``none``."""
    parts = [f"{k}={v}" for k, v in sorted(counts.items()) if v]
    return ", ".join(parts) if parts else "none"


class Diagnostics:
    """Publishes ``node``'s :class:`Report` on ``/diagnostics`` every ``period`` seconds.

    Parameters
    ----------
    node : rclpy.node.Node
        The node reported on (its full name names the status).
    task : str
        What the status is about, e.g. ``simulator``, ``learning``.
    report : callable
        Returns the current :class:`Report`; called from the node's executor.
    period : float
        Seconds between two publications (steady: a node on sim time still reports).

    """

    def __init__(
        self,
        node: Any,
        task: str,
        report: Callable[[], Report],
        period: float = DIAGNOSTICS_PERIOD,
        callback_group: Any = None,
    ) -> None:
        from rclpy.clock import Clock, ClockType

        self.node = node
        self.name = f"{node.get_fully_qualified_name().lstrip('/')}: {task}"
        self._report = report
        self._pub = node.create_publisher(
            DiagnosticArray, DIAGNOSTICS_TOPIC, DIAGNOSTICS_QOS,
            event_callbacks=itf.PUBLISHER_EVENTS,
        )  # fmt: skip
        self._timer = node.create_timer(
            period, self.publish, callback_group=callback_group,
            clock=Clock(clock_type=ClockType.STEADY_TIME),
        )  # fmt: skip

    def message(self) -> DiagnosticArray:
        """The ``DiagnosticArray`` of the node's current report."""
        report = self._report()
        state = getattr(self.node, "lifecycle_state", None)  # managed nodes (lifecycle.py)
        if state is not None:
            report.values["lifecycle_state"] = state
            if state != "active":  # not a fault (OK), but why the figures stand still
                report.messages.append(f"lifecycle {state}: not acting")
        status = DiagnosticStatus(
            level=report.level,
            name=self.name,
            message=report.message,
            hardware_id=self.node.get_fully_qualified_name(),
            values=[KeyValue(key=k, value=str(v)) for k, v in report.values.items()],
        )
        array = DiagnosticArray(status=[status])
        array.header.stamp = self.node.get_clock().now().to_msg()
        return array

    def publish(self) -> None:
        """Publish the current report now (the timer calls this once a period)."""
        try:
            self._pub.publish(self.message())
        except Exception as exc:  # noqa: BLE001 - a report must never take the node down
            self.node.get_logger().warning(
                f"diagnostics not published: {exc}", throttle_duration_sec=10.0
            )

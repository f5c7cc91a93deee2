"""Time in the gdpsr nodes: steady timers, the simulated ``/clock`` and waits that say why.

A node started with ``use_sim_time:=true`` reads ROS time from ``/clock``; until a message
arrives there, its clock stands at 0 and every timer made on it never fires. So every timer of
the nodes that must run regardless of the time source (watchdogs, status and diagnostics
publishers) runs on the steady clock (:func:`steady_timer`), and ROS time is used only to stamp
messages.

With ``publish_clock:=true`` the env node is the simulation's time source: a
:class:`SimClock` advances by a fixed ``clock_step`` per executed action and is published on
``/clock`` (``rosgraph_msgs/msg/Clock``) at each step, so nodes on sim time follow the
simulated world.

:class:`Waits` is how a node says, after a few seconds, what it is waiting for (the
environment, a policy, DDS matching, learning, ``/clock``) instead of waiting silently.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

from rclpy.clock import Clock, ClockType
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.time import Time
from rosgraph_msgs.msg import Clock as ClockMsg

#: The topic a sim-time node reads (absolute: rclpy's TimeSource subscribes ``/clock``).
CLOCK_TOPIC = "/clock"
#: Reliable and keep-last 1: matches rclpy's best-effort and rclcpp's ClockQoS subscribers.
CLOCK_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
#: Seconds a wait lasts before the node logs why it waits.
STALL_AFTER = 3.0
#: Seconds between two log lines of the same wait.
STALL_LOG_PERIOD = 10.0


def steady_clock() -> Clock:
    """A clock on steady time (monotonic; independent of ``use_sim_time``)."""
    return Clock(clock_type=ClockType.STEADY_TIME)


def steady_timer(
    node: Any, period: float, callback: Callable[[], Any], callback_group: Any = None
) -> Any:
    """Create a timer of ``node`` on the steady clock: it fires on sim time without ``/clock``.

    Parameters
    ----------
    node : rclpy.node.Node
        The node the timer belongs to.
    period : float
        Seconds between two calls.
    callback : callable
        Called with no argument every ``period`` seconds by the node's executor.
    callback_group : rclpy.callback_groups.CallbackGroup, optional
        The group the timer runs in (the node's default group if None).

    Returns
    -------
    rclpy.timer.Timer
        The timer.

    """
    return node.create_timer(period, callback, callback_group=callback_group, clock=steady_clock())


class SimClock:
    """The simulated time of an env: ``start + step * (actions executed)``, in nanoseconds.

    Parameters
    ----------
    step : float
        Simulated seconds per executed action (> 0).
    start_ns : int
        Simulated time before the first action, nanoseconds (ROS time 0 means "no time yet"
        to a sim-time node, so the default starts one step in).

    """

    def __init__(self, step: float, start_ns: int | None = None) -> None:
        if not step > 0:
            raise ValueError(f"clock step must be > 0 s, got {step}")
        self.step_ns = max(1, int(round(step * 1e9)))
        self.start_ns = self.step_ns if start_ns is None else int(start_ns)
        self.steps = 0

    @property
    def now_ns(self) -> int:
        """The current simulated time, nanoseconds."""
        return self.start_ns + self.steps * self.step_ns

    def advance(self) -> int:
        """Advance by one step; return the new time (nanoseconds)."""
        self.steps += 1
        return self.now_ns

    def message(self) -> ClockMsg:
        """The ``rosgraph_msgs/msg/Clock`` of the current time."""
        return ClockMsg(clock=Time(nanoseconds=self.now_ns).to_msg())


class Waits:
    """Logs what a node waits for once a wait lasts ``after`` seconds (steady clock).

    A node reports each of its waits by a key (``env``, ``policy``, ``clock``...) with a
    reason every time it finds itself waiting (:meth:`waiting`), and ends it when the wait is
    over (:meth:`done`). Nothing is logged for a wait shorter than ``after``; a longer one is
    logged then and every ``period`` seconds (with its latest reason: a reason that changes
    back and forth is not a new line each time), and its end is logged too.

    Parameters
    ----------
    log : callable
        ``log(level, text)``, level ``"info"`` or ``"warning"``.
    after : float
        Seconds before a wait is logged.
    period : float
        Seconds between two log lines of one wait.
    clock : callable
        Steady time in seconds (``time.monotonic``).

    """

    def __init__(
        self,
        log: Callable[[str, str], None],
        after: float = STALL_AFTER,
        period: float = STALL_LOG_PERIOD,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self._log = log
        self.after = float(after)
        self.period = float(period)
        self._clock = clock
        #: key -> [reason, since, last logged (None: not yet)]
        self._waits: dict[str, list[Any]] = {}

    @classmethod
    def for_node(cls, node: Any, **kwargs: Any) -> Waits:
        """Waits that log through ``node``'s logger."""
        logger = node.get_logger()

        def log(level: str, text: str) -> None:
            # One call site per severity: rclpy refuses a call site whose severity changes.
            if level == "warning":
                logger.warning(text)
            else:
                logger.info(text)

        return cls(log, **kwargs)

    def waiting(self, key: str, reason: str, level: str = "warning") -> None:
        """Note that the node waits for ``key`` because of ``reason`` (logged when long)."""
        now = self._clock()
        w = self._waits.get(key)
        if w is None:
            w = self._waits[key] = [reason, now, None]
        w[0] = reason  # a wait whose reason changes goes on: said at the next line's time
        since, logged = w[1], w[2]
        if now - since < self.after:
            return
        if logged is None or now - logged >= self.period:
            w[2] = now
            self._log(level, f"waiting {now - since:.0f} s: {reason}")

    def done(self, key: str) -> None:
        """End the wait for ``key`` (logged if the wait was)."""
        w = self._waits.pop(key, None)
        if w is not None and w[2] is not None:
            self._log("info", f"no longer waiting after {self._clock() - w[1]:.0f} s: {w[0]}")

    def active(self) -> dict[str, str]:
        """The current waits: key -> reason."""
        return {k: w[0] for k, w in self._waits.items()}

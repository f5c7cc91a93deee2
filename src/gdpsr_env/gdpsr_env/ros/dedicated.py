"""A subscription served by a thread of its own, outside the node's executor.

The env↔agent exchange is a lockstep: every step is one ``Action`` and one ``Observation``, and
each side waits for the other. Through rclpy's executor every message costs a wake-up that
rebuilds the wait set from all of the node's entities in Python (its parameter services, timers,
clients, guard conditions; ~100-200 µs per wake-up here, twice per step). A
:class:`DedicatedSubscription` waits on a wait set that holds only its subscription and a stop
condition, takes each message and runs the callback in its own thread; measured here on a bare
ping-pong of these messages, a round trip takes ~300 µs this way and ~520 µs through a
``SingleThreadedExecutor`` on both sides.

The wait set is rclpy's own binding (``_rclpy.WaitSet``), used the way rclpy's public
``rclpy.wait_for_message`` uses it; the rclpy version is pinned with the rest of the toolchain.

The subscription is an ordinary one of the node (introspection, ``ros2 topic info``, QoS
matching and remapping are unchanged); only its callback group never lets an executor take it.
The callback runs concurrently with the executor's callbacks, so the node guards its state with
a lock, as for a ``MultiThreadedExecutor``. An exception in the callback is re-raised in the
executor's thread (through a guard condition of the node), so it stops ``spin`` as an exception
in an executor callback would.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any

from rclpy.callback_groups import CallbackGroup
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.guard_condition import GuardCondition
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile

__all__ = ["DedicatedSubscription", "NoExecutorCallbackGroup"]


class NoExecutorCallbackGroup(CallbackGroup):
    """A callback group whose entities no executor waits on or runs (they are served elsewhere)."""

    def can_execute(self, entity: Any) -> bool:
        """Never: an executor leaves these entities out of its wait set."""
        return False

    def beginning_execution(self, entity: Any) -> bool:
        """Never grant an executor the execution."""
        return False

    def ending_execution(self, entity: Any) -> None:
        """Nothing to release (execution is never granted)."""


class DedicatedSubscription:
    """Subscribe ``topic`` and run ``callback(msg)`` for each message in a dedicated thread.

    Parameters
    ----------
    node : rclpy.node.Node
        The node that owns the subscription (its name, namespace and remappings apply).
    msg_type, topic, qos, callback
        As for :meth:`rclpy.node.Node.create_subscription`.
    event_callbacks : SubscriptionEventCallbacks, optional
        Passed on to the subscription (its handlers, if any, run in the executor as usual).
    raw : bool
        Hand the callback the serialized (CDR) bytes instead of a message object.
    name : str
        Name of the thread.

    Messages wait in the subscription's queue until :meth:`start` (call it once the node is
    fully built). Call :meth:`close` before destroying the node: it stops the thread and waits
    for the message being handled, if any.

    """

    def __init__(
        self,
        node: Node,
        msg_type: Any,
        topic: str,
        qos: QoSProfile,
        callback: Callable[[Any], None],
        *,
        event_callbacks: SubscriptionEventCallbacks | None = None,
        raw: bool = False,
        name: str = "gdpsr-subscription",
    ) -> None:
        self._callback = callback
        self._context = node.context
        self.subscription = node.create_subscription(
            msg_type,
            topic,
            callback,
            qos,
            callback_group=NoExecutorCallbackGroup(),
            event_callbacks=event_callbacks,
            raw=raw,
        )
        self._stop = GuardCondition(None, None, self._context)  # not the node's: no executor
        self._stopping = False
        self.failure: BaseException | None = None
        self._report = node.create_guard_condition(self._raise_failure)
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)

    def start(self) -> None:
        """Start taking messages."""
        self._thread.start()

    def _run(self) -> None:
        sub, stop = self.subscription, self._stop
        try:
            with self._context.handle, sub.handle, stop.handle:
                wait_set = _rclpy.WaitSet(1, 1, 0, 0, 0, 0, self._context.handle)
                while not self._stopping:
                    wait_set.clear_entities()
                    wait_set.add_subscription(sub.handle)
                    wait_set.add_guard_condition(stop.handle)
                    wait_set.wait(-1)
                    while not self._stopping:
                        taken = sub.handle.take_message(sub.msg_type, sub.raw)
                        if taken is None:
                            break
                        self._callback(taken[0])
        except BaseException as exc:  # noqa: BLE001 - handed to the executor's thread
            if self._stopping or not self._context.ok():
                return  # shutting down: the wait set or the handles went away
            self.failure = exc
            self._report.trigger()

    def _raise_failure(self) -> None:
        if self.failure is not None:  # as if the executor had run the callback (SystemExit too)
            raise self.failure

    def close(self, timeout: float = 10.0) -> None:
        """Stop the thread (after the message in hand, if any) and wait for it."""
        self._stopping = True
        if self._thread.is_alive():
            try:
                self._stop.trigger()
            except Exception:  # noqa: BLE001 - the context is gone: the wait has ended
                pass
            if threading.current_thread() is not self._thread:
                self._thread.join(timeout)

"""A client of the nodes' latched statuses, spun in a thread of its own.

What the demo, the status viewer, ``scripts/experiment --through-ros`` and the benchmarks
listen to: the agent's ``learning_status``, the env's ``env/status`` and the policy runner's
``runner/result`` (all latched), plus a call of ``agent/save``. It has an rclpy context of its
own, so it can live beside other rclpy users in one process.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.signals import SignalHandlerOptions

from gdpsr_env.ros import interface as itf
from gdpsr_msgs.msg import EnvStatus, EvaluationResult, LearningStatus
from gdpsr_msgs.srv import SaveModel

__all__ = ["RESULT_TOPIC", "StatusClient"]

#: The policy runner's latched result.
RESULT_TOPIC = "runner/result"


class StatusClient:
    """Collects the latched statuses of the nodes in this process.

    Parameters
    ----------
    name : str
        The client's node name.
    namespace : str
        The namespace of the nodes listened to.
    keep : int or None
        Most recent learning statuses kept (None: all of them).
    on_env : callable, optional
        Called with every EnvStatus as it arrives, in the spinning thread.

    Attributes
    ----------
    node : rclpy.node.Node
        The client's node (more subscriptions can be added to it).
    statuses : list of LearningStatus
        Received so far, oldest first (read under ``lock`` while spinning).
    env_status : EnvStatus or None
    result : EvaluationResult or None

    """

    def __init__(
        self,
        name: str = "gdpsr_status_client",
        namespace: str = "",
        keep: int | None = None,
        on_env: Callable[[Any], None] | None = None,
    ) -> None:
        self.context = rclpy.context.Context()
        # The script that holds the client owns the signals: Ctrl-C raises KeyboardInterrupt
        # in its main thread, as it would without rclpy.
        rclpy.init(context=self.context, signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node(name, namespace=namespace, context=self.context)
        self.lock = threading.Lock()
        self._keep, self._on_env = keep, on_env
        self.statuses: list = []
        self.env_status = None
        self.result = None
        for msg_type, topic, callback in (
            (LearningStatus, itf.LEARNING_STATUS_TOPIC, self._status),
            (EnvStatus, itf.ENV_STATUS_TOPIC, self._env),
            (EvaluationResult, RESULT_TOPIC, self._result),
        ):
            self.node.create_subscription(msg_type, topic, callback, itf.LATCHED_QOS)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _spin(self) -> None:
        try:
            self.executor.spin()
        except Exception:  # the context is shut down at the end
            pass

    def _status(self, msg) -> None:
        with self.lock:
            self.statuses.append(msg)
            if self._keep is not None:
                del self.statuses[: -self._keep]

    def _env(self, msg) -> None:
        with self.lock:
            self.env_status = msg
        if self._on_env is not None:
            self._on_env(msg)

    def _result(self, msg) -> None:
        with self.lock:
            self.result = msg

    def latest(self):
        """The last learning status received, or None."""
        with self.lock:
            return self.statuses[-1] if self.statuses else None

    def snapshot(self) -> tuple[list, Any]:
        """Copies of the learning statuses and the latest env status."""
        with self.lock:
            return list(self.statuses), self.env_status

    def call_save(self, path: str, timeout: float = 60.0):
        """Call ``agent/save`` and return the response (None on timeout)."""
        client = self.node.create_client(SaveModel, itf.SAVE_SERVICE)
        if not client.wait_for_service(timeout_sec=timeout):
            return None
        future = client.call_async(SaveModel.Request(path=path))
        deadline = time.monotonic() + timeout
        while not future.done() and time.monotonic() < deadline:
            time.sleep(0.05)
        return future.result() if future.done() else None

    def close(self) -> None:
        """Stop spinning, join the spinning thread, then release the node and the context."""
        self.executor.shutdown(timeout_sec=2.0)
        self.context.try_shutdown()
        self.thread.join(timeout=5.0)
        self.node.destroy_node()

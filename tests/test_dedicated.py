"""A subscription served by its own thread (gdpsr_env.ros.dedicated): no executor runs it,
its callback's exceptions stop the executor's spin, close() stops it."""

from __future__ import annotations

import threading

import pytest
from rosutil import wait_for

pytestmark = pytest.mark.ros


def _pair(context, callback, raw=False):
    import rclpy

    from gdpsr_env.ros import interface as itf
    from gdpsr_env.ros.dedicated import DedicatedSubscription
    from gdpsr_msgs.msg import Action

    node = rclpy.create_node("dedicated_test", context=context)
    sub = DedicatedSubscription(
        node, Action, "dedicated_test", itf.STEP_QOS, callback, raw=raw, name="test-thread"
    )
    pub = node.create_publisher(Action, "dedicated_test", itf.STEP_QOS)
    wait_for(lambda: pub.get_subscription_count() > 0, 30, "the dedicated subscription")
    return node, sub, pub


def test_messages_are_handled_in_the_thread_and_never_by_the_executor(ros_context):
    from rclpy.executors import SingleThreadedExecutor

    from gdpsr_env.ros import wire
    from gdpsr_msgs.msg import Action

    seen: list[tuple[str, bytes]] = []
    node, sub, pub = _pair(
        ros_context, lambda m: seen.append((threading.current_thread().name, m)), raw=True
    )
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    try:
        assert sub.subscription in list(node.subscriptions)  # an ordinary one for introspection
        for i in range(5):
            pub.publish(Action(episode_id=1, step=i + 1, action=i))
        executor.spin_once(timeout_sec=0.2)  # the executor is not handed the messages...
        assert seen == []  # ...and the thread has not started yet: they wait in the queue
        sub.start()
        for i in range(5, 20):
            pub.publish(wire.encode_action(1, i + 1, i, 0))
            executor.spin_once(timeout_sec=0.01)
        wait_for(lambda: len(seen) == 20, 10, "20 messages")
        assert {name for name, _ in seen} == {"test-thread"}
        assert [wire.decode_action(m).step for _, m in seen] == list(range(1, 21))
        sub.close()
        assert not sub._thread.is_alive()
        pub.publish(Action(episode_id=1, step=21, action=0))
        executor.spin_once(timeout_sec=0.2)
        assert len(seen) == 20  # nothing is taken after close
    finally:
        sub.close()
        executor.shutdown()
        node.destroy_node()


@pytest.mark.parametrize("error", [ValueError("boom"), SystemExit(0)])
def test_a_callback_exception_stops_the_executor_spin(ros_context, error):
    from rclpy.executors import SingleThreadedExecutor

    from gdpsr_msgs.msg import Action

    def callback(msg):
        raise error

    node, sub, pub = _pair(ros_context, callback)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    sub.start()
    try:
        pub.publish(Action(episode_id=1, step=1, action=0))
        with pytest.raises(type(error)) as caught:
            for _ in range(100):  # spin() as run_node does, bounded
                executor.spin_once(timeout_sec=0.1)
        assert caught.value is error
        wait_for(lambda: not sub._thread.is_alive(), 10, "the thread to end")
    finally:
        sub.close()
        executor.shutdown()
        node.destroy_node()

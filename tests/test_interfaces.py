"""gdpsr_msgs: every interface imports, round-trips through serialization, crosses processes."""

from __future__ import annotations

import signal
import subprocess
import sys
from pathlib import Path

import pytest
from rosutil import RosClient, wait_for

pytestmark = pytest.mark.ros

MESSAGES = [
    "Action", "Observation", "FilterState", "PolicySnapshot", "LearningStatus", "EnvStatus",
    "EvaluationResult",
]  # fmt: skip
SERVICES = ["DescribeEnv", "Reset", "SaveModel", "LoadModel"]
MSG_DIR = Path(__file__).resolve().parents[1] / "src" / "gdpsr_msgs"


def sample(name: str):
    """A message of type ``name`` with every field set to a non-default value."""
    from gdpsr_msgs import msg

    m = getattr(msg, name)()
    if hasattr(m, "header"):
        m.header.stamp.sec = 12
        m.header.stamp.nanosec = 345
        m.header.frame_id = "map"
    for field, ftype in m.get_fields_and_field_types().items():
        if field == "header":
            continue
        if ftype in ("uint32", "int32", "uint64", "int64", "uint8"):
            setattr(m, field, 3)
        elif ftype in ("double", "float"):
            setattr(m, field, 0.25)
        elif ftype == "boolean":
            setattr(m, field, True)
        elif ftype == "string":
            setattr(m, field, "adaptive")
        elif ftype.startswith("sequence<double"):
            setattr(m, field, [0.5, -1.5, 2.0])
        elif ftype.startswith("sequence<int64") or ftype.startswith("sequence<uint"):
            setattr(m, field, [1, 2, 3])
        elif ftype.startswith("sequence<string"):
            setattr(m, field, ["a", "b", "c"])
        else:
            raise AssertionError(f"untested field type {ftype} in {name}.{field}")
    return m


@pytest.mark.parametrize("name", MESSAGES)
def test_message_roundtrips_through_serialization(name):
    from rclpy.serialization import deserialize_message, serialize_message

    m = sample(name)
    back = deserialize_message(serialize_message(m), type(m))
    assert back == m
    assert back != type(m)()


@pytest.mark.parametrize("name", SERVICES)
def test_service_types_import_and_roundtrip(name):
    from rclpy.serialization import deserialize_message, serialize_message

    from gdpsr_msgs import srv

    t = getattr(srv, name)
    for part in (t.Request(), t.Response()):
        assert deserialize_message(serialize_message(part), type(part)) == part


@pytest.mark.parametrize("path", sorted(MSG_DIR.glob("*/*.*[gv]")), ids=lambda p: p.name)
def test_every_interface_field_is_commented(path):
    """Every block of fields opens with a comment (common_interfaces' Range.msg style)."""
    text = path.read_text()
    assert text.startswith("#"), f"{path.name} lacks a header comment"
    for block in text.replace("\n---\n", "\n\n").split("\n\n"):
        lines = [line.strip() for line in block.strip().splitlines()]
        fields = [line for line in lines if line and not line.startswith("#")]
        if fields:
            assert lines[0].startswith("#"), f"{path.name}: fields {fields} have no comment"


def test_interfaces_cross_processes_over_dds(ros_context):
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    from gdpsr_msgs import msg, srv

    peer = subprocess.Popen(
        [sys.executable, str(Path(__file__).parent / "peers" / "echo_peer.py")]
    )
    client = RosClient(ros_context)
    try:
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        pubs, boxes = {}, {}
        for name in MESSAGES:
            boxes[name] = client.collect(getattr(msg, name), f"out/{name}", qos)
            pubs[name] = client.node.create_publisher(getattr(msg, name), f"in/{name}", qos)
        for name in MESSAGES:
            m = sample(name)
            wait_for(lambda p=pubs[name]: p.get_subscription_count() > 0, 20, f"peer on {name}")

            def echoed(name=name, m=m):
                if not boxes[name]:
                    pubs[name].publish(m)  # re-send until the peer's publisher is matched
                return boxes[name]

            got = wait_for(echoed, 20, f"echo of {name}", step=0.2)
            assert got[0] == m
        r = client.call(srv.DescribeEnv, "srv/DescribeEnv", srv.DescribeEnv.Request())
        assert (r.world, r.n_actions, r.n_observations, r.episode_id) == ("echo", 4, 16, 7)
        assert list(r.action_names) == ["N", "E", "S", "W"]
        r = client.call(srv.SaveModel, "srv/SaveModel", srv.SaveModel.Request(path="/x/ckpt"))
        assert r.success and r.path == "/x/ckpt.saved" and r.n_trajectories == 12
        r = client.call(srv.LoadModel, "srv/LoadModel", srv.LoadModel.Request(path="/y"))
        assert (r.message, r.n_trajectories, r.iteration) == ("/y", 34, 5)
        r = client.call(srv.Reset, "srv/Reset", srv.Reset.Request())
        assert r.success and r.episode_id == 8
    finally:
        client.close()
        peer.send_signal(signal.SIGINT)
        assert peer.wait(15) == 0


def test_nodes_add_no_qos_event_handlers_to_the_wait_set():
    # Every handler is a waitable that each executor wake-up visits (two per publisher and
    # subscription with rclpy's defaults, about a fifth of an env<->agent step): the nodes
    # create theirs without (interface.PUBLISHER_EVENTS / SUBSCRIPTION_EVENTS), markers and
    # visuals included, so they have only the ones rclpy's Node itself makes.
    import rclpy
    from rclpy.event_handler import EventHandler

    from gdpsr_agent.ros.agent_node import AgentNode
    from gdpsr_agent.ros.runner_node import PolicyRunnerNode
    from gdpsr_env.ros.env_node import EnvNode

    def handlers(node) -> int:
        return sum(isinstance(w, EventHandler) for w in node.waitables)

    args = ["--ros-args", "-p", "visualize:=true", "-p", "publish_markers:=true"]
    rclpy.init(args=args)  # the nodes take the default context
    try:
        bare = rclpy.create_node("bare")
        assert len(list(bare.publishers)) > 0 and handlers(bare) > 0  # parameter events
        for cls in (EnvNode, AgentNode, PolicyRunnerNode):
            node = cls()
            try:
                assert len(list(node.publishers)) > len(list(bare.publishers))
                assert handlers(node) == handlers(bare), cls.__name__
            finally:
                close = getattr(node, "close", None)
                if close is not None:
                    close()
                node.destroy_node()
        bare.destroy_node()
    finally:
        rclpy.try_shutdown()

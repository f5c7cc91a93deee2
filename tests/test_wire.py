"""The lockstep messages as CDR bytes (gdpsr_env.ros.wire): the same bytes as the bag's encoder,
read back by rclpy, and rclpy's (and a big-endian peer's) bytes read by it."""

from __future__ import annotations

import struct

import numpy as np
import pytest

from gdpsr_env.ros import wire

pytestmark = pytest.mark.ros  # needs the built messages and rclpy

ACTION = "gdpsr_msgs/msg/Action"
OBSERVATION = "gdpsr_msgs/msg/Observation"


def _encoders():
    from mcap_ros2._dynamic import serialize_dynamic

    from gdpsr_agent.storage.bag import message_definition

    return {t: serialize_dynamic(t, message_definition(t))[t] for t in (ACTION, OBSERVATION)}


def _cases(n: int = 200):
    rng = np.random.default_rng(0)
    for i in range(n):
        stamp = int(rng.integers(0, 2**31 * 10**9)) if i else 0  # int32 seconds
        yield (
            int(rng.integers(0, 2**32)),  # episode_id
            int(rng.integers(0, 2**32)),  # step
            int(rng.integers(-(2**31), 2**31)),  # action
            int(rng.integers(-(2**31), 2**31)),  # observation
            float(rng.normal() * 10.0 ** rng.integers(-5, 5)),  # reward
            bool(rng.integers(2)),
            bool(rng.integers(2)),
            stamp,
        )


def _messages(case, frame_id: str = ""):
    from gdpsr_msgs.msg import Action, Observation

    episode, step, action, observation, reward, terminal, truncated, stamp = case
    a = Action(episode_id=episode, step=step, action=action)
    o = Observation(
        episode_id=episode, step=step, action=action, observation=observation, reward=reward,
        terminal=terminal, truncated=truncated,
    )  # fmt: skip
    for m in (a, o):
        m.header.stamp.sec, m.header.stamp.nanosec = divmod(stamp, 10**9)
        m.header.frame_id = frame_id
    return a, o


@pytest.mark.parametrize("frame_id", ["", "a", "ab", "abc", "env-0123456789ab", "é"])
def test_encoding_is_the_bags_cdr_and_rclpy_reads_it(frame_id):
    from rclpy.serialization import deserialize_message

    from gdpsr_msgs.msg import Action, Observation

    enc = _encoders()
    for case in _cases(200 if not frame_id else 40):
        episode, step, action, observation, reward, terminal, truncated, stamp = case
        a, o = _messages(case, frame_id)
        data_a = wire.encode_action(episode, step, action, stamp, frame_id)
        data_o = wire.encode_observation(
            episode, step, action, observation, reward, terminal, truncated, stamp, frame_id
        )
        assert data_a == enc[ACTION](a)  # byte for byte, padding zeroed
        assert data_o == enc[OBSERVATION](o)
        assert deserialize_message(data_a, Action) == a
        assert deserialize_message(data_o, Observation) == o


@pytest.mark.parametrize("frame_id", ["", "m", "ab", "abc", "map", "base_link", "é", "x" * 9])
def test_decoding_reads_rclpys_bytes_with_any_frame_id(frame_id):
    # rclpy's serializer leaves its padding bytes uninitialised: they must not matter; the
    # frame_id's length moves every later field and its alignment.
    from rclpy.serialization import serialize_message

    for case in list(_cases(50)):
        a, o = _messages(case, frame_id)
        fa = wire.decode_action(serialize_message(a))
        fo = wire.decode_observation(serialize_message(o))
        stamp = (a.header.stamp.sec, a.header.stamp.nanosec, frame_id)
        assert fa == (*stamp, a.episode_id, a.step, a.action)
        assert fo == (*stamp, o.episode_id, o.step, o.action, o.observation, o.reward,
                      o.terminal, o.truncated)  # fmt: skip
        assert isinstance(fo.terminal, bool) and isinstance(fo.truncated, bool)


def test_big_endian_data_is_read_through_rclpy():
    # Encapsulation 0x0000 (CDR, big endian), as a big-endian peer would send it.
    body = struct.pack(">iII4sIIi", 5, 7, 4, b"map\0", 3, 2, -1)
    fa = wire.decode_action(b"\x00\x00\x00\x00" + body)
    assert fa == (5, 7, "map", 3, 2, -1)
    body = struct.pack(">iII4sIIii", 5, 7, 4, b"map\0", 3, 2, 1, 9)
    body += struct.pack(">d??", 0.5, 1, 0)  # reward at payload offset 32: already aligned
    fo = wire.decode_observation(b"\x00\x00\x00\x00" + body)
    assert fo == (5, 7, "map", 3, 2, 1, 9, 0.5, True, False)


@pytest.mark.parametrize(
    "data",
    [
        b"",
        b"\x00\x01\x00\x00",
        b"\x00\x01\x00\x00" + bytes(10),  # cut inside the header
        b"\x00\x01\x00\x00" + struct.pack("<iII", 0, 0, 1000) + b"\0",  # frame_id past the end
        b"\x00\x01\x00\x00" + struct.pack("<iII", 0, 0, 0),  # frame_id without its NUL
        b"\x00\x01\x00\x00" + struct.pack("<iII", 0, 0, 2) + b"ab\0\0",  # not NUL-terminated
        b"\x00\x01\x00\x00" + struct.pack("<iII", 0, 0, 2) + b"\xff\0\0\0",  # not UTF-8
        b"\x00\x01\x00\x00" + struct.pack("<iII", 0, 0, 1) + bytes(8),  # fields cut short
        b"\x07\x07\x00\x00" + bytes(40),  # unknown encapsulation
    ],
)
def test_malformed_bytes_are_a_value_error(data):
    with pytest.raises(ValueError):
        wire.decode_action(data)
    with pytest.raises(ValueError):
        wire.decode_observation(data)


def test_out_of_range_fields_are_a_value_error():
    with pytest.raises(ValueError, match="out of range"):
        wire.encode_action(2**32, 1, 0, 0)
    with pytest.raises(ValueError, match="out of range"):
        wire.encode_action(1, 1, 2**31, 0)
    with pytest.raises(ValueError, match="out of range"):
        wire.encode_observation(1, -1, 0, 0, 0.0, False, False, 0)


def test_filter_state_is_the_bags_cdr_and_rclpy_reads_it():
    # Both sequences empty, odd and even lengths: each moves the next field's alignment.
    from mcap_ros2._dynamic import serialize_dynamic
    from rclpy.serialization import deserialize_message

    from gdpsr_agent.storage.bag import message_definition
    from gdpsr_msgs.msg import FilterState

    name = "gdpsr_msgs/msg/FilterState"
    enc = serialize_dynamic(name, message_definition(name))[name]
    rng = np.random.default_rng(1)
    for n in range(5):
        for m in range(5):
            b, q = rng.normal(size=n), rng.normal(size=m) * 100
            stamp = int(rng.integers(0, 2**31 * 10**9))
            episode, step, iteration = (int(v) for v in rng.integers(0, 2**32, size=3))
            action, greedy = int(rng.integers(-(2**31), 2**31)), bool(rng.integers(2))
            msg = FilterState(
                episode_id=episode, step=step, action=action, greedy=greedy, iteration=iteration
            )
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp, 10**9)
            msg.state, msg.q_values = b.tolist(), q.tolist()
            data = wire.encode_filter_state(episode, step, b, q, action, greedy, iteration, stamp)
            assert data == enc(msg), (n, m)
            assert deserialize_message(data, FilterState) == msg
    with pytest.raises(ValueError, match="FilterState"):
        wire.encode_filter_state(-1, 1, [], [], 0, False, 0, 0)

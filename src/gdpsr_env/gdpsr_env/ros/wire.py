"""The per-step messages, ``Action``, ``Observation`` and ``FilterState``, as CDR bytes.

Every env↔agent step is one ``Action`` and one ``Observation``, and a ``FilterState`` while
someone (a viewer, a bag) subscribes to it. Building rclpy's message objects
for them (their ``__init__`` and checked property setters) and converting them to and from C
costs ~40 µs per message here and a round trip as much again; these small fixed layouts are
packed and unpacked with :mod:`struct` instead, and the nodes publish and take the bytes
(``Publisher.publish(bytes)``, ``raw=True`` subscriptions). On the wire nothing changes: it is the
same CDR (XCDR1, little endian, padding zeroed, as rosbag2 and ``mcap_ros2`` write it), so any
ROS 2 peer, ``ros2 topic echo`` and the bags see ordinary typed messages. Data with another
encapsulation (a big-endian peer) is decoded by rclpy's own deserializer.
"""

from __future__ import annotations

import functools
import struct
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

__all__ = [
    "ActionFields",
    "ObservationFields",
    "decode_action",
    "decode_observation",
    "encode_action",
    "encode_filter_state",
    "encode_observation",
]

#: CDR encapsulation header of little-endian XCDR1 data.
CDR_LE = b"\x00\x01\x00\x00"

# Header{Time{int32 sec, uint32 nanosec}, string frame_id = ""} then the fields, aligned as CDR
# aligns them relative to the end of the encapsulation header.
_ACTION = struct.Struct("<4siII4xIIi")  # ..., frame_id length 1, "\0" + 3 padding, 3 fields
_OBSERVATION = struct.Struct("<4siII4xIIiidBB")
_STAMP = struct.Struct("<iII")  # sec, nanosec, frame_id length (with its NUL)
_ACTION_FIELDS = struct.Struct("<IIi")
_OBSERVATION_FIELDS = struct.Struct("<IIii")
_OBSERVATION_TAIL = struct.Struct("<dBB")
# FilterState: header (empty frame_id), episode_id, step, then the state's length; the two
# float64 sequences follow (8-aligned when not empty), then action, greedy and iteration.
_FILTER_HEAD = struct.Struct("<4siII4xIII")
_FILTER_LENGTH = struct.Struct("<I")
_FILTER_TAIL = struct.Struct("<iB3xI")
_PAD4 = b"\0" * 4


class ActionFields(NamedTuple):
    """The fields of a ``gdpsr_msgs/msg/Action`` (the header flattened)."""

    sec: int
    nanosec: int
    frame_id: str
    episode_id: int
    step: int
    action: int


class ObservationFields(NamedTuple):
    """The fields of a ``gdpsr_msgs/msg/Observation`` (the header flattened)."""

    sec: int
    nanosec: int
    frame_id: str
    episode_id: int
    step: int
    action: int
    observation: int
    reward: float
    terminal: bool
    truncated: bool


def _stamp(stamp_ns: int) -> tuple[int, int]:
    sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
    return sec, nanosec


@functools.lru_cache(maxsize=64)
def _layouts(frame_id: str) -> tuple[bytes, struct.Struct, struct.Struct]:
    """The NUL-terminated ``frame_id`` and the Action and Observation layouts around it."""
    raw = frame_id.encode("utf-8") + b"\0"
    n = len(raw)
    pad = -(12 + n) % 4  # the fields after the string are 4-aligned
    tail = -(12 + n + pad + 16) % 8  # float64 alignment of the reward
    action = struct.Struct(f"<4siII{n}s{pad}xIIi")
    observation = struct.Struct(f"<4siII{n}s{pad}xIIii{tail}xdBB")
    return raw, action, observation


def encode_action(
    episode_id: int, step: int, action: int, stamp_ns: int, frame_id: str = ""
) -> bytes:
    """CDR bytes of an ``Action`` stamped ``stamp_ns`` (nanoseconds).

    ``frame_id``: the sender's id (the agent nodes put theirs there, see
    ``gdpsr_agent.ros.episode_node``); empty by default.
    Raises ValueError when a field does not fit its type (uint32 ids, int32 action).
    """
    sec, nanosec = _stamp(stamp_ns)
    try:
        if not frame_id:
            return _ACTION.pack(CDR_LE, sec, nanosec, 1, episode_id, step, action)
        raw, layout, _ = _layouts(frame_id)
        return layout.pack(CDR_LE, sec, nanosec, len(raw), raw, episode_id, step, action)
    except struct.error as exc:
        raise ValueError(f"Action field out of range: {exc}") from exc


def encode_observation(
    episode_id: int,
    step: int,
    action: int,
    observation: int,
    reward: float,
    terminal: bool,
    truncated: bool,
    stamp_ns: int,
    frame_id: str = "",
) -> bytes:
    """CDR bytes of an ``Observation`` stamped ``stamp_ns``.

    ``frame_id``: the sender's id (the env node puts its own there); empty by default.
    """
    sec, nanosec = _stamp(stamp_ns)
    try:
        if not frame_id:
            return _OBSERVATION.pack(
                CDR_LE, sec, nanosec, 1, episode_id, step, action, observation, float(reward),
                bool(terminal), bool(truncated),
            )  # fmt: skip
        raw, _, layout = _layouts(frame_id)
        return layout.pack(
            CDR_LE, sec, nanosec, len(raw), raw, episode_id, step, action, observation,
            float(reward), bool(terminal), bool(truncated),
        )  # fmt: skip
    except struct.error as exc:
        raise ValueError(f"Observation field out of range: {exc}") from exc


def encode_filter_state(
    episode_id: int,
    step: int,
    state: Sequence[float],
    q_values: Sequence[float],
    action: int,
    greedy: bool,
    iteration: int,
    stamp_ns: int,
) -> bytes:
    """CDR bytes of a ``FilterState`` stamped ``stamp_ns`` (its ``frame_id`` is empty).

    ``state`` and ``q_values`` are float64 vectors (numpy arrays or sequences). Raises
    ValueError when a field does not fit its type.
    """
    sec, nanosec = _stamp(stamp_ns)
    b = np.ascontiguousarray(state, dtype="<f8").ravel()
    q = np.ascontiguousarray(q_values, dtype="<f8").ravel()
    try:
        # offsets count from the end of the encapsulation header: the head ends at 28, so
        # the state's doubles start after 4 bytes of padding; after them and the q-values'
        # length the offset is 4 mod 8 again (at 32, aligned, when the state is empty)
        parts = [_FILTER_HEAD.pack(CDR_LE, sec, nanosec, 1, episode_id, step, b.size)]
        if b.size:
            parts += [_PAD4, b.tobytes()]
        parts.append(_FILTER_LENGTH.pack(q.size))
        if q.size:
            parts += [_PAD4, q.tobytes()] if b.size else [q.tobytes()]
        parts.append(_FILTER_TAIL.pack(action, bool(greedy), iteration))
    except struct.error as exc:
        raise ValueError(f"FilterState field out of range: {exc}") from exc
    return b"".join(parts)


def _header(data: bytes) -> tuple[int, int, str, int]:
    """``(sec, nanosec, frame_id, offset of the next field)`` of little-endian CDR data."""
    sec, nanosec, n = _STAMP.unpack_from(data, 4)
    if n < 1 or 16 + n > len(data):
        raise ValueError(f"bad frame_id length {n} in {len(data)} bytes")
    raw = bytes(data[16 : 16 + n])
    if raw[-1] != 0:
        raise ValueError("frame_id is not NUL-terminated")
    end = 12 + n  # relative to the end of the encapsulation header
    return sec, nanosec, raw[:-1].decode("utf-8"), 4 + end + (-end % 4)


def _deserialize(data: bytes, msg_type: type):
    from rclpy.serialization import deserialize_message

    try:
        return deserialize_message(bytes(data), msg_type)
    except Exception as exc:  # noqa: BLE001 - rclpy raises several kinds
        raise ValueError(f"cannot deserialize {msg_type.__name__}: {exc}") from exc


def decode_action(data: bytes) -> ActionFields:
    """The fields of an ``Action`` from its CDR bytes; ValueError if they are not one."""
    try:
        if bytes(data[:4]) == CDR_LE:
            sec, nanosec, frame_id, at = _header(data)
            return ActionFields(sec, nanosec, frame_id, *_ACTION_FIELDS.unpack_from(data, at))
    except (struct.error, UnicodeDecodeError) as exc:
        raise ValueError(f"not an Action: {exc}") from exc
    from gdpsr_msgs.msg import Action

    m = _deserialize(data, Action)
    stamp = m.header.stamp
    return ActionFields(stamp.sec, stamp.nanosec, m.header.frame_id, m.episode_id, m.step,
                        m.action)  # fmt: skip


def decode_observation(data: bytes) -> ObservationFields:
    """The fields of an ``Observation`` from its CDR bytes; ValueError if they are not one."""
    try:
        if bytes(data[:4]) == CDR_LE:
            sec, nanosec, frame_id, at = _header(data)
            fields = _OBSERVATION_FIELDS.unpack_from(data, at)
            at += _OBSERVATION_FIELDS.size
            at += -(at - 4) % 8  # float64 alignment
            reward, terminal, truncated = _OBSERVATION_TAIL.unpack_from(data, at)
            return ObservationFields(
                sec, nanosec, frame_id, *fields, reward, bool(terminal), bool(truncated)
            )
    except (struct.error, UnicodeDecodeError) as exc:
        raise ValueError(f"not an Observation: {exc}") from exc
    from gdpsr_msgs.msg import Observation

    m = _deserialize(data, Observation)
    stamp = m.header.stamp
    return ObservationFields(
        stamp.sec, stamp.nanosec, m.header.frame_id, m.episode_id, m.step, m.action,
        m.observation, m.reward, bool(m.terminal), bool(m.truncated),
    )  # fmt: skip

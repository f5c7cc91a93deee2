"""Recording trajectories to a rosbag2-compatible MCAP bag, and reading them back (no ROS).

A bag is a folder, as ``ros2 bag record`` makes it: ``metadata.yaml`` and one or more MCAP files
(``<bag>_0.mcap``, ``<bag>_1.mcap``...; each run of a recorder adds one). Messages are CDR with
``ros2msg`` schemas built from the real ``.msg`` files (``gdpsr_msgs``, ``std_msgs``...), so
``ros2 bag play``/``info``, Foxglove and ``rosbags`` read the bag as they read any other.

Crash safety. Every completed trajectory is written as its ``action`` and ``observation``
messages (MCAP ``sequence`` = the trajectory's number in the bag), then the MCAP chunk is closed
and the file flushed, so a crash of the process (even SIGKILL) costs at most the trajectory in
progress: a reader takes every complete, CRC-checked chunk of an unfinished file. The fsync
that makes the chunk survive a power loss too runs in a background thread (it was most of the
cost of recording, paid before the agent's next action); ``metadata.yaml`` is only written
after everything it counts is fsynced, so a power loss costs the trajectories whose sync was in
flight (typically none or one) and never makes the bag look truncated. The file of a
recorder that crashed has no MCAP summary or footer; the next :class:`BagWriter` on the bag
checks it and rewrites it complete (temporary file + rename) before adding its own file.
``metadata.yaml`` (replaced atomically: temporary file + rename) records the counts and how
many bytes of each file were committed; it is rewritten when a writer opens and closes and,
while recording, at most every :data:`METADATA_INTERVAL` seconds (rewriting it after every
trajectory cost more than the trajectory's steps). A file shorter than its committed size
(truncated) or with a damaged record inside it (corrupted) is refused with :class:`BagError`
and nothing is written; past the committed mark of an unfinished file, the records up to the
first incomplete one are read, as after any crash.

Extra topics (e.g. visualisation markers) can be recorded with :meth:`BagWriter.write`; their
schemas are found the same way (``BagWriter.register(topic, "pkg/msg/Name")``).
"""

from __future__ import annotations

import json
import os
import re
import sys
import tempfile
import threading
import time
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from gdpsr_agent.trajectory import Trajectory

__all__ = [
    "ACTION_TYPE",
    "OBSERVATION_TYPE",
    "BagContents",
    "BagError",
    "BagMessage",
    "BagWriter",
    "message_definition",
    "read_bag",
    "read_messages",
    "typestore",
    "trajectory_messages",
]

ACTION_TYPE = "gdpsr_msgs/msg/Action"
OBSERVATION_TYPE = "gdpsr_msgs/msg/Observation"
#: Default (un-namespaced) names of the recorded topics, as rosbag2 writes them.
ACTION_TOPIC = "/action"
OBSERVATION_TOPIC = "/observation"
FORMAT = "gdpsr-bag"
VERSION = "1"
#: rosbag2 metadata version written (Jazzy reads 1..9).
ROSBAG2_VERSION = 9
#: Longest time (seconds) that ``metadata.yaml`` lags the recording while a writer is open.
METADATA_INTERVAL = 1.0
_MAGIC = b"\x89MCAP0\r\n"
_SEPARATOR = "=" * 80
_PRIMITIVES = {
    "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16", "int32",
    "uint32", "int64", "uint64", "string", "wstring",
}  # fmt: skip
#: The QoS rosbag2 records for the step topics (reliable, volatile, keep last 100).
_STEP_QOS_YAML = (
    "- history: keep_last\n  depth: 100\n  reliability: reliable\n  durability: volatile\n"
    "  deadline:\n    sec: 0\n    nsec: 0\n  lifespan:\n    sec: 0\n    nsec: 0\n"
    "  liveliness: automatic\n  liveliness_lease_duration:\n    sec: 0\n    nsec: 0\n"
    "  avoid_ros_namespace_conventions: false"
)


class BagError(ValueError):
    """A bag that cannot be used: missing, truncated, corrupted or not a gdpsr recording."""


# ---------------------------------------------------------------------- message definitions
def _msg_search_roots() -> list[Path]:
    roots = [Path(p) / "share" for p in os.environ.get("AMENT_PREFIX_PATH", "").split(":") if p]
    roots.append(Path(sys.prefix) / "share")
    here = Path(__file__).resolve()
    for parent in here.parents:
        if (parent / "src").is_dir():
            roots.append(parent / "src")  # the source tree: src/<pkg>/msg
        if (parent / "install").is_dir():
            roots.extend(sorted((parent / "install").glob("*/share")))
    return roots


def _find_msg_file(package: str, name: str) -> Path:
    for root in _msg_search_roots():
        path = root / package / "msg" / f"{name}.msg"
        if path.is_file():
            return path
    raise BagError(f"message definition {package}/msg/{name}.msg not found (is ROS sourced?)")


def _split_type(msg_type: str) -> tuple[str, str]:
    parts = msg_type.split("/")
    if len(parts) == 3 and parts[1] == "msg":
        return parts[0], parts[2]
    if len(parts) == 2:
        return parts[0], parts[1]
    raise BagError(f"not a message type name: {msg_type!r} (expected pkg/msg/Name)")


def _field_types(text: str, package: str) -> list[str]:
    """Non-primitive field types (``pkg/Name``) referenced by a ``.msg`` text."""
    out = []
    for raw in text.splitlines():
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        ftype = line.split()[0]  # constants and defaults have primitive types
        ftype = re.sub(r"\[.*\]$", "", ftype)
        ftype = re.sub(r"<=\d+$", "", ftype)
        if ftype in _PRIMITIVES:
            continue
        if "/" not in ftype:
            ftype = f"{package}/{ftype}"
        pkg, name = _split_type(ftype)
        out.append(f"{pkg}/{name}")
    return out


def message_definition(msg_type: str) -> str:
    """Return the ``ros2msg`` schema of ``msg_type``: its ``.msg`` text and its dependencies.

    The format is rosbag2's: the type's own definition, then for every message type it uses
    (recursively, each once) a line of 80 ``=``, ``MSG: pkg/Name`` and that type's definition.
    """
    package, name = _split_type(msg_type)
    main = _find_msg_file(package, name).read_text()
    parts, seen = [], {f"{package}/{name}"}
    stack = list(reversed(_field_types(main, package)))
    while stack:
        dep = stack.pop()
        if dep in seen:
            continue
        seen.add(dep)
        pkg, nm = dep.split("/")
        text = _find_msg_file(pkg, nm).read_text()
        parts.append(f"{_SEPARATOR}\nMSG: {dep}\n{text}")
        stack.extend(reversed(_field_types(text, pkg)))
    return "\n".join([main, *parts])


class _BackgroundSync:
    """``os.fsync`` of one file descriptor in a thread, requested without waiting for it.

    :meth:`request` asks for a sync of everything written so far and returns at once;
    :meth:`drain` waits until every request made before it is synced. A failed fsync is kept
    and raised (as ``OSError``) by every later :meth:`request` and :meth:`drain`: the caller
    learns of it at its next commit, and no later commit is taken for synced.
    """

    def __init__(self, fd: int) -> None:
        self._fd = fd
        self._cv = threading.Condition()
        self._requested = 0  # requests made
        self._synced = 0  # requests known to be on disk
        self._error: OSError | None = None
        self._stop = False
        self._thread = threading.Thread(target=self._run, name="bag-fsync", daemon=True)
        self._thread.start()

    def _raise_failure(self) -> None:
        if self._error is not None:
            raise OSError(f"fsync of the bag file failed: {self._error}") from self._error

    def request(self) -> None:
        with self._cv:
            self._raise_failure()
            self._requested += 1
            self._cv.notify_all()

    def drain(self) -> None:
        with self._cv:
            while self._synced < self._requested and self._error is None:
                self._cv.wait()
            self._raise_failure()

    def stop(self) -> None:
        """Finish the pending syncs (a failure is not raised here) and end the thread."""
        with self._cv:
            self._stop = True
            self._cv.notify_all()
        self._thread.join()

    def _run(self) -> None:
        while True:
            with self._cv:
                while self._synced == self._requested and not self._stop:
                    self._cv.wait()
                if self._synced == self._requested:
                    return  # stopped, nothing pending
                target = self._requested
            try:
                os.fsync(self._fd)  # releases the GIL: the writer's thread goes on meanwhile
            except OSError as exc:
                with self._cv:
                    self._error = exc
                    self._cv.notify_all()
                return
            with self._cv:
                self._synced = target
                self._cv.notify_all()


# -------------------------------------------------------------------------------- metadata
def _fsync_dir(path: Path) -> None:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _atomic_write_text(path: Path, text: str, fsync: bool = True) -> None:
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
            f.flush()
            if fsync:
                os.fsync(f.fileno())
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _read_metadata(bag: Path) -> dict[str, Any]:
    meta_path = bag / "metadata.yaml"
    if not meta_path.is_file():
        raise BagError(f"{bag} is not a bag: {meta_path} is missing")
    try:
        doc = yaml.safe_load(meta_path.read_text())
        info = doc["rosbag2_bagfile_information"]
        custom = info.get("custom_data") or {}
        if custom.get("gdpsr.format") != FORMAT:
            raise BagError(f"{bag} was not recorded by gdpsr (no gdpsr.format in custom_data)")
        if custom.get("gdpsr.version") != VERSION:
            raise BagError(f"{bag}: unsupported gdpsr bag version {custom.get('gdpsr.version')}")
        committed = json.loads(custom["gdpsr.committed"])
        finished = json.loads(custom["gdpsr.finished"])
        files = list(info["relative_file_paths"])
        n_traj = int(custom["gdpsr.trajectories"])
    except BagError:
        raise
    except (yaml.YAMLError, KeyError, TypeError, ValueError, UnicodeDecodeError) as exc:
        raise BagError(f"{meta_path} is unreadable or incomplete (truncated?): {exc}") from exc
    return {"info": info, "custom": custom, "committed": committed, "finished": finished,
            "files": files, "n_trajectories": n_traj}  # fmt: skip


# --------------------------------------------------------------------------------- reading
@dataclass
class _Record:
    topic: str
    schema_name: str
    schema_data: bytes
    sequence: int
    log_time: int
    publish_time: int
    data: bytes
    channel_metadata: dict[str, str] = field(default_factory=dict)


@dataclass
class BagContents:
    """What a bag holds, checked.

    Attributes
    ----------
    trajectories : list of Trajectory
        Every recorded trajectory, in order.
    episode_ids : list of int
        The environment's episode id of each trajectory (ids restart when the env does).
    stamps : list of float
        Header stamp (s) of each trajectory's last observation.
    info : dict
        The run's description (``custom_data`` of ``metadata.yaml`` without the
        ``gdpsr.`` prefix; e.g. ``n_actions``, ``n_observations``, ``world``, ``params``).
    n_messages : dict
        Messages per topic.
    files : list of str
        The MCAP files, in order; ``unfinished`` names those a crashed recorder left.

    """

    trajectories: list[Trajectory]
    episode_ids: list[int]
    stamps: list[float]
    info: dict[str, Any]
    n_messages: dict[str, int]
    files: list[str]
    unfinished: list[str] = field(default_factory=list)


def _scan_file(path: Path, committed: int, must_be_finished: bool) -> tuple[list[_Record], bool]:
    """Read every complete message record of one MCAP file; return them and whether finished.

    Raises :class:`BagError` when the file is shorter than ``committed`` bytes, a committed
    record is damaged, or a file that was finished has lost its footer.
    """
    from mcap.exceptions import McapError
    from mcap.records import Channel, Chunk, Footer, Message, Schema
    from mcap.stream_reader import StreamReader

    if not path.is_file():
        raise BagError(f"bag file missing: {path}")
    data = path.read_bytes()
    if len(data) < committed:
        raise BagError(
            f"{path} is truncated: {len(data)} bytes, {committed} were committed; refusing it"
        )
    if data[:8] != _MAGIC:
        raise BagError(f"{path} is not an MCAP file (bad magic)")
    finished = len(data) >= 16 and data[-8:] == _MAGIC
    if must_be_finished and not finished:
        raise BagError(f"{path} was finished but has lost its footer (truncated); refusing it")
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    records: list[_Record] = []
    import io

    stream = io.BytesIO(data)
    reader = StreamReader(stream, skip_magic=False, emit_chunks=False, validate_crcs=True)
    position = 0
    try:
        for rec in reader.records:
            if isinstance(rec, Schema):
                schemas[rec.id] = rec
            elif isinstance(rec, Channel):
                channels[rec.id] = rec
            elif isinstance(rec, Message):
                ch = channels.get(rec.channel_id)
                if ch is None or ch.schema_id not in schemas:
                    raise BagError(f"{path}: a message refers to an unknown channel or schema")
                sc = schemas[ch.schema_id]
                records.append(
                    _Record(ch.topic, sc.name, sc.data, rec.sequence, rec.log_time,
                            rec.publish_time, bytes(rec.data), dict(ch.metadata))
                )  # fmt: skip
            elif isinstance(rec, Footer):
                break
            elif isinstance(rec, Chunk):  # pragma: no cover - emit_chunks=False expands them
                pass
            position = stream.tell()
    except BagError:
        raise
    except (McapError, EOFError, ValueError, KeyError, IndexError, Exception) as exc:  # noqa: B014
        # A damaged record inside what was committed is corruption; a partial record after it
        # is the trajectory a crash interrupted.
        if finished or position < committed:
            raise BagError(
                f"{path} is corrupted near byte {position} ({type(exc).__name__}: {exc}); "
                "refusing it"
            ) from exc
    return records, finished


def _decoders():
    from mcap_ros2.decoder import DecoderFactory

    factory = DecoderFactory()
    cache: dict[tuple[str, bytes], Any] = {}

    def decode(rec: _Record) -> Any:
        key = (rec.schema_name, rec.schema_data)
        if key not in cache:
            from mcap.records import Schema

            schema = Schema(
                id=len(cache) + 1, name=rec.schema_name, encoding="ros2msg", data=rec.schema_data
            )
            cache[key] = factory.decoder_for("cdr", schema)
        return cache[key](rec.data)

    return decode


def _read_records(bag: Path) -> tuple[dict[str, Any], list[list[_Record]], list[bool]]:
    meta = _read_metadata(bag)
    per_file, finished_flags = [], []
    for name in meta["files"]:
        recs, finished = _scan_file(
            bag / name, int(meta["committed"].get(name, 0)), name in meta["finished"]
        )
        per_file.append(recs)
        finished_flags.append(finished)
    return meta, per_file, finished_flags


def _custom_info(custom: dict[str, str]) -> dict[str, Any]:
    info: dict[str, Any] = {}
    for key, value in custom.items():
        if not key.startswith("gdpsr.") or key in (
            "gdpsr.committed", "gdpsr.finished", "gdpsr.format", "gdpsr.version",
            "gdpsr.trajectories",
        ):  # fmt: skip
            continue
        try:
            info[key[len("gdpsr.") :]] = json.loads(value)
        except (json.JSONDecodeError, TypeError):
            info[key[len("gdpsr.") :]] = value
    return info


def _trajectories_from(
    records: Iterable[_Record], path: Path
) -> tuple[list[Trajectory], list[int], list[float], dict[str, int]]:
    decode = _decoders()
    counts: dict[str, int] = {}
    groups: dict[int, tuple[list, list]] = {}
    for rec in records:
        counts[rec.topic] = counts.get(rec.topic, 0) + 1
        if rec.schema_name not in (ACTION_TYPE, OBSERVATION_TYPE) or rec.sequence == 0:
            continue  # an extra topic
        acts, obs = groups.setdefault(rec.sequence, ([], []))
        try:
            msg = decode(rec)
        except Exception as exc:  # noqa: BLE001 - any decoding failure is corruption
            raise BagError(f"{path}: undecodable {rec.topic} message: {exc}") from exc
        (acts if rec.schema_name == ACTION_TYPE else obs).append(msg)
    trajectories, episodes, stamps = [], [], []
    for number in sorted(groups):
        acts, obs = groups[number]
        steps = [int(o.step) for o in obs]
        if not obs or steps != list(range(1, len(obs) + 1)) or len(acts) != len(obs):
            raise BagError(f"{path}: trajectory {number} is incomplete or out of order")
        for a, o in zip(acts, obs, strict=True):
            if (a.episode_id, a.step, a.action) != (o.episode_id, o.step, o.action):
                raise BagError(f"{path}: trajectory {number}: actions and observations differ")
        rewards = np.array([float(o.reward) for o in obs], dtype=np.float64)
        if not np.all(np.isfinite(rewards)):
            raise BagError(f"{path}: trajectory {number} has a non-finite reward")
        trajectories.append(
            Trajectory(
                np.array([int(o.action) for o in obs], dtype=np.int64),
                np.array([int(o.observation) for o in obs], dtype=np.int64),
                rewards,
                bool(obs[-1].terminal),
            )
        )
        episodes.append(int(obs[-1].episode_id))
        stamps.append(obs[-1].header.stamp.sec + obs[-1].header.stamp.nanosec * 1e-9)
    return trajectories, episodes, stamps, counts


def read_bag(path: str | os.PathLike) -> BagContents:
    """Read and check a gdpsr bag; return its trajectories and description.

    Accepts the bag a crashed recorder left (its last, unfinished file is read up to the last
    complete trajectory).

    Raises
    ------
    BagError
        Missing or unreadable ``metadata.yaml``, a missing file, a file shorter than what was
        committed (truncated), a damaged record (corrupted), or inconsistent trajectories.

    """
    bag = Path(path)
    if bag.suffix == ".yaml":
        bag = bag.parent
    meta, per_file, finished = _read_records(bag)
    records = [r for recs in per_file for r in recs]
    trajectories, episodes, stamps, counts = _trajectories_from(records, bag)
    if len(trajectories) < meta["n_trajectories"]:
        raise BagError(
            f"{bag}: {len(trajectories)} trajectories readable, {meta['n_trajectories']} "
            "were committed (truncated or corrupted); refusing it"
        )
    return BagContents(
        trajectories=trajectories,
        episode_ids=episodes,
        stamps=stamps,
        info=_custom_info(meta["custom"]),
        n_messages=counts,
        files=list(meta["files"]),
        unfinished=[n for n, f in zip(meta["files"], finished, strict=True) if not f],
    )


@dataclass(frozen=True)
class BagMessage:
    """One recorded message: its topic, recording time (ns since the epoch) and content."""

    topic: str
    log_time_ns: int
    message: Any


def typestore() -> Any:
    """A ``rosbags`` type store of ROS 2 Jazzy's messages plus every ``gdpsr_msgs`` message."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    types: dict[str, Any] = {}
    for msg in sorted(_find_msg_file("gdpsr_msgs", "Action").parent.glob("*.msg")):
        types.update(get_types_from_msg(msg.read_text(), f"gdpsr_msgs/msg/{msg.stem}"))
    store.register(types)
    return store


def read_messages(
    path: str | os.PathLike, topics: Iterable[str] | None = None
) -> list[BagMessage]:
    """Decode the messages on ``topics`` (every topic when None) of any rosbag2 folder.

    Unlike :func:`read_bag`, which checks a gdpsr recording and returns its trajectories, this
    reads whatever a bag holds (MCAP or SQLite 3 storage, any recorder) through ``rosbags``,
    with the ``gdpsr_msgs`` definitions registered, in recording order.
    """
    from rosbags.highlevel import AnyReader

    store = typestore()
    wanted = None if topics is None else set(topics)
    out: list[BagMessage] = []
    with AnyReader([Path(path)], default_typestore=store) as reader:
        conns = [c for c in reader.connections if wanted is None or c.topic in wanted]
        for conn, t_ns, raw in reader.messages(connections=conns):
            out.append(BagMessage(conn.topic, int(t_ns), reader.deserialize(raw, conn.msgtype)))
    return out


# --------------------------------------------------------------------------------- writing
def _stamp(t_ns: int) -> dict[str, int]:
    return {"sec": int(t_ns // 1_000_000_000), "nanosec": int(t_ns % 1_000_000_000)}


def trajectory_messages(
    trajectory: Trajectory, episode_id: int, t0_ns: int, dt_ns: int = 1_000_000
) -> Iterator[tuple[str, dict[str, Any], int]]:
    """Action/Observation messages (as dicts) re-creating a trajectory, e.g. from a checkpoint.

    Yields ``(msg_type, message, time_ns)`` pairs in the order they were exchanged; the stamps
    are synthetic (``t0_ns`` plus ``dt_ns`` per message).
    """
    n = len(trajectory)
    t = int(t0_ns)
    for i in range(n):
        header = {"stamp": _stamp(t), "frame_id": ""}
        a = int(trajectory.actions[i])
        yield ACTION_TYPE, {"header": header, "episode_id": episode_id, "step": i + 1,
                            "action": a}, t  # fmt: skip
        t += dt_ns
        last = i == n - 1
        yield OBSERVATION_TYPE, {
            "header": {"stamp": _stamp(t), "frame_id": ""},
            "episode_id": episode_id, "step": i + 1, "action": a,
            "observation": int(trajectory.observations[i]),
            "reward": float(trajectory.rewards[i]),
            "terminal": bool(last and trajectory.terminal),
            "truncated": bool(last and not trajectory.terminal),
        }, t  # fmt: skip
        t += dt_ns


class BagWriter:
    """Append-only recorder of trajectories (and any other topic) to a gdpsr bag.

    Parameters
    ----------
    path : path-like
        The bag folder. Created if missing; an existing gdpsr bag is checked (a damaged one is
        refused with :class:`BagError`, untouched), the unfinished file of a crashed recorder is
        rewritten complete, and this writer adds a new file.
    info : dict, optional
        Description of the run, stored JSON-encoded in ``metadata.yaml``'s ``custom_data``
        under ``gdpsr.<key>`` (e.g. ``n_actions``, ``n_observations``, ``world``, ``params``).
        Keys already in the bag keep their first value unless given again.
    action_topic, observation_topic : str
        Recorded topic names (fully qualified, as rosbag2 names them).
    fsync : bool
        fsync the file after every trajectory (in a background thread) and ``metadata.yaml``
        whenever it is rewritten (power-loss safety too).

    Attributes
    ----------
    n_trajectories : int
        Trajectories in the bag, those of earlier recorders included.
    repaired : list of str
        Files of crashed recorders this writer rewrote complete when it opened the bag.

    """

    def __init__(
        self,
        path: str | os.PathLike,
        info: dict[str, Any] | None = None,
        *,
        action_topic: str = ACTION_TOPIC,
        observation_topic: str = OBSERVATION_TOPIC,
        fsync: bool = True,
    ) -> None:
        from mcap.writer import CompressionType
        from mcap.writer import Writer as McapWriter

        self.path = Path(path)
        self.action_topic = action_topic
        self.observation_topic = observation_topic
        self.fsync = bool(fsync)
        self.repaired: list[str] = []
        self._topics: dict[str, tuple[str, int, str]] = {}  # topic -> (type, channel, qos)
        self._schemas: dict[str, tuple[int, Any]] = {}  # type -> (schema id, encoder)
        self._counts: dict[str, int] = {}  # messages per topic, whole bag
        self._types: dict[str, str] = {}  # topic -> type, whole bag
        self._files: list[str] = []
        self._committed: dict[str, int] = {}
        self._finished: list[str] = []
        self._custom: dict[str, str] = {}
        self._t_min, self._t_max = 2**63 - 1, 0
        self._file_counts: list[dict[str, Any]] = []
        self.n_trajectories = 0
        self._closed = False
        if (self.path / "metadata.yaml").exists():
            self._open_existing()
        elif self.path.exists() and any(self.path.iterdir()):
            raise BagError(f"{self.path} exists, is not empty and has no metadata.yaml")
        self.path.mkdir(parents=True, exist_ok=True)
        self._custom.update({"gdpsr.format": FORMAT, "gdpsr.version": VERSION})
        for key, value in (info or {}).items():
            self._custom[f"gdpsr.{key}"] = json.dumps(value, sort_keys=True, default=str)
        name = f"{self.path.name or 'bag'}_{len(self._files)}.mcap"
        while (self.path / name).exists():  # a stray file is never overwritten
            name = f"{self.path.name or 'bag'}_{len(self._files)}_{time.time_ns()}.mcap"
        self._name = name
        self._file = open(self.path / name, "xb")  # noqa: SIM115 - closed in close()
        self._sync = _BackgroundSync(self._file.fileno()) if self.fsync else None
        self._mcap = McapWriter(self._file, chunk_size=1 << 40, compression=CompressionType.ZSTD)
        self._mcap.start(profile="ros2", library="gdpsr recording")
        self._files.append(name)
        self._file_counts.append({"path": name, "message_count": 0, "t_min": 2**63 - 1,
                                  "t_max": 0})  # fmt: skip
        self.register(action_topic, ACTION_TYPE, qos=_STEP_QOS_YAML)
        self.register(observation_topic, OBSERVATION_TYPE, qos=_STEP_QOS_YAML)
        self._metadata_time = -float("inf")
        self._commit(metadata=True)  # the new file is in metadata.yaml before any message

    # ---- opening -----------------------------------------------------------------------
    def _open_existing(self) -> None:
        meta, per_file, finished = _read_records(self.path)
        records = [r for recs in per_file for r in recs]
        trajectories, _, _, _ = _trajectories_from(records, self.path)
        if len(trajectories) < meta["n_trajectories"]:
            raise BagError(
                f"{self.path}: {len(trajectories)} trajectories readable, "
                f"{meta['n_trajectories']} were committed; refusing it"
            )
        for name, recs, done in zip(meta["files"], per_file, finished, strict=True):
            if not done:
                self._rewrite_complete(self.path / name, recs)
                self.repaired.append(name)
        self._files = list(meta["files"])
        self._finished = list(self._files)
        self._custom = {k: str(v) for k, v in meta["custom"].items()}
        self.n_trajectories = len(trajectories)
        for name, recs in zip(self._files, per_file, strict=True):
            fc = {"path": name, "message_count": len(recs), "t_min": 2**63 - 1, "t_max": 0}
            for r in recs:
                self._counts[r.topic] = self._counts.get(r.topic, 0) + 1
                self._types[r.topic] = r.schema_name
                fc["t_min"] = min(fc["t_min"], r.log_time)
                fc["t_max"] = max(fc["t_max"], r.log_time)
            self._t_min, self._t_max = min(self._t_min, fc["t_min"]), max(self._t_max, fc["t_max"])
            self._file_counts.append(fc)
            self._committed[name] = (self.path / name).stat().st_size

    @staticmethod
    def _rewrite_complete(path: Path, records: Sequence[_Record]) -> None:
        """Rewrite a crashed recorder's file with its complete records and a summary."""
        from mcap.writer import CompressionType
        from mcap.writer import Writer as McapWriter

        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
        try:
            with os.fdopen(fd, "wb") as f:
                w = McapWriter(f, compression=CompressionType.ZSTD)
                w.start(profile="ros2", library="gdpsr recording (repaired)")
                schemas: dict[tuple[str, bytes], int] = {}
                channels: dict[str, int] = {}
                for r in records:
                    key = (r.schema_name, r.schema_data)
                    if key not in schemas:
                        schemas[key] = w.register_schema(r.schema_name, "ros2msg", r.schema_data)
                    if r.topic not in channels:
                        channels[r.topic] = w.register_channel(
                            r.topic, "cdr", schemas[key], r.channel_metadata
                        )
                    w.add_message(channels[r.topic], r.log_time, r.data, r.publish_time,
                                  r.sequence)  # fmt: skip
                w.finish()
                f.flush()
                os.fsync(f.fileno())
            os.chmod(tmp, 0o644)
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise

    # ---- writing -------------------------------------------------------------------------
    def register(
        self, topic: str, msg_type: str, schema_text: str | None = None, qos: str = ""
    ) -> None:
        """Declare ``topic`` with messages of ``msg_type`` (``pkg/msg/Name``).

        ``schema_text`` (``ros2msg`` with dependencies) defaults to the one built from the
        installed ``.msg`` files. Registering a topic again with the same type does nothing.
        """
        from mcap_ros2._dynamic import serialize_dynamic

        if topic in self._topics:
            if self._topics[topic][0] != msg_type:
                raise ValueError(f"topic {topic} is already recorded as {self._topics[topic][0]}")
            return
        if msg_type not in self._schemas:
            text = schema_text if schema_text is not None else message_definition(msg_type)
            schema_id = self._mcap.register_schema(msg_type, "ros2msg", text.encode())
            encoders = serialize_dynamic(msg_type, text)
            if msg_type not in encoders:
                raise ValueError(f"cannot build an encoder for {msg_type}")
            self._schemas[msg_type] = (schema_id, encoders[msg_type])
        metadata = {"offered_qos_profiles": qos} if qos else {}
        channel = self._mcap.register_channel(
            topic, "cdr", self._schemas[msg_type][0], metadata=metadata
        )
        self._topics[topic] = (msg_type, channel, qos)
        self._types[topic] = msg_type

    def write(
        self,
        topic: str,
        msg_type: str,
        msg: Any,
        time_ns: int | None = None,
        sequence: int = 0,
    ) -> None:
        """Write one message: a ROS message object, a dict of its fields, or its CDR bytes.

        Bytes (e.g. as published or taken, see :mod:`gdpsr_env.ros.wire`) are written as they
        are. It reaches the disk with the next :meth:`write_trajectory` (or :meth:`flush`).
        """
        if self._closed:
            raise ValueError("the bag writer is closed")
        self.register(topic, msg_type)
        _, channel, _ = self._topics[topic]
        data = msg if isinstance(msg, bytes) else self._schemas[msg_type][1](msg)
        t = time.time_ns() if time_ns is None else int(time_ns)
        self._mcap.add_message(channel, t, data, t, sequence)
        self._counts[topic] = self._counts.get(topic, 0) + 1
        fc = self._file_counts[-1]
        fc["message_count"] += 1
        fc["t_min"], fc["t_max"] = min(fc["t_min"], t), max(fc["t_max"], t)
        self._t_min, self._t_max = min(self._t_min, t), max(self._t_max, t)

    def write_trajectory(self, messages: Iterable[tuple[str, Any, int]]) -> int:
        """Write one completed trajectory and commit it; return its number in the bag.

        ``messages``: ``(msg_type, msg, time_ns)`` in order, Action and Observation types only
        (see :func:`trajectory_messages`); they go to the action and observation topics.
        """
        number = self.n_trajectories + 1
        for msg_type, msg, t in messages:
            topic = self.action_topic if msg_type == ACTION_TYPE else self.observation_topic
            if msg_type not in (ACTION_TYPE, OBSERVATION_TYPE):
                raise ValueError(f"not a trajectory message type: {msg_type}")
            self.write(topic, msg_type, msg, t, sequence=number)
        self.n_trajectories = number
        self._commit()
        return number

    def flush(self) -> None:
        """Commit what was written so far (without counting a trajectory), metadata included."""
        self._commit(metadata=True)

    def _commit(self, metadata: bool = False) -> None:
        self._mcap.flush()  # in the OS's hands: a crash of this process loses nothing now
        due = metadata or time.monotonic() - self._metadata_time >= METADATA_INTERVAL
        if self._sync is not None:
            if due:  # the metadata counts only what is on disk
                self._sync.drain()
                os.fsync(self._file.fileno())
            else:
                self._sync.request()
        # Read only by _write_metadata, which runs after a full sync (or with fsync off).
        self._committed[self._name] = self._file.tell()
        if due:
            self._write_metadata()

    def _write_metadata(self) -> None:
        custom = dict(self._custom)
        custom["gdpsr.trajectories"] = str(self.n_trajectories)
        custom["gdpsr.committed"] = json.dumps(self._committed, sort_keys=True)
        custom["gdpsr.finished"] = json.dumps(self._finished)
        count = sum(self._counts.values())
        start = self._t_min if count else 0
        duration = max(0, self._t_max - self._t_min) if count else 0
        topics = []
        for topic in sorted(self._types):
            qos = self._topics.get(topic, ("", 0, ""))[2]
            topics.append({
                "topic_metadata": {
                    "name": topic, "type": self._types[topic], "serialization_format": "cdr",
                    "offered_qos_profiles": qos, "type_description_hash": "",
                },
                "message_count": self._counts.get(topic, 0),
            })  # fmt: skip
        files = []
        for fc in self._file_counts:
            n = fc["message_count"]
            files.append({
                "path": fc["path"],
                "starting_time": {"nanoseconds_since_epoch": fc["t_min"] if n else 0},
                "duration": {"nanoseconds": max(0, fc["t_max"] - fc["t_min"]) if n else 0},
                "message_count": n,
            })  # fmt: skip
        doc = {"rosbag2_bagfile_information": {
            "version": ROSBAG2_VERSION,
            "storage_identifier": "mcap",
            "relative_file_paths": list(self._files),
            "duration": {"nanoseconds": duration},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": count,
            "topics_with_message_count": topics,
            "compression_format": "",
            "compression_mode": "",
            "files": files,
            "custom_data": custom,
            "ros_distro": "jazzy",
        }}  # fmt: skip
        # libyaml's emitter when PyYAML has it: rewriting the metadata after every trajectory
        # with the pure-Python one cost ~9 ms, more than the step loop of the trajectory.
        dumper = getattr(yaml, "CSafeDumper", yaml.SafeDumper)
        text = yaml.dump(doc, Dumper=dumper, sort_keys=False)
        _atomic_write_text(self.path / "metadata.yaml", text, self.fsync)
        if self.fsync:
            _fsync_dir(self.path)
        self._metadata_time = time.monotonic()

    def close(self) -> None:
        """Finish the MCAP file (summary, footer) and the metadata; idempotent."""
        if self._closed:
            return
        self._closed = True
        if self._sync is not None:
            self._sync.stop()  # a failed background sync is retried by the fsync below
        self._mcap.finish()
        self._file.flush()
        if self.fsync:
            os.fsync(self._file.fileno())
        self._committed[self._name] = self._file.tell()
        self._file.close()
        self._finished.append(self._name)
        self._write_metadata()

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

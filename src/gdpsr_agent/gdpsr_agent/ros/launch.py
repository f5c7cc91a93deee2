"""Launching the gdpsr nodes without ros2launch: start, watch, stop, by PID; their params.

The nodes, their names, namespaces and parameters are those of the ROS 2 launch file
``share/gdpsr_agent/launch/gdpsr.launch.xml`` (the one ``ros2 launch gdpsr_agent
gdpsr.launch.xml`` runs under a full install), read here with the standard library: its
``<arg>`` defaults, ``NAME:=VALUE`` overrides, ``$(var ...)``/``$(find-pkg-share ...)``
substitutions and ``if``/``unless`` conditions. Each node is started the way ``ros2 run`` would
(through ``scripts/run``) with the launch file's remappings and parameters, writes its own log
file, and is stopped with SIGINT (then SIGKILL after a grace period). If a node dies on its own,
the launcher says which, with its exit code and the tail of its log, and stops the others. A
script that starts nodes and is sent SIGTERM stops them as on Ctrl-C (its ``finally:
stop_all()`` runs). :func:`write_params` writes the nodes' params file of one learning run.

The machinery that ``scripts/launch`` (:mod:`gdpsr_agent.tools.launch`, its command line), the
demo, ``scripts/experiment --through-ros`` and the benchmarks share. It imports no rclpy: the
nodes run in processes of their own.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import threading
import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

__all__ = [
    "LAUNCH_FILE",
    "ROOT",
    "RUN",
    "Launch",
    "LaunchFileError",
    "LaunchNode",
    "default_params",
    "interrupt_on_sigterm",
    "launch_file",
    "log_tail",
    "package_share",
    "read_launch",
    "write_params",
]


def _repo_root() -> Path:
    """The checkout the scripts run from.

    ``$GDPSR_ROOT`` (set by scripts/env.sh), else the source tree this module lies in, else the
    working directory.
    """
    if os.environ.get("GDPSR_ROOT"):
        return Path(os.environ["GDPSR_ROOT"])
    tree = Path(__file__).resolve().parents[4]  # src/gdpsr_agent/gdpsr_agent/ros/launch.py
    return tree if (tree / "scripts" / "run").is_file() else Path.cwd()


ROOT = _repo_root()
RUN = ROOT / "scripts" / "run"

LAUNCH_FILE = "gdpsr.launch.xml"


class LaunchFileError(ValueError):
    """A launch file this reader cannot follow: bad XML, an unknown tag or substitution."""


def package_share(package: str) -> Path:
    """``share/<package>`` of the first prefix of ``AMENT_PREFIX_PATH`` that has it.

    As ``$(find-pkg-share)`` finds it: through the ament index; the source tree when the
    package is not installed.
    """
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(":"):
        index = Path(prefix) / "share" / "ament_index" / "resource_index" / "packages" / package
        if prefix and index.is_file():
            return Path(prefix) / "share" / package
    source = ROOT / "src" / package
    if source.is_dir():
        return source
    raise LaunchFileError(f"package {package!r} not found (is the workspace sourced?)")


def launch_file() -> Path:
    """The installed ``share/gdpsr_agent/launch/gdpsr.launch.xml`` (else the source tree's)."""
    path = package_share("gdpsr_agent") / "launch" / LAUNCH_FILE
    return path if path.is_file() else ROOT / "src" / "gdpsr_agent" / "launch" / LAUNCH_FILE


def default_params() -> Path:
    """The installed defaults, ``share/gdpsr_agent/config/gdpsr.yaml``."""
    path = package_share("gdpsr_agent") / "config" / "gdpsr.yaml"
    return path if path.is_file() else ROOT / "src" / "gdpsr_agent" / "config" / "gdpsr.yaml"


@dataclass(frozen=True)
class LaunchNode:
    """One ``<node>`` of the launch file, its substitutions done.

    ``params`` are in the file's order (later ones win): ``("from", path)`` for a params file,
    ``(name, value)`` for one parameter.
    """

    package: str
    executable: str
    name: str
    namespace: str
    params: tuple[tuple[str, str], ...]
    enabled: bool

    @property
    def key(self) -> str:
        """Short name of the node in logs and :meth:`Launch.start`: ``env``, ``agent``..."""
        return self.name.removeprefix("gdpsr_").removeprefix("policy_")

    def ros_args(self) -> list[str]:
        """The ``--ros-args`` that launch_ros gives the node: name, namespace, parameters."""
        args = ["--ros-args", "-r", f"__node:={self.name}"]
        if self.namespace:
            args += ["-r", f"__ns:={self.namespace}"]
        for name, value in self.params:
            args += ["--params-file", value] if name == "from" else ["-p", f"{name}:={value}"]
        return args


_SUBSTITUTION = re.compile(r"\$\(([a-z-]+)\s+([^()\s]+)\)")
_TRUE, _FALSE = {"true", "1"}, {"false", "0"}


def _substitute(text: str, args: Mapping[str, str]) -> str:
    def one(m: re.Match[str]) -> str:
        kind, value = m.group(1), m.group(2)
        if kind == "var":
            if value not in args:
                raise LaunchFileError(f"$(var {value}): no such launch argument")
            return args[value]
        if kind == "find-pkg-share":
            return str(package_share(value))
        raise LaunchFileError(f"unsupported substitution $({kind} ...)")

    out = _SUBSTITUTION.sub(one, text)
    if "$(" in out:
        raise LaunchFileError(f"unsupported substitution in {text!r}")
    return out


def _absolute(namespace: str) -> str:
    """A relative namespace made absolute, as launch_ros does (rcl's ``__ns`` needs it)."""
    namespace = namespace.strip()
    return namespace if not namespace or namespace.startswith("/") else f"/{namespace}"


def _condition(element: ET.Element, args: Mapping[str, str]) -> bool:
    enabled = True
    for attr, want in (("if", True), ("unless", False)):
        raw = element.get(attr)
        if raw is None:
            continue
        value = _substitute(raw, args).strip().lower()
        if value not in _TRUE | _FALSE:
            raise LaunchFileError(f"{attr}={raw!r} is {value!r}, not true/false")
        enabled = enabled and ((value in _TRUE) == want)
    return enabled


def read_launch(
    path: Path | None = None, overrides: Mapping[str, str] | None = None
) -> tuple[dict[str, str], list[LaunchNode]]:
    """Read a launch XML file; return its arguments' values and its nodes.

    ``overrides`` are ``NAME:=VALUE`` launch arguments; an unknown one, an argument without a
    default and not given, or anything else outside the ``<launch>``/``<arg>``/``<node>``/
    ``<param>`` subset this reader follows raise :class:`LaunchFileError`.
    """
    path = path or launch_file()
    try:
        root = ET.parse(path).getroot()
    except (OSError, ET.ParseError) as exc:
        raise LaunchFileError(f"{path}: {exc}") from exc
    if root.tag != "launch":
        raise LaunchFileError(f"{path}: the root element is <{root.tag}>, not <launch>")
    given = dict(overrides or {})
    args: dict[str, str] = {}
    nodes: list[LaunchNode] = []
    for element in root:
        if element.tag == "arg":
            name = element.get("name")
            if not name:
                raise LaunchFileError(f"{path}: an <arg> without a name")
            if name in given:
                args[name] = given.pop(name)
            elif element.get("default") is not None:
                args[name] = _substitute(element.get("default", ""), args)
            else:
                raise LaunchFileError(f"launch argument {name!r} is required: {name}:=VALUE")
        elif element.tag == "node":
            params = []
            for child in element:
                if child.tag != "param":
                    raise LaunchFileError(f"{path}: <{child.tag}> in a <node> is not supported")
                if child.get("from") is not None:
                    params.append(("from", _substitute(child.get("from", ""), args)))
                else:
                    name, value = child.get("name"), child.get("value")
                    if not name or value is None:
                        raise LaunchFileError(f"{path}: a <param> needs from= or name= value=")
                    params.append((name, _substitute(value, args)))
            try:
                nodes.append(
                    LaunchNode(
                        package=_substitute(element.attrib["pkg"], args),
                        executable=_substitute(element.attrib["exec"], args),
                        name=_substitute(element.attrib["name"], args),
                        namespace=_absolute(_substitute(element.get("namespace", ""), args)),
                        params=tuple(params),
                        enabled=_condition(element, args),
                    )
                )
            except KeyError as exc:
                raise LaunchFileError(f"{path}: a <node> without {exc.args[0]}=") from exc
        else:
            raise LaunchFileError(f"{path}: <{element.tag}> is not supported by scripts/launch")
    if given:
        raise LaunchFileError(
            f"unknown launch argument(s) {sorted(given)}; {path.name} declares {sorted(args)}"
        )
    return args, nodes


def log_tail(path: Path, lines: int = 20) -> str:
    """The last ``lines`` lines of a log file."""
    try:
        return "\n".join(path.read_text(errors="replace").splitlines()[-lines:])
    except OSError:
        return "(no log)"


def _interrupt(signum, _frame) -> None:
    raise KeyboardInterrupt(f"signal {signum}")


def interrupt_on_sigterm() -> None:
    """Make SIGTERM raise KeyboardInterrupt in this script, as SIGINT does.

    SIGTERM's default action ends the script at once, without its ``finally`` blocks, and what
    it started would go on running, orphaned: the nodes of a :class:`Launch`, an experiment's
    worker processes (joblib terminates them when the interrupt reaches it). Installed only
    from the main thread and only where SIGTERM still has its default action (a script with its
    own handler keeps it).
    """
    if threading.current_thread() is not threading.main_thread():
        return
    if signal.getsignal(signal.SIGTERM) is signal.SIG_DFL:
        signal.signal(signal.SIGTERM, _interrupt)


@dataclass
class Launch:
    """A set of node processes started together and stopped together.

    The nodes are the launch file's (:func:`read_launch`), with ``params`` as its
    ``params_file``, ``namespace`` as its ``namespace`` and ``arguments`` for the rest of its
    launch arguments.
    """

    log_dir: Path
    params: Path | None = None
    namespace: str = ""
    arguments: Mapping[str, str] = field(default_factory=dict)
    procs: dict[str, subprocess.Popen] = field(default_factory=dict)
    logs: dict[str, Path] = field(default_factory=dict)
    started: dict[str, LaunchNode] = field(default_factory=dict)

    def nodes(self) -> list[LaunchNode]:
        """The launch file's nodes (those its conditions leave out included), in its order."""
        overrides = dict(self.arguments)
        if self.params is not None:
            overrides["params_file"] = str(self.params)
        if self.namespace:
            overrides["namespace"] = self.namespace
        return read_launch(None, overrides)[1]

    def node(self, key: str) -> LaunchNode:
        """The launch file's node of short name ``key`` (``env``, ``agent``, ``runner``)."""
        found = {n.key: n for n in self.nodes()}
        if key not in found:
            raise KeyError(f"no node {key!r} in {launch_file()} (it has {sorted(found)})")
        return found[key]

    def start(self, key: str, extra: Sequence[str] = ()) -> subprocess.Popen:
        """Start node ``key`` of the launch file with ``extra`` ROS arguments.

        A node is started when asked for, whatever the launch file's condition on it.
        """
        node = self.node(key)
        package, executable = node.package, node.executable
        interrupt_on_sigterm()
        self.log_dir.mkdir(parents=True, exist_ok=True)
        ros_args = node.ros_args() + list(extra)
        log = self.log_dir / f"{key}.log"
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        with open(log, "ab") as out:
            proc = subprocess.Popen(
                [str(RUN), package, executable, *ros_args],
                stdout=out,
                stderr=subprocess.STDOUT,
                env=env,
                cwd=ROOT,
            )
        self.procs[key], self.logs[key], self.started[key] = proc, log, node
        return proc

    def dead(self) -> list[tuple[str, int]]:
        """Nodes that exited, with their exit codes."""
        return [(k, p.returncode) for k, p in self.procs.items() if p.poll() is not None]

    def report_death(self, key: str, code: int) -> str:
        """A message saying which node died, how, and what it last logged."""
        how = f"signal {-code}" if code < 0 else f"exit code {code}"
        return (
            f"node '{key}' ({self.started[key].executable}) stopped with {how}; last lines of "
            f"{self.logs[key]}:\n{log_tail(self.logs[key])}"
        )

    def stop(self, key: str, grace: float = 10.0) -> int | None:
        """Stop one node: SIGINT, then SIGKILL after ``grace`` seconds; return its exit code."""
        proc = self.procs.get(key)
        if proc is None:
            return None
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(grace)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        return proc.returncode

    def stop_all(self, grace: float = 10.0) -> dict[str, int | None]:
        """Stop every node, the last started first."""
        return {key: self.stop(key, grace) for key in reversed(list(self.procs))}


#: The keys of :func:`write_params`'s ``params``: required, then optional.
_RUN_KEYS = ("world", "seed", "mode", "budget", "eval_every", "eval_episodes", "checkpoint_dir")
_OPTIONAL_RUN_KEYS = (
    "preset", "epsilon", "fqi_iterations", "sync_learning", "first_batch", "bag_path",
    "learner", "agent_params",
)  # fmt: skip


def write_params(path: Path, params: Mapping[str, Any]) -> None:
    """Write the nodes' params YAML of one learning run.

    Parameters
    ----------
    path : Path
        The YAML file to write (the ``params_file`` of :class:`Launch`).
    params : mapping
        The run: ``world``, ``seed`` (of the env and the agent), ``mode``, ``budget`` (the
        agent's ``max_trajectories``), ``eval_every``, ``eval_episodes`` (also the policy
        runner's ``episodes``) and ``checkpoint_dir``; optionally ``preset`` (absent or None:
        the default learner), ``epsilon`` and ``fqi_iterations`` (absent or None: the
        preset's), ``learner`` (absent or empty: the preset's), ``sync_learning`` (default
        true: acting waits for each relearn),
        ``first_batch`` and ``bag_path`` (absent or empty: the agent's defaults; ``"off"``: no
        recording), ``agent_params`` (more agent parameters, by name, e.g. the learner's).

    Raises
    ------
    ValueError
        If a required key is missing or a key is unknown.

    """
    missing = [k for k in _RUN_KEYS if k not in params]
    unknown = sorted(set(params) - {*_RUN_KEYS, *_OPTIONAL_RUN_KEYS})
    if missing or unknown:
        raise ValueError(f"write_params: missing keys {missing}, unknown keys {unknown}")
    agent = {"preset": str(params.get("preset") or "default"), "mode": params["mode"]}
    if params.get("epsilon") is not None:
        agent["epsilon"] = float(params["epsilon"])
    if params.get("fqi_iterations") is not None:
        agent["fqi_iterations"] = int(params["fqi_iterations"])
    if params.get("learner"):  # another learner than the preset's (a kind or module:Class)
        agent["learner"] = str(params["learner"])
    conf = {
        "/**/gdpsr_env": {
            "ros__parameters": {"world": str(params["world"]), "seed": params["seed"]}
        },
        "/**/gdpsr_agent": {
            "ros__parameters": {
                **agent,
                "max_trajectories": params["budget"],
                "eval_every": params["eval_every"],
                "eval_episodes": params["eval_episodes"],
                "seed": params["seed"],
                # simulated world: the schedule of Algorithm 1 (acting waits for each relearn)
                "sync_learning": bool(params.get("sync_learning", True)),
                "checkpoint_dir": str(params["checkpoint_dir"]),
            }
        },
        "/**/gdpsr_policy_runner": {
            "ros__parameters": {
                "episodes": params["eval_episodes"],
                "exit_when_done": False,
            }
        },
    }
    if params.get("first_batch"):
        conf["/**/gdpsr_agent"]["ros__parameters"]["first_batch"] = int(params["first_batch"])
    conf["/**/gdpsr_agent"]["ros__parameters"].update(params.get("agent_params") or {})
    if params.get("bag_path"):  # default: <checkpoint_dir>/bag; "off": no recording
        conf["/**/gdpsr_agent"]["ros__parameters"]["bag_path"] = str(params["bag_path"])
    path.write_text(yaml.safe_dump(conf, sort_keys=False))

"""Robot-style launch of the gdpsr nodes without ros2launch: start, watch, stop, by PID.

Each node is started the way ``ros2 run`` would (through ``scripts/run``) with the same params
YAML (one section per node name) and an optional namespace, writes its own log file, and is
stopped with SIGINT (then SIGKILL after a grace period). If a node dies on its own, the launcher
says which, with its exit code and the tail of its log, and stops the others. A script that
starts nodes and is sent SIGTERM stops them as on Ctrl-C (its ``finally: stop_all()`` runs).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path


def _repo_root() -> Path:
    """The checkout the scripts run from.

    ``$GDPSR_ROOT`` (set by scripts/env.sh), else the source tree this module lies in, else the
    working directory.
    """
    if os.environ.get("GDPSR_ROOT"):
        return Path(os.environ["GDPSR_ROOT"])
    tree = Path(__file__).resolve().parents[4]  # src/gdpsr_agent/gdpsr_agent/tools/launch.py
    return tree if (tree / "scripts" / "run").is_file() else Path.cwd()


ROOT = _repo_root()
RUN = ROOT / "scripts" / "run"

#: (package, executable, node name) of every node the launcher knows.
NODES = {
    "env": ("gdpsr_env", "env_node", "gdpsr_env"),
    "agent": ("gdpsr_agent", "agent_node", "gdpsr_agent"),
    "runner": ("gdpsr_agent", "policy_runner", "gdpsr_policy_runner"),
}


def default_params() -> Path:
    """The installed defaults, ``share/gdpsr_agent/config/gdpsr.yaml``."""
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(":"):
        path = Path(prefix) / "share" / "gdpsr_agent" / "config" / "gdpsr.yaml"
        if path.is_file():
            return path
    return ROOT / "src" / "gdpsr_agent" / "config" / "gdpsr.yaml"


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
    """A set of node processes started together and stopped together."""

    log_dir: Path
    params: Path | None = None
    namespace: str = ""
    procs: dict[str, subprocess.Popen] = field(default_factory=dict)
    logs: dict[str, Path] = field(default_factory=dict)

    def start(self, key: str, extra: Sequence[str] = ()) -> subprocess.Popen:
        """Start node ``key`` (see :data:`NODES`) with ``extra`` ROS arguments."""
        package, executable, _name = NODES[key]
        interrupt_on_sigterm()
        self.log_dir.mkdir(parents=True, exist_ok=True)
        ros_args = ["--ros-args", "--params-file", str(self.params or default_params())]
        if self.namespace:
            ros_args += ["-r", f"__ns:={self.namespace}"]
        ros_args += list(extra)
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
        self.procs[key], self.logs[key] = proc, log
        return proc

    def dead(self) -> list[tuple[str, int]]:
        """Nodes that exited, with their exit codes."""
        return [(k, p.returncode) for k, p in self.procs.items() if p.poll() is not None]

    def report_death(self, key: str, code: int) -> str:
        """A message saying which node died, how, and what it last logged."""
        how = f"signal {-code}" if code < 0 else f"exit code {code}"
        return (
            f"node '{key}' ({NODES[key][1]}) stopped with {how}; last lines of "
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


def main(argv: Sequence[str] | None = None) -> int:
    """Command line of ``scripts/launch``."""
    import argparse

    parser = argparse.ArgumentParser(
        prog="scripts/launch",
        description="Start the gdpsr env and agent nodes (and optionally the policy runner), "
        "each with one log file; Ctrl-C or SIGTERM stops them all.",
    )
    parser.add_argument(
        "--params",
        type=Path,
        help="params YAML (default: the installed share/gdpsr_agent/config/gdpsr.yaml)",
    )
    parser.add_argument("--namespace", default="", help="namespace of every node, e.g. /robot1")
    parser.add_argument("--runner", action="store_true", help="also start the policy runner")
    parser.add_argument(
        "--no-env",
        action="store_true",
        help="do not start the env node (an environment or robot is served elsewhere)",
    )
    parser.add_argument(
        "--log-dir",
        type=Path,
        default=None,
        help="folder of the log files (default runs/launch-<time>)",
    )
    args = parser.parse_args(argv)
    if args.params is not None and not args.params.is_file():
        parser.error(f"params file not found: {args.params}")
    log_dir = args.log_dir or ROOT / "runs" / time.strftime("launch-%Y%m%d-%H%M%S")
    launch = Launch(log_dir, args.params, args.namespace)
    keys = ([] if args.no_env else ["env"]) + ["agent"] + (["runner"] if args.runner else [])

    stopping = False

    def on_signal(signum, _frame):
        nonlocal stopping
        stopping = True

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    for key in keys:
        proc = launch.start(key)
        print(
            f"[launch] started {key} ({NODES[key][1]}) pid {proc.pid}, log {launch.logs[key]}",
            flush=True,
        )
    code = 0
    while not stopping:
        dead = launch.dead()
        if dead:
            key, rc = dead[0]
            print(f"[launch] {launch.report_death(key, rc)}", file=sys.stderr, flush=True)
            code = 1 if rc != 0 else 0
            break
        time.sleep(0.2)
    codes = launch.stop_all()
    print(f"[launch] stopped: {', '.join(f'{k} ({c})' for k, c in codes.items())}", flush=True)
    return code


if __name__ == "__main__":
    sys.exit(main())

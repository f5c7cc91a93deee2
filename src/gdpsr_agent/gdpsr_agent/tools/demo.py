"""The main job: the env and agent nodes learn a world together, then the runner evaluates.

Starts the env node and the agent node (as ``ros2 run`` would, through ``scripts/run``), shows
the agent's progress from its latched ``learning_status``, stops learning at the trajectory
budget, saves the checkpoint, evaluates the final policy with the policy runner (which acts
from the published ``PolicySnapshot`` alone), compares it with the oracle's optimum, and
writes a learning-curve PNG, the checkpoint and a summary under ``runs/<timestamp>/``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

from gdpsr_agent.figures import plot_learning_curve
from gdpsr_agent.params import PRESET_DEFAULTS, PRESET_LEARNERS, PRESETS, agent_names, coerce
from gdpsr_agent.ros.launch import ROOT, Launch, log_tail, write_params
from gdpsr_agent.ros.status_client import StatusClient
from gdpsr_agent.worlds import load_problem, oracle_values


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    """Command line of ``scripts/demo``."""
    p = argparse.ArgumentParser(
        prog="scripts/demo",
        description="Learn a world with the gdpsr env and agent nodes over ROS 2 (DDS on "
        "loopback), then evaluate the learned policy with the policy runner against the "
        "oracle's optimum. Writes runs/<timestamp>/{learning_curve.png, checkpoint.*, "
        "summary.json, *.log}.",
    )
    p.add_argument(
        "--world", default="gw25", help="gw25, gw47, tiger, or a .map/.pomdp path (default gw25)"
    )
    p.add_argument(
        "--preset",
        default="default",
        choices=list(PRESETS),
        help="the agent's learner: default (a suffix-tree model planned by value iteration) or "
        "paper (the paper's TPSR + fitted Q iteration, with its settings). Default: default",
    )
    p.add_argument(
        "--learner",
        default="",
        metavar="KIND",
        help="another learner than the preset's (the agent's -p learner:=KIND): suffix, tpsr, "
        "psr (the predictive-state learner), or module:Class of a plugin; the preset still "
        "sets epsilon and the first batch. Default: the preset's",
    )
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="an agent parameter of the learner (its -p NAME:=VALUE; an int, a float, "
        "true / false or a string), "
        "e.g. --learner psr --set psr_explore=novelty; repeatable",
    )
    p.add_argument(
        "--mode",
        default="adaptive",
        choices=["adaptive", "regular"],
        help="adaptive: goal-directed epsilon-greedy sampling (the paper); regular: "
        "uniform random sampling (the baseline). Default adaptive",
    )
    p.add_argument(
        "--epsilon",
        type=float,
        default=None,
        help="exploration (default: the preset's, 0.1; paper 0.2)",
    )
    p.add_argument(
        "--budget", type=int, default=600, help="training trajectories (default 600, the paper's)"
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the env and the agent")
    p.add_argument(
        "--eval-every",
        type=int,
        default=50,
        help="greedy evaluation round every this many trajectories (default 50)",
    )
    p.add_argument(
        "--eval-episodes",
        type=int,
        default=100,
        help="episodes per evaluation, and for the final runner evaluation",
    )
    p.add_argument(
        "--fqi-iterations",
        type=int,
        default=None,
        help="FQI iterations of the paper's learner (default 100)",
    )
    p.add_argument("--out", type=Path, default=None, help="output folder (runs/<timestamp>)")
    p.add_argument(
        "--foxglove",
        action="store_true",
        help="watch it live in Foxglove: turns on the nodes' visual topics and starts "
        "scripts/foxglove beside them (ws://127.0.0.1:PORT, this machine only)",
    )
    p.add_argument(
        "--foxglove-port", type=int, default=8765, help="the bridge's port (default 8765; 0: any)"
    )
    p.add_argument(
        "--timeout",
        type=float,
        default=3600.0,
        help="give up after this many seconds (default 3600)",
    )
    args = p.parse_args(argv)
    from gdpsr_agent.learners import load_learner

    try:
        cls = load_learner(args.learner or PRESET_LEARNERS[args.preset])
    except (ValueError, ImportError, AttributeError) as error:
        p.error(f"--learner {args.learner!r}: {error}")
    args.learner_label = str(cls.label) if args.learner else LEARNER_NAMES[args.preset]
    args.agent_params = learner_settings(p, cls, args.set)
    if args.epsilon is None:
        args.epsilon = PRESET_DEFAULTS[args.preset]["epsilon"]
    if args.budget < 1 or not 0.0 <= args.epsilon <= 1.0:
        p.error("--budget must be >= 1 and --epsilon in [0, 1]")
    return args


def learner_settings(p: argparse.ArgumentParser, cls: type, items: list[str]) -> dict:
    """``--set NAME=VALUE`` items as agent parameters of ``cls`` (exit 2 on a bad one).

    Only the learner's own parameters (those the run's options do not set already), each
    value read by :func:`~gdpsr_agent.params.coerce`, then checked against the learner's table.
    """
    names = agent_names(cls)
    taken = {"epsilon", "mode", "seed", "fqi_iterations"}  # the demo's own options
    out = {}
    for item in items:
        name, sep, text = item.partition("=")
        if not sep or name not in names or name in taken:
            allowed = ", ".join(sorted(set(names) - taken))
            p.error(f"--set {item!r}: not NAME=VALUE of a parameter of {cls.__name__} "
                    f"({allowed})")  # fmt: skip
        value = coerce(text)
        reason = cls.param(names[name]).check(value)
        if reason:
            p.error(f"--set {item!r}: {name} {reason}")
        out[name] = value
    return out


#: What each preset's learner is, in the printout.
LEARNER_NAMES = {"default": "suffix model + value iteration", "paper": "TPSR + FQI (paper)"}


def run_params(args: argparse.Namespace, run_dir: Path) -> dict:
    """The run's settings for :func:`~gdpsr_agent.ros.launch.write_params`, from the command line.

    The agent checkpoints (and records its bag) under ``run_dir``.
    """
    run = ("world", "seed", "preset", "mode", "epsilon", "budget", "eval_every", "eval_episodes")
    keys = (*run, "fqi_iterations", "learner", "agent_params")
    return {**{k: getattr(args, k, None) for k in keys}, "checkpoint_dir": run_dir}


def judged_by_return(world: str) -> bool:
    """Whether ``world`` has rewards and no terminal state (the classic benchmarks).

    Such a world is judged by its return: no episode there can succeed.
    """
    p = load_problem(world)
    return not p.terminal.any() and bool((p.R != 0).any())


def progress_line(t0: float, s, budget: int, by_return: bool = False) -> str:
    """One line of progress from a LearningStatus.

    ``by_return`` (a world judged by return, :func:`judged_by_return`): the latest
    evaluation's mean return per episode, next to its success.
    """
    if s.eval_episodes:
        success = f"success {s.last_success:.2f}"
        if by_return:
            success += f", return {s.last_return:.2f}"
        success += f" (at {s.last_success_trajectories})"
    else:
        success = "success  -  " + (", return  -  " if by_return else "")
    return (
        f"[{time.monotonic() - t0:7.1f} s] iteration {s.iteration:3d} | trajectories "
        f"{s.n_trajectories:4d}/{budget} | {success} | relearn {s.relearn_seconds:5.2f} s"
        f" | replan {s.replan_seconds:5.2f} s"
    )


#: With --foxglove: what turns on each node's visual topics (docs/usage.md, "Seeing it").
VISUAL_PARAMS = {"env": ["-p", "visualize:=true"], "agent": ["-p", "publish_markers:=true"]}


def start_bridge(run_dir: Path, port: int) -> subprocess.Popen:
    """Start ``scripts/foxglove`` on 127.0.0.1:``port``, its output in ``run_dir/foxglove.log``."""
    log = run_dir / "foxglove.log"
    with open(log, "ab") as out:
        proc = subprocess.Popen(
            [str(ROOT / "scripts" / "foxglove"), "--port", str(port)],
            stdout=out,
            stderr=subprocess.STDOUT,
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
            cwd=ROOT,
        )
    deadline = time.monotonic() + 60
    listening = re.compile(r"listening on (ws://\S+)")
    while not (m := listening.search(log.read_text(errors="replace"))):
        if proc.poll() is not None or time.monotonic() > deadline:
            stop_bridge(proc)
            raise RuntimeError(f"the Foxglove bridge did not start; {log}:\n{log_tail(log)}")
        time.sleep(0.1)
    print(
        f"started the Foxglove bridge (pid {proc.pid}, log {log}): in Foxglove, Open connection"
        f" -> Foxglove WebSocket -> {m.group(1)}; layout "
        "share/gdpsr_agent/foxglove/gdpsr.json",
        flush=True,
    )
    return proc


def stop_bridge(proc: subprocess.Popen) -> None:
    """Stop the bridge this demo started: SIGINT, then SIGKILL after 10 s."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)


def main(argv: list[str] | None = None) -> int:
    """Run the main job; return 0 on success."""
    args = parse_args(argv)
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    run_dir = (args.out or ROOT / "runs" / time.strftime("%Y%m%d-%H%M%S")).resolve()
    run_dir.mkdir(parents=True, exist_ok=True)
    params = run_dir / "params.yaml"
    write_params(params, run_params(args, run_dir))
    print(
        f"gdpsr demo: world {args.world}, learner {args.learner_label} (preset "
        f"{args.preset}{''.join(f', {k} {v}' for k, v in args.agent_params.items())}), "
        f"mode {args.mode}, epsilon {args.epsilon}, budget {args.budget} "
        f"trajectories, seed {args.seed}\noutput: {run_dir}",
        flush=True,
    )

    launch = Launch(run_dir, params)
    watcher = StatusClient("gdpsr_demo")
    t0 = time.monotonic()
    code = 1
    bridge: subprocess.Popen | None = None
    try:
        for key in ("env", "agent"):
            proc = launch.start(key, VISUAL_PARAMS[key] if args.foxglove else ())
            print(f"started {key} node (pid {proc.pid}, log {launch.logs[key]})", flush=True)
        if args.foxglove:
            try:
                bridge = start_bridge(run_dir, args.foxglove_port)
            except RuntimeError as exc:
                print(exc, file=sys.stderr)
                return 1
        shown: tuple | None = None
        by_return = judged_by_return(args.world)
        while True:
            dead = launch.dead()
            if dead:
                print(launch.report_death(*dead[0]), file=sys.stderr)
                return 1
            s = watcher.latest()
            if s is not None:
                key = (s.iteration, s.last_success_trajectories, s.done)
                if key != shown and (s.iteration or s.done):
                    shown = key
                    print(progress_line(t0, s, args.budget, by_return), flush=True)
                if s.done:
                    break
            if time.monotonic() - t0 > args.timeout:
                print(f"timed out after {args.timeout} s", file=sys.stderr)
                return 1
            time.sleep(0.2)
        learn_seconds = time.monotonic() - t0
        points = sorted(
            {
                (m.last_success_trajectories, m.last_success)
                for m in watcher.statuses
                if m.eval_episodes
            }
        )
        saved = watcher.call_save(str(run_dir / "checkpoint"))
        if saved is not None and saved.success:
            print(f"checkpoint: {saved.path}.npz/.json ({saved.n_trajectories} trajectories)")
        # The agent stays up, idle, so its latched PolicySnapshot reaches the runner, which
        # acts greedily in the same env from the snapshot alone.
        print(
            f"evaluating the final policy with the policy runner ({args.eval_episodes} episodes)",
            flush=True,
        )
        launch.start("runner")
        deadline = time.monotonic() + args.timeout
        while (watcher.result is None or not watcher.result.done) and time.monotonic() < deadline:
            dead = launch.dead()
            if dead:
                print(launch.report_death(*dead[0]), file=sys.stderr)
                return 1
            time.sleep(0.2)
        r = watcher.result
        oracle = oracle_values(args.world, random=True)
        final = (args.budget, r.success_rate) if r is not None else None
        title = (
            f"{args.world}: {args.learner_label}, {args.mode}, epsilon {args.epsilon}, "
            f"seed {args.seed}"
        )
        plot_learning_curve(run_dir / "learning_curve.png", points, final, oracle, title)
        summary = {
            "world": str(args.world),
            "preset": args.preset,
            "learner": args.learner or None,
            "learner_params": args.agent_params,
            "mode": args.mode,
            "epsilon": args.epsilon,
            "budget": args.budget,
            "seed": args.seed,
            "learn_seconds": learn_seconds,
            "curve": [{"trajectories": n, "success": v} for n, v in points],
            "final": None
            if r is None
            else {
                "episodes": r.episodes,
                "success": r.success_rate,
                "ci": [r.ci_low, r.ci_high],
                "policy_iteration": r.policy_iteration,
                **_returns_of(r),
            },
            "oracle": oracle,
        }
        (run_dir / "summary.json").write_text(json.dumps(summary, indent=2))
        # A world without terminal states is judged by return; the oracle's values are
        # undiscounted returns at the step limit (for a gridworld: success probabilities).
        goal = bool(load_problem(args.world).terminal.any())
        measure = "success" if goal else "return"
        print()
        print(f"{'world ' + str(args.world):28s} {measure:>8s}   95% CI")
        print("-" * 52)
        if r is not None:
            rets = _returns_of(r)
            value, ci = (
                (r.success_rate, (r.ci_low, r.ci_high))
                if goal
                else (r.mean_return, tuple(rets.get("return_ci", (math.nan, math.nan))))
            )
            print(
                f"{'learned policy (runner)':28s} {value:8.3f}   "
                f"[{ci[0]:.3f}, {ci[1]:.3f}] over {r.episodes} episodes"
            )
            if goal:
                print(f"{'  its mean return':28s} {r.mean_return:8.3f}")
        exact = "exact" if oracle["pomdp_exact"] else "point-based bound"
        print(f"{'POMDP optimum (' + exact + ')':28s} {oracle['pomdp']:8.3f}")
        print(f"{'MDP optimum (fully obs.)':28s} {oracle['mdp']:8.3f}")
        print(f"{'uniform random (exact)':28s} {oracle['random']:8.3f}")
        print(
            f"\nlearned in {learn_seconds:.1f} s; learning curve: "
            f"{run_dir / 'learning_curve.png'}; summary: {run_dir / 'summary.json'}"
        )
        code = 0
    finally:
        if bridge is not None:
            stop_bridge(bridge)
        codes = launch.stop_all()
        watcher.close()
        bad = {k: c for k, c in codes.items() if c not in (0, None)}
        if bad:
            print(f"nodes exited with codes {bad}", file=sys.stderr)
    return code


def _returns_of(r) -> dict:
    """The return fields of an EvaluationResult (absent before gdpsr_msgs is rebuilt)."""
    if not hasattr(r, "discounted_return"):
        return {"return": r.mean_return}
    return {
        "return": r.mean_return,
        "return_ci": [r.return_ci_low, r.return_ci_high],
        "discounted_return": r.discounted_return,
        "discounted_return_ci": [r.discounted_return_ci_low, r.discounted_return_ci_high],
    }


if __name__ == "__main__":
    sys.exit(main())

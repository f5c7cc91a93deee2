"""Command line of ``scripts/experiment``: many learning runs in parallel, curves and plots.

Runs the learners in-process (the agent node's: ``SuffixLearner`` by default, the paper's
``GoalDirectedLearner`` with ``--preset paper``, through the same ``run_learning``) over
independent seeded runs, locally with joblib processes or on a Dask cluster
(``--scheduler tcp://host:port``), or each run through the env and agent nodes over ROS 2
(``--through-ros``, for the speed comparison). Writes ``results.csv``, ``summary.json``,
``spec.json`` and ``curves.png`` under ``--out``.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import os
import shutil
import sys
import time
from pathlib import Path

from gdpsr_agent.lab.bench.common import machine_probe
from gdpsr_agent.lab.plots import plot_curves, plot_epsilon_sweep, plot_return_curves
from gdpsr_agent.lab.registry import (
    ExperimentSpec,
    RunResult,
    RunTask,
    get_preset,
    methods,
    presets,
    uses_epsilon,
)
from gdpsr_agent.lab.results import (
    ExperimentResult,
    csv_fields,
    csv_rows,
    markdown_paired,
    markdown_returns,
    markdown_table,
    oracle_values,
    paired_counts,
    read_csv,
    reusable_runs,
    write_results,
)
from gdpsr_agent.lab.run import run_experiment
from gdpsr_agent.lab.runtime import markdown_runtime, plot_runtime, runtime_summary
from gdpsr_agent.params import PRESET_DEFAULTS
from gdpsr_agent.ros.launch import ROOT, interrupt_on_sigterm


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    """Command line of ``scripts/experiment``."""
    p = argparse.ArgumentParser(
        prog="scripts/experiment",
        description="Run independent learning runs (in parallel) and write results.csv, "
        "summary.json and curves.png. Options given with --preset override the preset's.",
    )
    p.add_argument("--preset", help=f"named experiment ({', '.join(presets())})")
    p.add_argument("--list-presets", action="store_true", help="print the presets and exit")
    p.add_argument(
        "--world",
        help="gw25, gw47, psrtoolbox52, tiger, random:SEED (a generated map) or a .map/.pomdp "
        "path (default gw25)",
    )
    p.add_argument(
        "--mode",
        nargs="+",
        help=f"methods ({', '.join(methods())}); several allowed (default: suffix "
        "suffix-regular; --preset paper: the paper's adaptive regular)",
    )
    p.add_argument(
        "--epsilon",
        nargs="+",
        type=float,
        help="epsilons of the methods that have one; several allowed (default: the preset's; "
        "with --mode, each method's own: 0.1 for suffix, 0.2 for the paper's)",
    )
    p.add_argument("--budget", type=int, help="training trajectories per run (default 600)")
    p.add_argument("--eval-every", type=int, help="evaluation period in trajectories (50)")
    p.add_argument("--runs", type=int, help="independent runs per curve (default 10)")
    p.add_argument("--seed", type=int, help="root seed (default 0)")
    p.add_argument("--fqi-iterations", type=int, help="FQI iterations (default 100)")
    p.add_argument("--n-eval", type=int, help="test episodes per evaluation (default 100)")
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="a GoalDirectedLearner argument for every run, e.g. --set svd_update=recompute "
        "--set grow_iterations=5 (recorded in spec.json with the experiment's options)",
    )
    p.add_argument(
        "--jobs", type=int, default=1, help="local worker processes (default 1; -1: all cores)"
    )
    p.add_argument(
        "--scheduler",
        help="Dask scheduler address tcp://host:port (runs go to "
        "its workers instead of local processes)",
    )
    p.add_argument(
        "--through-ros",
        action="store_true",
        help="run every run through the env and agent nodes over ROS 2 "
        "(sequentially; for the speed comparison)",
    )
    p.add_argument(
        "--from-csv",
        type=Path,
        nargs="+",
        metavar="CSV",
        help="run nothing: aggregate and plot the runs of these results.csv files "
        "that match the experiment (world, curves, run index < --runs)",
    )
    p.add_argument(
        "--reuse",
        type=Path,
        nargs="+",
        metavar="DIR",
        help="take the runs already in these output folders (same world, budget, "
        "evaluation period, seed and options) and run only the missing ones: "
        "e.g. grow 20 runs to 100 with --runs 100 --reuse DIR",
    )
    p.add_argument(
        "--description",
        help="the experiment's description in spec.json (default: the preset's, with what "
        "--mode, --epsilon and --set changed)",
    )
    p.add_argument("--title", help="plot title")
    p.add_argument("--out", type=Path, help="output folder (default runs/experiment-<time>)")
    p.add_argument("--no-plot", action="store_true", help="do not write curves.png")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    args = p.parse_args(argv)
    if args.jobs == 0:
        p.error("--jobs must be a positive number or -1")
    if args.scheduler and args.through_ros:
        p.error("--scheduler and --through-ros exclude each other")
    if args.set and args.through_ros:
        p.error("--set goes with in-process runs (the nodes take -p NAME:=VALUE)")
    if args.reuse and (args.through_ros or args.from_csv):
        p.error("--reuse goes with in-process runs only (not --through-ros or --from-csv)")
    return args


#: GoalDirectedLearner arguments that ``--set`` may not give: the curves and seeds set them.
_NOT_SETTABLE = {
    "n_actions": "the world",
    "n_observations": "the world",
    "mode": "--mode",
    "epsilon": "--epsilon",
    "random_state": "--seed",
}


def learner_overrides(items: list[str]) -> dict:
    """``--set NAME=VALUE`` items as GoalDirectedLearner keyword arguments.

    A value is an int, a float, ``none`` (None) or else a string; an unknown name, or one that
    the experiment itself sets, exits with a message naming the allowed ones.
    """
    from gdpsr_agent.params import coerce
    from gdpsr_agent.tpsr.learner import GoalDirectedLearner

    allowed = sorted(set(GoalDirectedLearner(1, 1).get_params()) - set(_NOT_SETTABLE))
    out = {}
    for item in items:
        name, sep, value = item.partition("=")
        if name in _NOT_SETTABLE:
            raise SystemExit(f"scripts/experiment: --set {item!r}: set by {_NOT_SETTABLE[name]}")
        if not sep or name not in allowed:
            raise SystemExit(
                f"scripts/experiment: --set {item!r}: not NAME=VALUE of a learner argument "
                f"({', '.join(allowed)})"
            )
        out[name] = None if value.lower() in ("none", "null") else coerce(value)
    try:  # the learner's and its TPSR's own checks, before any run starts
        learner = GoalDirectedLearner(1, 1, **out)
        learner._initialise()
        learner.tpsr_._initialise()
    except (TypeError, ValueError) as error:
        raise SystemExit(f"scripts/experiment: --set: {error}") from None
    return out


def default_epsilon(method: str) -> float:
    """A method's own epsilon: its agent preset's (0.2, the paper's, for the lab's others)."""
    preset = ROS_METHODS.get(method, ("paper", "", ""))[0]
    return float(PRESET_DEFAULTS[preset]["epsilon"])


def build_spec(args: argparse.Namespace) -> ExperimentSpec:
    """The experiment of the command line (preset, then overrides)."""
    spec = get_preset(args.preset) if args.preset else ExperimentSpec()
    for name in ("world", "budget", "eval_every", "runs", "seed"):
        value = getattr(args, name)
        if value is not None:
            setattr(spec, name, value)
    if args.mode is not None or args.epsilon is not None:
        modes = args.mode or list(dict.fromkeys(m for m, _ in spec.curves))
        eps = args.epsilon
        if eps is None and args.mode is None:
            eps = list(dict.fromkeys(e for _, e in spec.curves if e is not None))
        curves = []
        for mode in modes:
            if uses_epsilon(mode):
                curves += [(mode, float(e)) for e in eps or [default_epsilon(mode)]]
            else:
                curves.append((mode, None))
        spec.curves = curves
        spec.description += "; curves " + ", ".join(
            mode if e is None else f"{mode} eps {e:g}" for mode, e in curves
        )
    options = dict(spec.options)
    learner = dict(options.get("learner", {}))
    if args.fqi_iterations is not None:
        learner["fqi_iterations"] = args.fqi_iterations
    overrides = learner_overrides(args.set)
    if overrides:
        spec.description += "; learner " + ", ".join(f"{k}={v}" for k, v in overrides.items())
    learner.update(overrides)
    if args.description is not None:
        spec.description = args.description
    if learner:
        options["learner"] = learner
    if args.n_eval is not None:
        options["n_eval"] = args.n_eval
    spec.options = options
    return spec.validate()


# ----------------------------------------------------------------------------- through ROS
#: The methods the agent node runs, as its (preset, mode).
ROS_METHODS = {  # method: (agent preset, mode, learner: empty for the preset's)
    "suffix": ("default", "adaptive", ""),
    "suffix-regular": ("default", "regular", ""),
    "adaptive": ("paper", "adaptive", ""),
    "regular": ("paper", "regular", ""),
    "psr": ("default", "adaptive", "psr"),
}


def ros_run(task: RunTask, run_dir: Path, timeout: float = 3600.0) -> RunResult:
    """One run through the env and agent nodes (``scripts/run``), watched over ROS 2.

    The run ends when the agent's latched status says done; its evaluations are read from the
    agent's bag afterwards. The nodes seed themselves from one integer (``seed + run``), so
    the run is the same learning loop as in-process but not the same random numbers.
    """
    from gdpsr_agent.ros.launch import Launch, write_params
    from gdpsr_agent.ros.status_client import StatusClient
    from gdpsr_agent.ros.statuses import first_message_ns, read_statuses, success_curve
    from gdpsr_agent.storage.bag import ACTION_TOPIC

    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    if (run_dir / "params.yaml").is_file():  # this run's folder from an earlier experiment:
        shutil.rmtree(run_dir)  # its bag and checkpoint must not be resumed or mixed with
    run_dir.mkdir(parents=True, exist_ok=True)
    if task.method not in ROS_METHODS:
        raise ValueError(
            f"method {task.method!r} has no agent node form (through ROS: {sorted(ROS_METHODS)})"
        )
    preset, mode, kind = ROS_METHODS[task.method]
    learner = task.options.get("learner", {})
    run = {
        "world": task.world,
        "seed": int(task.seed + task.run),
        "preset": preset,
        "learner": kind,
        "mode": mode,
        "epsilon": None if task.epsilon is None else float(task.epsilon),
        "budget": task.budget,
        "eval_every": task.eval_every,
        "eval_episodes": int(task.options.get("n_eval", 100)),
        "fqi_iterations": learner.get("fqi_iterations"),
        "checkpoint_dir": run_dir,
    }
    params = run_dir / "params.yaml"
    write_params(params, run)
    launch = Launch(run_dir, params)
    watcher = StatusClient("gdpsr_experiment")
    t0, launched_ns = time.perf_counter(), time.time_ns()
    try:
        launch.start("env")
        launch.start("agent")
        while True:
            dead = launch.dead()
            if dead:
                raise RuntimeError(launch.report_death(*dead[0]))
            s = watcher.latest()
            if s is not None and s.done:
                break
            if time.perf_counter() - t0 > timeout:
                raise TimeoutError(f"ROS run did not finish in {timeout} s")
            time.sleep(0.05)
        seconds = time.perf_counter() - t0
    finally:
        launch.stop_all()
        watcher.close()
    # The evaluations from the agent's bag, which records every status it publishes: a
    # subscriber gets the ones published after discovery matched it (that can take seconds)
    # and only the latest of those before.
    statuses = [m for kind, m in read_statuses(run_dir / "bag") if kind == "learning"]
    points = sorted(dict(success_curve(statuses)).items())
    elapsed = [seconds * n / task.budget for n, _ in points]
    result = RunResult(
        task.world, task.method, task.epsilon, task.run, task.seed, points, elapsed, seconds
    )
    # Launch to the agent's first action: process starts, imports, env<->agent discovery.
    first = first_message_ns(run_dir / "bag", ACTION_TOPIC)
    result.startup_seconds = 0.0 if first is None else (first - launched_ns) / 1e9
    # The learner's own time (relearn + replan of every iteration, as its statuses report it).
    per_iteration = {m.iteration: m.relearn_seconds + m.replan_seconds for m in statuses}
    result.learner_seconds = float(sum(v for k, v in per_iteration.items() if k > 0))
    return result


def run_through_ros(spec: ExperimentSpec, out: Path, quiet: bool) -> ExperimentResult:
    """Every run of ``spec`` through the nodes, one after the other."""
    from tqdm import tqdm

    tasks = spec.tasks()
    t0 = time.perf_counter()
    runs = []
    for task in tqdm(tasks, unit="run", desc=f"{spec.world} via ROS", disable=quiet):
        eps = "none" if task.epsilon is None else f"{task.epsilon:g}"
        runs.append(ros_run(task, out / "ros" / f"{task.method}-{eps}-{task.run}"))
    return ExperimentResult(spec, runs, oracle_values(spec.world), time.perf_counter() - t0)


# ------------------------------------------------------------------------------------- main
def print_table(result: ExperimentResult, goal: bool = True) -> None:
    """Success (mean ± std) at every evaluation point of every curve, and returns if reported.

    ``goal``: whether the world has terminal states; without them success is 0 whatever the
    learner does, so only the returns are printed.
    """
    summary = result.summary()
    o = result.oracle
    if goal:
        print(f"\n{summary['world']}: POMDP optimum {o['pomdp']:.3f}, MDP bound {o['mdp']:.3f}")
    else:
        print(f"\n{summary['world']}: judged by return (no terminal state)")
    for c in summary["curves"]:
        eps = "" if c["epsilon"] is None else f" eps={c['epsilon']:g}"
        head = f"  {c['mode']}{eps} ({c['runs']} runs, {c['seconds_per_run']:.1f} s/run):"
        if goal:
            cells = "  ".join(
                f"{n}:{m:.3f}±{s:.3f}"
                for n, m, s in zip(c["trajectories"], c["mean"], c["std"], strict=True)
            )
            print(f"{head} {cells}")
        if "return_mean" in c:
            rets = "  ".join(
                f"{n}:{m:.3f}±{s:.3f}"
                for n, m, s in zip(
                    c["trajectories"], c["return_mean"], c["return_std"], strict=True
                )
            )
            lead = "   " if goal else head
            print(f"{lead} return per episode (undiscounted, mean ± std over runs): {rets}")
    if "random" in o:
        exact = "optimum" if o.get("pomdp_exact", True) else "lower bound (PBVI)"
        print(
            f"  returns: POMDP {exact} {o['pomdp']:.3f}, MDP bound {o['mdp']:.3f}, "
            f"uniform random {o['random']:.3f}"
        )


def goal_world(world: str) -> bool:
    """Whether ``world`` has terminal states (judged by success; otherwise by return)."""
    from gdpsr_agent.worlds import load_problem

    return bool(load_problem(world).terminal.any())


def main(argv: list[str] | None = None) -> int:
    """Run the experiment of the command line; return 0 on success."""
    args = parse_args(argv)
    interrupt_on_sigterm()  # SIGTERM (e.g. from `timeout`) ends the worker processes too
    # Nodes started here get a ROS domain of their own unless the user chose one, so they
    # cannot cross-talk with other node sets on this machine; discovery stays on loopback.
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    os.environ.setdefault("ROS_DOMAIN_ID", str(1 + os.getpid() % 100))
    if args.list_presets:
        width = max(map(len, presets()))
        for name in presets():
            spec = get_preset(name)
            print(
                f"{name:{width}s} {spec.world:6s} {spec.runs:3d} runs x {spec.budget} traj, "
                f"curves {spec.curves}: {spec.description}"
            )
        return 0
    try:
        spec = build_spec(args)
    except ValueError as error:
        print(f"scripts/experiment: error: {error}", file=sys.stderr)
        return 2
    try:
        reuse = [r for folder in args.reuse or () for r in reusable_runs(spec, folder)]
    except ValueError as error:
        print(f"scripts/experiment: error: --reuse: {error}", file=sys.stderr)
        return 2
    reuse = list({(r.method, r.epsilon, r.run): r for r in reuse}.values())
    out = (args.out or ROOT / "runs" / time.strftime("experiment-%Y%m%d-%H%M%S")).resolve()
    out.mkdir(parents=True, exist_ok=True)
    how = (
        "through the ROS nodes"
        if args.through_ros
        else f"on Dask at {args.scheduler}"
        if args.scheduler
        else f"{args.jobs} local job(s)"
    )
    print(
        f"experiment: {spec.world}, curves {spec.curves}, {spec.runs} runs x {spec.budget} "
        f"trajectories (eval every {spec.eval_every}), seed {spec.seed}, {how}\n"
        + (
            f"reusing {len(reuse)} finished runs from {', '.join(map(str, args.reuse))}\n"
            if args.reuse
            else ""
        )
        + f"output: {out}",
        flush=True,
    )
    (out / "spec.json").write_text(json.dumps(dataclasses.asdict(spec), indent=2) + "\n")
    timed_spec = bool(spec.options.get("learning_time"))
    machine: dict = {}
    if args.from_csv:
        wanted = set(spec.curves)
        runs = [
            r
            for path in args.from_csv
            for r in read_csv(path)
            if r.world == spec.world and (r.method, r.epsilon) in wanted and r.run < spec.runs
        ]
        runs = list({(r.method, r.epsilon, r.run): r for r in runs}.values())
        if not runs:
            print("scripts/experiment: error: no matching runs in --from-csv", file=sys.stderr)
            return 2
        result = ExperimentResult(spec, runs, oracle_values(spec.world))
    elif args.through_ros:
        result = run_through_ros(spec, out, args.quiet)
    else:
        if timed_spec:
            machine = {"load_start": os.getloadavg()[0], "probe_start": machine_probe()}
        # Finished runs are appended to partial.csv as they arrive (the reused ones first), so
        # an interrupted experiment can still be aggregated or continued (--reuse DIR).
        saved = len(reuse)
        timed = timed_spec
        with open(out / "partial.csv", "w", newline="") as partial:
            writer = csv.writer(partial)
            # the return columns always: they are known only as runs arrive (empty if none)
            writer.writerow(csv_fields(timed, returns=True))
            for run in reuse:
                writer.writerows(csv_rows(run, timed, returns=True))
            partial.flush()

            def save(run: RunResult) -> None:
                nonlocal saved
                writer.writerows(csv_rows(run, timed, returns=True))
                partial.flush()
                saved += 1

            try:
                result = run_experiment(
                    spec,
                    jobs=args.jobs,
                    scheduler=args.scheduler,
                    progress=not args.quiet,
                    on_result=save,
                    reuse=reuse,
                )
            except KeyboardInterrupt:  # Ctrl-C or SIGTERM: joblib has ended its workers (a
                # Dask client releases its tasks as it closes)
                print(
                    f"\nscripts/experiment: interrupted; {saved} finished run(s) are in "
                    f"{out / 'partial.csv'} (continue with --reuse {out})",
                    file=sys.stderr,
                )
                return 130
    paths = write_results(result, out)
    runtime = None
    if timed_spec and any(r.learn_seconds is not None for r in result.runs):
        runtime = runtime_summary(result.runs, spec.curves)
        if machine:
            machine.update(load_end=os.getloadavg()[0], probe_end=machine_probe())
            machine["cpus"] = os.cpu_count()
            runtime["machine"] = machine
            written = json.loads(paths["spec"].read_text())
            paths["spec"].write_text(json.dumps({**written, "machine": machine}, indent=2) + "\n")
        (out / "runtime.json").write_text(json.dumps(runtime, indent=2) + "\n")
    if not args.no_plot:
        n_runs = max(c.runs for c in result.curves)
        title = args.title or (
            f"{spec.world}: {n_runs} runs" + (f" ({args.preset})" if args.preset else "")
        )
        curves = result.summary()["curves"]
        if goal_world(spec.world):
            plot_curves(out / "curves.png", curves, result.oracle, title)
        else:  # no terminal state, no success: the return axis
            plot_return_curves(out / "curves.png", curves, result.oracle, title)
        if runtime is not None:
            plot_runtime(out / "runtime.png", runtime, f"{title}: time to each success level")
        if len({c["epsilon"] for c in curves if c["epsilon"] is not None}) >= 3:
            top = max(max(c["trajectories"]) for c in curves)
            at = sorted(
                {top // 3, 2 * top // 3, top} & {n for c in curves for n in c["trajectories"]}
            )
            plot_epsilon_sweep(out / "epsilon.png", curves, result.oracle, at, title)
    # a world without a goal is judged by return alone: its success is 0 whatever is done
    goal = goal_world(spec.world)
    print_table(result, goal)
    table = (
        markdown_table(result.summary())
        if goal
        else "Return per episode:\n\n" + markdown_returns(result.summary(), result.oracle)
    )
    if len(spec.curves) > 1:  # differences to the first curve, paired by run (same seeds)
        at = paired_counts(result.summary()["curves"])
        table += "\n\nPaired by run, mean ± standard error"
        table += ":\n\n" if goal else " (return per episode):\n\n"
        table += markdown_paired(result.runs, spec.curves, at, "success" if goal else "return")
    if runtime is not None:
        text = markdown_runtime(runtime)
        m = runtime.get("machine")
        if m:
            text += (
                f"\n\nReference workload (`machine_probe`: 25 scikit-learn Extra-Trees on fixed "
                f"data) {m['probe_start']:.3f} s before the runs, {m['probe_end']:.3f} s after; "
                f"1-minute load average {m['load_start']:.2f} / {m['load_end']:.2f}, "
                f"{m['cpus']} CPUs."
            )
        print("\nLearning seconds to each success level (mean ± std over the runs reaching it):")
        print(text)
        table += "\n\nLearning seconds to each success level:\n\n" + text
    (out / "table.md").write_text(table + "\n")
    print(
        f"\n{len(result.runs)} runs in {result.seconds:.1f} s; results: {paths['csv']}, "
        f"{paths['summary']}" + ("" if args.no_plot else f", {out / 'curves.png'}")
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Relearn offline from a recorded bag alone: checkpoint + the policy's numbers.

Reads every trajectory of a gdpsr bag (``<checkpoint_dir>/bag`` of an agent run, or any
``bag_path``; a bag a crash left is fine, a truncated or corrupted one is refused), rebuilds the
learner's model and policy (the suffix learner's, or with ``preset=paper`` the TPSR statistics,
model and FQI policy) with the agent's parameters recorded in the bag (any of them can be
overridden; a bag recorded before presets existed is the paper's learner's), writes a
checkpoint the agent node can resume from (``-p load_checkpoint:=PREFIX``), evaluates the greedy
policy in the simulator and prints the numbers (also as JSON with ``--json``).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from gdpsr_agent.learners import learner_class, learner_kinds
from gdpsr_agent.params import PRESET_DEFAULTS, agent_names, coerce, make_learner


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    """Command line of ``scripts/relearn``."""
    p = argparse.ArgumentParser(
        prog="scripts/relearn",
        description="Relearn the model and policy from a recorded bag alone, with the "
        "agent parameters it recorded; write a checkpoint (PREFIX.npz + PREFIX.json) and print "
        "the policy's numbers.",
    )
    p.add_argument("bag", type=Path, help="bag folder (holds metadata.yaml and *.mcap)")
    p.add_argument(
        "--out",
        type=Path,
        default=None,
        help="checkpoint prefix to write (default <bag>/../relearned); an existing "
        "checkpoint there is replaced atomically",
    )
    p.add_argument(
        "--schedule",
        choices=["once", "agent"],
        default="once",
        help="once: one relearn + replan on every trajectory (default); agent: the "
        "agent's schedule, first_batch then batch per iteration (slower)",
    )
    p.add_argument(
        "--first", type=int, default=0, help="use only the first N trajectories (0: all)"
    )
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="override an agent parameter, e.g. --set max_depth=4, --set preset=paper "
        "--set rank=4, or another learner: --set learner=psr --set psr_explore=novelty",
    )
    p.add_argument(
        "--world", default=None, help="world to evaluate in (default: the one recorded in the bag)"
    )
    p.add_argument(
        "--eval-episodes",
        type=int,
        default=200,
        help="greedy evaluation episodes (0: no evaluation; default 200)",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the evaluation episodes")
    p.add_argument("--json", action="store_true", help="print the numbers as JSON")
    return p.parse_args(argv)


#: Agent parameters --set accepts: every built-in learner's, and which learner.
SETTABLE = sorted(
    {
        *(n for kind in learner_kinds() for n in agent_names(learner_class(kind))),
        "first_batch",
        "batch",
        "preset",
        "learner",
    }
)


def bag_params(info: dict, overrides: list[str]) -> dict:
    """The bag's recorded agent parameters with ``overrides`` (NAME=VALUE) applied.

    A bag recorded before the ``preset`` parameter existed was the paper's learner's.
    """
    params = dict(info.get("params") or {})
    params.setdefault("preset", "paper")
    for item in overrides:
        name, sep, value = item.partition("=")
        if not sep or name not in SETTABLE:
            raise SystemExit(
                f"scripts/relearn: --set {item!r}: not NAME=VALUE of a learner "
                f"parameter ({', '.join(SETTABLE)})"
            )
        params[name] = coerce(value)
    return params


def learner_numbers(learner) -> dict:
    """What a learner's last plan is made of, for the printout (its status fields)."""
    fields = learner.status_fields()
    return {
        k: v
        for k, v in fields.items()
        if k not in ("learner", "relearn_seconds", "replan_seconds")
    }


def main(argv: list[str] | None = None) -> int:
    """Run ``scripts/relearn``; return the exit code."""
    args = parse_args(argv)
    from gdpsr_agent.storage.bag import BagError, read_bag
    from gdpsr_agent.storage.checkpoint import save_checkpoint

    try:
        contents = read_bag(args.bag)
    except BagError as exc:
        print(f"scripts/relearn: refused: {exc}", file=sys.stderr)
        return 2
    info = contents.info
    trajectories = contents.trajectories[: args.first or None]
    if not trajectories:
        print(f"scripts/relearn: {args.bag} holds no trajectory", file=sys.stderr)
        return 2
    params = bag_params(info, args.set)
    try:
        learner = make_learner(params, int(info["n_actions"]), int(info["n_observations"]))
    except ValueError as exc:
        print(f"scripts/relearn: {exc}", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    if args.schedule == "once":
        learner.partial_fit(trajectories, plan=True)
    else:
        first = int(params.get("first_batch", PRESET_DEFAULTS[params["preset"]]["first_batch"]))
        batch = int(params.get("batch", 10))
        learner.partial_fit(trajectories[:first], plan=True)
        for i in range(first, len(trajectories), batch):
            learner.partial_fit(trajectories[i : i + batch], plan=True)
    seconds = time.perf_counter() - t0
    out = args.out or args.bag.resolve().parent / "relearned"
    prefix, n = save_checkpoint(
        out, learner, trajectories,
        {"world": info.get("world"), "params": params, "relearned_from": str(args.bag),
         "schedule": args.schedule},
    )  # fmt: skip
    numbers = {
        "bag": str(args.bag),
        "trajectories": n,
        "files": contents.files,
        "world": info.get("world"),
        "preset": params["preset"],
        "iterations": int(learner.n_plans_),
        **learner_numbers(learner),
        "learn_seconds": round(seconds, 3),
        "checkpoint": prefix,
        "success_in_bag": round(sum(t.terminal for t in trajectories) / len(trajectories), 4),
    }
    world = args.world or info.get("world")
    if args.eval_episodes > 0 and world:
        from gdpsr_env.oracle import wilson_interval
        from gdpsr_env.worlds import load_world

        max_steps = int(info.get("max_steps") or 0) or None
        pomdp = load_world(world, max_steps=max_steps) if max_steps else load_world(world)
        success = learner.success_rate(pomdp, args.eval_episodes, args.seed)
        k = round(success * args.eval_episodes)
        lo, hi = wilson_interval(k, args.eval_episodes)
        numbers.update(
            greedy_success=success,
            greedy_ci95=[round(lo, 4), round(hi, 4)],
            eval_episodes=args.eval_episodes,
        )
    if args.json:
        print(json.dumps(numbers, indent=2))
    else:
        width = max(map(len, numbers))
        for key, value in numbers.items():
            print(f"{key:<{width}}  {value}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Where the PSR learner's gap to the optimum comes from: the data, the model or the planner.

For each run, the PSR learner and the suffix learner each gather their own data online (the
lab's schedule: ε 0.1, batches of 10, the same seed for both). Then, on each learner's data
(its first ``n`` trajectories, for each ``n`` of ``--at``), five policies are planned and their
greedy success measured on the same fresh episodes:

- ``psr``: on its own whole data the PSR learner as it ended; otherwise a PSR learner fed the
  data in the loop's batches of 10 (so its rank choices and estimates are the loop's), and its
  plan;
- ``suffix``: the suffix learner's depth-3 window and exact plan on the same data;
- ``deep``: the exact plan of the counts the PSR is estimated from (a suffix model of the PSR
  learner's ``max_depth`` and ``smoothing``);
- ``gated``: the PSR's values while the episode's history is one the data holds, the
  window's from its first step beyond (the novelty gate, acting greedily);
- ``exact``: point-based value iteration on the *true* POMDP
  (:func:`~gdpsr_agent.lab.model_quality.exact_psr`) over the data's own belief points
  (chosen as the PSR learner chooses its points), the ceiling of the planner on that data.

The policies of one data set compare the models on equal data, paired on equal episodes; the
two data sets compare the behaviours that gathered them; ``exact`` against ``psr`` is what the
model loses. ``python -m gdpsr_agent.lab.psr_gap --world gw25 --runs 20 --at 300 600`` prints
the table and the paired differences (EXPERIMENTS.md, *Where the GW-25 gap comes from* and
*The plan's part on identical data*).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence

import numpy as np

__all__ = ["gap_run", "main"]


def _exact_success(world, data, points: int, episodes: int, rng) -> float:
    from gdpsr_agent.acting.episodes import run_episodes, success_rate
    from gdpsr_agent.acting.policies import GreedyPolicy
    from gdpsr_agent.lab.model_quality import exact_psr
    from gdpsr_agent.psr.learner import backup_points, outcomes_of
    from gdpsr_agent.psr.planner import PSRPolicy, PSRStates, plan_alpha

    model = exact_psr(world)
    visited, _ = backup_points(model, outcomes_of(data), points)  # as the PSR learner's
    plan = plan_alpha(model, visited, int(world.max_steps), gamma=0.95)
    policy = PSRStates(PSRPolicy(model, plan))
    return success_rate(run_episodes(world, GreedyPolicy(), policy, episodes, rng))


def _gated_success(world, psr, window, episodes: int, rng) -> float:
    """The PSR's greedy values while the history is one the data holds, the window's beyond."""
    from gdpsr_agent.acting.episodes import run_episodes, success_rate
    from gdpsr_agent.acting.policies import GreedyPolicy
    from gdpsr_agent.psr.planner import GatedStates, GuidedPSRPolicy
    from gdpsr_agent.suffix.planner import SuffixStates

    psr_policy = psr.installed_policy()
    psr_policy = getattr(psr_policy, "psr", psr_policy)  # the greedy part of a guided one
    counts = psr.counts_
    policy = GuidedPSRPolicy(psr_policy, window.installed_policy(), known=counts,
                             known_below=counts.n_nodes_)  # fmt: skip
    states = GatedStates(policy, SuffixStates(policy.guide))
    return success_rate(run_episodes(world, GreedyPolicy(), states, episodes, rng))


def gap_run(
    world_name: str,
    run: int,
    budget: int,
    episodes: int,
    seed: int = 0,
    at: Sequence[int] = (),
    explore: str = "psr",
    psr_options: dict | None = None,
) -> list[dict]:
    """One run's rows: for each learner's data and each of ``at``, the policies' success.

    ``at``: the numbers of trajectories the policies are planned on (default: ``budget``).
    ``explore``: the PSR learner's behaviour while it gathers its data. ``psr_options``: more
    parameters of every PSR learner (the one that gathers and those fed the data).
    """
    from gdpsr_agent.blas import limit_blas_threads
    from gdpsr_agent.lab.registry import run_seed
    from gdpsr_agent.loop import run_learning
    from gdpsr_agent.psr.learner import PSRLearner
    from gdpsr_agent.suffix.learner import SuffixLearner
    from gdpsr_env.worlds import load_world

    world = load_world(world_name)
    n_a, n_o = world.n_actions, world.n_observations
    at = sorted({int(n) for n in at if 0 < int(n) <= budget} or {int(budget)})
    points = int(PSRLearner.param("points").default)
    rows = []
    with limit_blas_threads(1):
        more = dict(psr_options or {})
        for name, cls, opts in (("psr", PSRLearner, {**more, "explore": explore}),
                                ("suffix", SuffixLearner, {})):  # fmt: skip
            learner = cls(n_a, n_o, epsilon=0.1, **opts)
            run_learning(world, learner, budget, budget, first_batch=10, batch=10,
                         seed=run_seed(seed, run))  # fmt: skip
            data = learner.trajectories_[: learner.n_learned_]
            fed = PSRLearner(n_a, n_o, **more)  # the loop's batches: its ranks and estimates
            done = 0
            for n in at:
                if name == "psr" and n == len(data):
                    psr = learner  # on its own whole data, as the PSR learner ended
                else:
                    for i in range(done, n, 10):
                        fed.partial_fit(data[i : min(i + 10, n)])
                    psr, done = fed, n
                # the same fresh episodes for every policy of one data set: a new generator of
                # one seed for each (an evaluation spawns from its generator's seed sequence)
                stream = [seed, run, 1, n]
                window = SuffixLearner(n_a, n_o).partial_fit(data[:n])
                deep = SuffixLearner(
                    n_a, n_o, max_depth=int(psr.max_depth), smoothing=float(psr.smoothing)
                ).partial_fit(data[:n])
                row = {"run": run, "data": name, "trajectories": n,
                       "goals": sum(bool(t.terminal) for t in data[:n])}  # fmt: skip
                for key, policy in (("psr", psr), ("suffix", window), ("deep", deep)):
                    row[key] = policy.success_rate(world, episodes, np.random.default_rng(stream))
                row["gated"] = _gated_success(world, psr, window, episodes,
                                              np.random.default_rng(stream))  # fmt: skip
                row["exact"] = _exact_success(world, data[:n], points, episodes,
                                              np.random.default_rng(stream))  # fmt: skip
                rows.append(row)
    return rows


def main(argv: Sequence[str] | None = None) -> int:
    """Print the table of :func:`gap_run` over ``--runs`` runs, and the paired differences."""
    p = argparse.ArgumentParser(prog="python -m gdpsr_agent.lab.psr_gap", description=__doc__)
    p.add_argument("--world", default="gw25", help="world name or map path (with a goal)")
    p.add_argument("--runs", type=int, default=8)
    p.add_argument("--budget", type=int, default=600, help="trajectories each learner gathers")
    p.add_argument(
        "--at",
        type=int,
        nargs="*",
        default=[],
        help="trajectories the policies are planned on (default: the budget)",
    )
    p.add_argument("--explore", default="psr", help="the PSR learner's behaviour (its explore)")
    p.add_argument("--psr", default="{}", help='more PSR learner parameters, as JSON, e.g. '
                   '\'{"smoothing": 16}\'')  # fmt: skip
    p.add_argument("--episodes", type=int, default=300, help="evaluation episodes per policy")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--jobs", type=int, default=1)
    args = p.parse_args(argv)
    from joblib import Parallel, delayed

    from gdpsr_agent.psr.learner import PSRLearner

    try:
        more = json.loads(args.psr)
    except json.JSONDecodeError as err:
        p.error(f"--psr is not JSON: {err}")
    # what the study sets itself is not settable: the world's sizes, ε and the behaviour
    settable = set(PSRLearner(1, 1).get_params()) - {"n_actions", "n_observations", "epsilon",
                                                     "explore"}  # fmt: skip
    if not isinstance(more, dict) or not set(more) <= settable:
        p.error(f"--psr takes an object of PSR learner parameters: {sorted(settable)}")
    tasks = (delayed(gap_run)(args.world, r, args.budget, args.episodes, args.seed, args.at,
                              args.explore, more)
             for r in range(args.runs))  # fmt: skip
    rows = [row for rs in Parallel(n_jobs=args.jobs)(tasks) for row in rs]
    keys = ("psr", "suffix", "deep", "gated", "exact")
    print(
        f"{args.world}, {args.budget} trajectories per learner (the PSR learner's behaviour: "
        f"{args.explore}), greedy success on the same {args.episodes} episodes per row"
    )
    print(
        "| data gathered by | trajectories | run | goals reached | psr | suffix | "
        "deep window | gated | exact model |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for row in rows:
        cells = " | ".join(f"{row[k]:.3f}" for k in keys)
        print(f"| {row['data']} | {row['trajectories']} | {row['run']} | {row['goals']} | "
              f"{cells} |")  # fmt: skip
    for name in ("psr", "suffix"):
        for n in sorted({r["trajectories"] for r in rows}):
            mine = [r for r in rows if r["data"] == name and r["trajectories"] == n]
            cells = " | ".join(f"{np.mean([r[k] for r in mine]):.3f}" for k in keys)
            print(f"| {name}: mean | {n} | | | {cells} |")
    print("\npaired with the PSR learner's greedy policy (mean ± standard error):")
    for name in ("psr", "suffix"):
        for n in sorted({r["trajectories"] for r in rows}):
            mine = [r for r in rows if r["data"] == name and r["trajectories"] == n]
            parts = []
            for k in keys[1:]:
                d = np.array([r[k] - r["psr"] for r in mine])
                se = f" ± {d.std(ddof=1) / np.sqrt(d.size):.3f}" if d.size > 1 else ""
                parts.append(f"{k} {d.mean():+.3f}{se}")
            print(f"  {name} data, {n}: " + ", ".join(parts))
    return 0


if __name__ == "__main__":
    sys.exit(main())

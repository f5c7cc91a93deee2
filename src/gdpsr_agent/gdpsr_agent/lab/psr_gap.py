"""Where the PSR learner's gap to the optimum comes from: the data, the model or the planner.

For each run, the PSR learner and the suffix learner each gather their own data online (the
lab's schedule: ε 0.1, batches of 10, the same seed for both). Then, on each learner's data,
three policies are planned and their greedy success measured on the same fresh episodes:

- ``psr``: on its own data the PSR learner as it ended; on the suffix learner's, a PSR
  learner fed that data in the loop's batches of 10 (so its rank choices and estimates are
  the loop's), and its plan;
- ``suffix``: the suffix learner's model and exact plan on the same data;
- ``exact``: point-based value iteration on the *true* POMDP
  (:func:`~gdpsr_agent.lab.model_quality.exact_psr`) over the data's own belief points
  (chosen as the PSR learner chooses its points), the ceiling of the planner on that data.

The ``psr`` and ``suffix`` rows of one data set compare the models on equal data; the two data
sets compare the behaviours that gathered them; ``exact`` against ``psr`` is what the model
loses. ``python -m gdpsr_agent.lab.psr_gap --world gw25 --runs 8`` prints the table
(EXPERIMENTS.md, *Where the GW-25 gap comes from*).
"""

from __future__ import annotations

import argparse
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


def gap_run(world_name: str, run: int, budget: int, episodes: int, seed: int = 0) -> list[dict]:
    """One run's rows: for each learner's data, the three policies' greedy success."""
    from gdpsr_agent.blas import limit_blas_threads
    from gdpsr_agent.lab.registry import run_seed
    from gdpsr_agent.loop import run_learning
    from gdpsr_agent.psr.learner import PSRLearner
    from gdpsr_agent.suffix.learner import SuffixLearner
    from gdpsr_env.worlds import load_world

    world = load_world(world_name)
    n_a, n_o = world.n_actions, world.n_observations
    rows = []
    with limit_blas_threads(1):
        for name, cls in (("psr", PSRLearner), ("suffix", SuffixLearner)):
            learner = cls(n_a, n_o, epsilon=0.1)
            run_learning(world, learner, budget, budget, first_batch=10, batch=10,
                         seed=run_seed(seed, run))  # fmt: skip
            data = learner.trajectories_[: learner.n_learned_]
            # one evaluation stream per data set, the same for its three policies
            stream = np.random.SeedSequence([seed, run, 1])
            psr = learner
            if name != "psr":  # fed in the loop's batches: the loop's rank choices and estimates
                psr = PSRLearner(n_a, n_o)
                for i in range(0, len(data), 10):
                    psr.partial_fit(data[i : i + 10])
            row = {"run": run, "data": name, "goals": sum(bool(t.terminal) for t in data)}
            row["psr"] = psr.success_rate(world, episodes, np.random.default_rng(stream))
            suffix = SuffixLearner(n_a, n_o).partial_fit(data)
            row["suffix"] = suffix.success_rate(world, episodes, np.random.default_rng(stream))
            row["exact"] = _exact_success(world, data, int(PSRLearner.param("points").default),
                                          episodes, np.random.default_rng(stream))  # fmt: skip
            rows.append(row)
    return rows


def main(argv: Sequence[str] | None = None) -> int:
    """Print the table of :func:`gap_run` over ``--runs`` runs."""
    p = argparse.ArgumentParser(prog="python -m gdpsr_agent.lab.psr_gap", description=__doc__)
    p.add_argument("--world", default="gw25", help="world name or map path (with a goal)")
    p.add_argument("--runs", type=int, default=8)
    p.add_argument("--budget", type=int, default=600, help="trajectories each learner gathers")
    p.add_argument("--episodes", type=int, default=300, help="evaluation episodes per policy")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--jobs", type=int, default=1)
    args = p.parse_args(argv)
    from joblib import Parallel, delayed

    tasks = (delayed(gap_run)(args.world, r, args.budget, args.episodes, args.seed)
             for r in range(args.runs))  # fmt: skip
    rows = [row for rs in Parallel(n_jobs=args.jobs)(tasks) for row in rs]
    print(f"{args.world}, {args.budget} trajectories per learner, greedy success on "
          f"{args.episodes} episodes")  # fmt: skip
    print("| data gathered by | run | goals reached | psr | suffix | exact model |")
    print("|---|---|---|---|---|---|")
    for row in rows:
        print(f"| {row['data']} | {row['run']} | {row['goals']} | {row['psr']:.3f} | "
              f"{row['suffix']:.3f} | {row['exact']:.3f} |")  # fmt: skip
    for name in ("psr", "suffix"):
        mine = [r for r in rows if r["data"] == name]
        means = {k: float(np.mean([r[k] for r in mine])) for k in ("psr", "suffix", "exact")}
        print(f"| {name}: mean | | | {means['psr']:.3f} | {means['suffix']:.3f} | "
              f"{means['exact']:.3f} |")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Held-out likelihood of the PSR, the counts it is estimated from and a window, by history.

Each run gathers ``--budget`` trajectories with the suffix learner (the lab's schedule: ε 0.1,
batches of 10, the seeds of :func:`~gdpsr_agent.lab.registry.run_seed`), holds out every fifth
trajectory as the PSR learner's rank rule does, fits on the rest:

- ``psr<k>``: the spectral PSR of rank ``k`` (:func:`~gdpsr_agent.psr.model.spectral_psr`, the
  PSR learner's tests), filtered along each held-out trajectory;
- ``counts``: the suffix model of whole histories it is estimated from (the PSR learner's
  ``max_depth`` and ``smoothing``), predicting from each history's deepest counted suffix;
- ``window``: the suffix learner's depth-3 window;

and scores every held-out step's outcome (log-probability, each prediction clipped at zero,
renormalised and mixed with 10⁻³ of the uniform:
:func:`~gdpsr_agent.psr.model.outcome_logprobs`), split by whether the fitted data holds the
step's whole history. ``python -m gdpsr_agent.lab.psr_likelihood --world gw25 --runs 4``
prints the table (EXPERIMENTS.md, *The plan's part on identical data*).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

import numpy as np

__all__ = ["likelihood_run", "main"]

#: Weight of the uniform distribution mixed into every prediction (a wrong zero costs ~7 nats).
SMOOTH = 1e-3


def likelihood_run(
    world_name: str, run: int, budget: int, ranks: Sequence[int] = (40,), seed: int = 0
) -> dict[str, tuple[float, int]]:
    """``{"<model> <held|beyond>": (summed log-probability, steps)}`` of one run."""
    from gdpsr_agent.blas import limit_blas_threads
    from gdpsr_agent.lab.registry import run_seed
    from gdpsr_agent.loop import run_learning
    from gdpsr_agent.psr.learner import PSRLearner, outcomes_of
    from gdpsr_agent.psr.model import frequent_tests, outcome_logprobs, spectral_psr
    from gdpsr_agent.suffix.learner import SuffixLearner
    from gdpsr_agent.suffix.model import START, SuffixModel
    from gdpsr_env.worlds import load_world

    world = load_world(world_name)
    n_a, n_o = world.n_actions, world.n_observations
    with limit_blas_threads(1):
        gatherer = SuffixLearner(n_a, n_o, epsilon=0.1)
        run_learning(world, gatherer, budget, budget, first_batch=10, batch=10,
                     seed=run_seed(seed, run))  # fmt: skip
        data = gatherer.trajectories_[: gatherer.n_learned_]
        fit = [t for i, t in enumerate(data) if i % 5 != 4]
        test = [t for i, t in enumerate(data) if i % 5 == 4]
        reference = PSRLearner(n_a, n_o)
        counts = SuffixModel(n_a, n_o, max_depth=int(reference.max_depth),
                             smoothing=float(reference.smoothing)).fit(fit)  # fmt: skip
        window = SuffixModel(n_a, n_o, max_depth=3, smoothing=float(reference.smoothing))
        window.fit(fit)
        tests = frequent_tests(fit, n_o, int(reference.tests), int(reference.max_test))
        actions, observations, lengths, last = outcomes_of(test)
        outcomes = observations + last * n_o
        logp = {
            f"psr{k}": outcome_logprobs(spectral_psr(counts, int(k), tests), actions, outcomes,
                                        lengths, SMOOTH)
            for k in ranks
        }  # fmt: skip
        p_counts, p_window = counts.predictions()[0], window.predictions()[0]
    n_y = p_counts.shape[2]
    sums: dict[str, list[float]] = {}

    def score(key: str, p: float) -> None:
        sums.setdefault(key, []).append(np.log((1 - SMOOTH) * max(p, 0.0) + SMOOTH / n_y))

    step = 0  # the steps of outcome_logprobs: trajectory by trajectory, each in order
    for i in range(len(test)):
        history, recent, held = (START,), (START,), True
        for t in range(int(lengths[i])):
            a, y = int(actions[i, t]), int(outcomes[i, t])
            node = counts.index_.get(history)
            held = held and node is not None and counts.counts_[node].sum() > 0
            where = "held" if held else "beyond"
            for name, values in logp.items():
                sums.setdefault(f"{name} {where}", []).append(float(values[step]))
            step += 1
            score(f"counts {where}", p_counts[counts.node(history), a, y])
            score(f"window {where}", p_window[window.node(recent), a, y])
            history, recent = counts.push(history, a, y), window.push(recent, a, y)
    return {key: (float(np.sum(v)), len(v)) for key, v in sums.items()}


def main(argv: Sequence[str] | None = None) -> int:
    """Print the mean log-probability per step of each model, held / beyond / all."""
    p = argparse.ArgumentParser(
        prog="python -m gdpsr_agent.lab.psr_likelihood", description=__doc__
    )
    p.add_argument("--world", default="gw25", help="world name or map path")
    p.add_argument("--runs", type=int, default=4)
    p.add_argument("--budget", type=int, default=600, help="trajectories gathered per run")
    p.add_argument("--ranks", type=int, nargs="+", default=[40], help="PSR ranks scored")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--jobs", type=int, default=1)
    args = p.parse_args(argv)
    from joblib import Parallel, delayed

    runs = Parallel(n_jobs=args.jobs)(
        delayed(likelihood_run)(args.world, r, args.budget, args.ranks, args.seed)
        for r in range(args.runs)
    )
    names = [f"psr{k}" for k in args.ranks] + ["counts", "window"]
    print(f"{args.world}: held-out mean log-probability of an outcome, {args.runs} runs of "
          f"{args.budget} suffix-learner trajectories (every fifth held out)")  # fmt: skip
    print("| model | history held | beyond the data | all |")
    print("|---|---|---|---|")
    for name in names:
        cells = []
        for wheres in (("held",), ("beyond",), ("held", "beyond")):
            total = sum(r.get(f"{name} {w}", (0.0, 0))[0] for r in runs for w in wheres)
            steps = sum(r.get(f"{name} {w}", (0.0, 0))[1] for r in runs for w in wheres)
            cells.append(f"{total / steps:.3f} ({steps} steps)" if steps else "—")
        print(f"| {name} | " + " | ".join(cells) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())

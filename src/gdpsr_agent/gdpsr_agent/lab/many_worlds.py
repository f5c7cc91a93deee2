"""The same curves on many worlds: how a configuration does on maps nobody tuned it on.

``python -m gdpsr_agent.lab.many_worlds --worlds heldout --curves adaptive:0.2 suffix:0.1``
runs one :class:`~gdpsr_agent.lab.registry.ExperimentSpec` per world (paired runs: run ``i``
of every curve shares its seed), writes each world's results under ``OUT/<world>/`` like
``scripts/experiment`` does (``--reuse``-compatible: a rerun only runs what is missing) and
a table over all worlds, ``OUT/summary.md``: each curve's success as a fraction of the world's
POMDP optimum, and the paired difference of every curve against the first, over all worlds and
runs.

Named world sets (generated maps, :mod:`gdpsr_env.mapgen`): ``tuning`` is the set defaults are
chosen on, ``heldout`` a disjoint set for checking the choice, never tuned on.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from gdpsr_agent.lab.registry import ExperimentSpec, uses_epsilon
from gdpsr_agent.lab.results import reusable_runs, write_results
from gdpsr_agent.lab.run import run_experiment

__all__ = ["WORLD_SETS", "main", "parse_curve", "run_many", "summary_table"]

WORLD_SETS: dict[str, tuple[str, ...]] = {
    "tuning": tuple(f"random:{s}" for s in (2, 8, 10, 11, 22, 24, 27, 42)),
    "heldout": tuple(f"random:{s}" for s in (25, 26, 30, 40, 49, 57, *range(100, 112))),
}


def parse_curve(text: str) -> tuple[str, float | None]:
    """``"method:epsilon"`` or ``"method"`` -> ``(method, epsilon or None)``."""
    name, _, eps = text.partition(":")
    if not name:
        raise ValueError(f"bad curve {text!r}: expected METHOD or METHOD:EPSILON")
    if eps:
        return name, float(eps)
    return name, (0.2 if uses_epsilon(name) else None)


def _slug(world: str) -> str:
    return Path(world).stem if world.endswith((".map", ".pomdp")) else world.replace(":", "-")


def run_many(
    worlds: Sequence[str],
    curves: Sequence[tuple[str, float | None]],
    out: Path,
    *,
    budget: int,
    eval_every: int,
    runs: int,
    n_eval: int = 100,
    seed: int = 0,
    jobs: int = 1,
    options: dict | None = None,
    progress: bool = False,
) -> dict[str, dict]:
    """Run the curves on every world; returns ``{world: {"summary": ..., "runs": [...]}}``."""
    results = {}
    for world in worlds:
        spec = ExperimentSpec(
            world=world,
            curves=list(curves),
            budget=int(budget),
            eval_every=int(eval_every),
            runs=int(runs),
            seed=int(seed),
            options={**(options or {}), "n_eval": int(n_eval)},
            description=f"{', '.join(c[0] for c in curves)} on {world}",
        ).validate()
        folder = out / _slug(world)
        reuse = reusable_runs(spec, folder) if (folder / "results.csv").is_file() else []
        result = run_experiment(spec, jobs=jobs, reuse=reuse, progress=progress)
        write_results(result, folder)
        results[world] = {"summary": result.summary(), "runs": result.runs}
    return results


def summary_table(results: dict[str, dict], curves: Sequence, at: Sequence[int]) -> str:
    """Markdown: per world and curve, success / optimum at ``at``; then paired differences."""

    def name(c) -> str:
        return c[0] + ("" if c[1] is None else f" ε={c[1]:g}")

    curves = [tuple(c) for c in curves]
    head = "| world | optimum | " + " | ".join(f"{name(c)} @{n}" for c in curves for n in at)
    lines = [head + " |", "|---" * (2 + len(curves) * len(at)) + "|"]
    fractions: dict[tuple, list[list[float]]] = {c: [] for c in curves}
    for world, entry in results.items():
        summary = entry["summary"]
        opt = float(summary["oracle"]["pomdp"])
        cells = []
        for c in curves:
            curve = next(x for x in summary["curves"] if (x["mode"], x["epsilon"]) == (c[0], c[1]))
            means = dict(zip(curve["trajectories"], curve["mean"], strict=True))
            cells += [f"{means[n]:.3f}" if n in means else "" for n in at]
            fractions[c].append([means.get(n, np.nan) / opt for n in at])
        lines.append(f"| {world} | {opt:.3f} | " + " | ".join(cells) + " |")
    mean_cells = []
    for c in curves:
        f = np.array(fractions[c])
        mean_cells += [f"{np.nanmean(f[:, j]):.3f}" for j in range(len(at))]
    lines.append("| mean fraction of the optimum | 1 | " + " | ".join(mean_cells) + " |")
    if len(curves) < 2:
        return "\n".join(lines)  # nothing to pair
    # paired by (world, run): run i of every curve on a world shares its seed
    points: dict[tuple, dict[tuple, dict[int, float]]] = {c: {} for c in curves}
    for world, entry in results.items():
        for r in entry["runs"]:
            key = (r.method, r.epsilon)
            if key in points:
                points[key][(world, r.run)] = dict(r.points)
    base = points[curves[0]]
    lines += [
        "",
        "| trajectories | "
        + " | ".join(f"{name(c)} − {name(curves[0])}" for c in curves[1:])
        + " |",
    ]
    lines.append("|---" * len(curves) + "|")
    for n in at:
        cells = []
        for c in curves[1:]:
            other = points[c]
            d = np.array(
                [
                    other[k][n] - base[k][n]
                    for k in sorted(set(other) & set(base))
                    if n in other[k] and n in base[k]
                ]
            )
            se = d.std(ddof=1) / np.sqrt(d.size) if d.size > 1 else float("nan")
            cells.append(f"{d.mean():+.3f} ± {se:.3f} ({d.size} pairs)" if d.size else "")
        lines.append(f"| {n} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """Command line: run, write ``OUT/<world>/`` and ``OUT/summary.md``, print the table."""
    parser = argparse.ArgumentParser(
        prog="python -m gdpsr_agent.lab.many_worlds", description=__doc__.split("\n")[0]
    )
    parser.add_argument(
        "--worlds",
        nargs="+",
        required=True,
        help=f"world names or the sets {', '.join(WORLD_SETS)} (expanded)",
    )
    parser.add_argument("--curves", nargs="+", required=True, help="METHOD[:EPSILON] ...")
    parser.add_argument("--budget", type=int, default=300)
    parser.add_argument("--eval-every", type=int, default=100)
    parser.add_argument("--runs", type=int, default=6)
    parser.add_argument("--n-eval", type=int, default=100)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--jobs", type=int, default=1)
    parser.add_argument("--options", default="{}", help="JSON options of every spec")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args(argv)
    worlds = [w for item in args.worlds for w in WORLD_SETS.get(item, (item,))]
    curves = [parse_curve(c) for c in args.curves]
    options = json.loads(args.options)
    if not isinstance(options, dict):
        parser.error("--options must be a JSON object")
    try:
        results = run_many(
            worlds,
            curves,
            args.out,
            budget=args.budget,
            eval_every=args.eval_every,
            runs=args.runs,
            n_eval=args.n_eval,
            seed=args.seed,
            jobs=args.jobs,
            options=options,
            progress=True,
        )
    except ValueError as error:
        parser.error(str(error))
    at = list(range(args.eval_every, args.budget + 1, args.eval_every))
    table = summary_table(results, curves, at)
    (args.out / "summary.md").write_text(table + "\n")
    print(table)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

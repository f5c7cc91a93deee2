"""Results of experiments: curves, oracle values, the CSV/JSON files and Markdown tables.

:func:`gdpsr_agent.lab.run.run_experiment` returns an :class:`ExperimentResult`;
:func:`write_results` writes ``results.csv`` (one row per run x evaluation) and ``summary.json``
of the shape::

    {"world": str, "oracle": {"mdp": float, "pomdp": float},
     "curves": [{"mode": str, "epsilon": float | null, "trajectories": [int], "mean": [float],
                 "std": [float], "runs": int, "seconds_per_run": float,
                 "return_mean": [float], "return_std": [float], "return_ci95": [float],
                 "discounted_return_mean": [float], "discounted_return_std": [float],
                 "discounted_return_ci95": [float]}]}

``mean``/``std`` are the success (:func:`gdpsr_env.scoring.succeeded`) over runs. The
``*return*`` keys are there when the runs report returns (every built-in method does): over
runs, the mean, standard deviation and 95 % interval half-width (``1.96 std / sqrt(runs)``,
ddof 1) of each run's mean return per evaluation episode, undiscounted and discounted by the
world's discount. Worlds without terminal states (the classic benchmarks) are judged by them.
results.csv then has the :data:`RETURN_CSV_FIELDS` columns too: each run's mean returns with
their 95 % intervals over its evaluation episodes.
"""

from __future__ import annotations

import csv
import dataclasses
import json
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gdpsr_agent.lab.registry import ExperimentSpec, RunResult
from gdpsr_agent.worlds import oracle_values
from gdpsr_env.scoring import Z95

__all__ = [
    "CSV_FIELDS",
    "RETURN_CSV_FIELDS",
    "TIMED_CSV_FIELDS",
    "CurveResult",
    "ExperimentResult",
    "csv_fields",
    "csv_rows",
    "markdown_paired",
    "markdown_returns",
    "markdown_table",
    "oracle_values",
    "paired_counts",
    "paired_differences",
    "read_csv",
    "reusable_runs",
    "summarise",
    "write_results",
]


# ------------------------------------------------------------------------------------ results
@dataclass
class CurveResult:
    """One curve aggregated over its runs."""

    mode: str
    epsilon: float | None
    trajectories: list
    mean: list
    std: list
    runs: int
    seconds_per_run: float
    #: ``{key: [value per trajectory count]}`` of the return keys (module doc); empty when no
    #: run reports returns.
    returns: dict = dataclasses.field(default_factory=dict)

    def as_dict(self) -> dict:
        """The summary.json entry of this curve."""
        out = {
            "mode": self.mode,
            "epsilon": None if self.epsilon is None else float(self.epsilon),
            "trajectories": [int(n) for n in self.trajectories],
            "mean": [float(v) for v in self.mean],
            "std": [float(v) for v in self.std],
            "runs": int(self.runs),
            "seconds_per_run": float(self.seconds_per_run),
        }
        for key, values in self.returns.items():  # null where undefined (one run): plain JSON
            out[key] = [float(v) if np.isfinite(v) else None for v in values]
        return out


@dataclass
class ExperimentResult:
    """All runs of an experiment, with its spec and the world's oracle values."""

    spec: ExperimentSpec
    runs: list  # of RunResult, in task order
    oracle: dict
    seconds: float = 0.0

    @property
    def curves(self) -> list[CurveResult]:
        """Curves in the spec's order."""
        return summarise(self.runs, self.spec.curves)

    def summary(self) -> dict:
        """The summary.json content."""
        return {
            "world": str(self.spec.world),
            "oracle": {"mdp": float(self.oracle["mdp"]), "pomdp": float(self.oracle["pomdp"])},
            "curves": [c.as_dict() for c in self.curves],
        }


def summarise(runs: Iterable[RunResult], curves: Sequence | None = None) -> list[CurveResult]:
    """Mean and standard deviation over runs at every evaluation point of each curve.

    An evaluation point missing from some runs is averaged over the runs that have it.
    """
    groups: dict[tuple, list[RunResult]] = {}
    for r in runs:
        groups.setdefault((r.method, r.epsilon), []).append(r)
    order = list(curves) if curves is not None else list(groups)
    out = []
    for key in order:
        key = tuple(key)
        group = groups.get(key, [])
        if not group:
            continue
        ns = sorted({n for r in group for n, _ in r.points})
        mean, std = [], []
        for n in ns:
            vals = np.array([s for r in group for m, s in r.points if m == n])
            mean.append(float(vals.mean()))
            std.append(float(vals.std()))
        out.append(
            CurveResult(
                key[0],
                key[1],
                ns,
                mean,
                std,
                len(group),
                float(np.mean([r.seconds for r in group])),
                _return_summary(group, ns),
            )
        )
    return out


def _return_summary(group: list[RunResult], ns: list[int]) -> dict:
    """The return keys of a curve (module doc) over the runs that report returns."""
    with_returns = [r for r in group if r.returns]
    if not with_returns:
        return {}
    out: dict[str, list] = {}
    for name, column in (("return", 0), ("discounted_return", 3)):
        means, stds, cis = [], [], []
        for n in ns:
            vals = np.array(
                [
                    ret[column]
                    for r in with_returns
                    for (m, _), ret in zip(r.points, r.returns, strict=True)
                    if m == n
                ]
            )
            if vals.size == 0:  # only runs without returns reached this point
                means.append(float("nan"))
                stds.append(float("nan"))
                cis.append(float("nan"))
                continue
            means.append(float(vals.mean()))
            stds.append(float(vals.std()))
            # one run: no spread to say anything with
            half = Z95 * vals.std(ddof=1) / np.sqrt(vals.size) if vals.size > 1 else np.nan
            cis.append(float(half))
        out[f"{name}_mean"], out[f"{name}_std"], out[f"{name}_ci95"] = means, stds, cis
    return out


# ------------------------------------------------------------------------------------ writers
CSV_FIELDS = ("world", "mode", "epsilon", "run", "seed", "trajectories", "success", "wall_seconds")
#: The columns of an experiment with option ``learning_time``: its runs' learning seconds too.
TIMED_CSV_FIELDS = (*CSV_FIELDS, "learn_seconds")
#: The columns after those when the runs report returns: each run's mean return per
#: evaluation episode and its 95 % interval, undiscounted and discounted.
RETURN_CSV_FIELDS = (
    "return",
    "return_ci_low",
    "return_ci_high",
    "discounted_return",
    "discounted_return_ci_low",
    "discounted_return_ci_high",
)


def csv_fields(timed: bool, returns: bool = False) -> tuple[str, ...]:
    """The results.csv header: :data:`TIMED_CSV_FIELDS` if ``timed``, else :data:`CSV_FIELDS`.

    With ``returns``, followed by :data:`RETURN_CSV_FIELDS`.
    """
    base = TIMED_CSV_FIELDS if timed else CSV_FIELDS
    return (*base, *RETURN_CSV_FIELDS) if returns else base


def write_results(result: ExperimentResult, out: Path | str) -> dict[str, Path]:
    """Write ``results.csv``, ``summary.json`` and ``spec.json`` under ``out``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths = {
        "csv": out / "results.csv",
        "summary": out / "summary.json",
        "spec": out / "spec.json",
    }
    timed = any(r.learn_seconds is not None for r in result.runs)
    returns = any(r.returns for r in result.runs)
    with open(paths["csv"], "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(csv_fields(timed, returns))
        for r in result.runs:
            writer.writerows(csv_rows(r, timed, returns))
    paths["summary"].write_text(json.dumps(result.summary(), indent=2) + "\n")
    spec = dataclasses.asdict(result.spec)
    spec["seconds"] = result.seconds
    spec["oracle"] = result.oracle
    paths["spec"].write_text(json.dumps(spec, indent=2) + "\n")
    return paths


def csv_rows(r: RunResult, timed: bool = False, returns: bool = False) -> list[list]:
    """The results.csv rows of one run (in :func:`csv_fields` order).

    With ``timed`` a column holds the run's learning seconds at each point (empty for a run
    that has none); with ``returns`` the :data:`RETURN_CSV_FIELDS` follow (empty likewise).
    """
    eps = "" if r.epsilon is None else r.epsilon
    rows = [
        [r.world, r.method, eps, r.run, r.seed, n, f"{s:.6g}", f"{w:.4f}"]
        for (n, s), w in zip(r.points, r.elapsed, strict=True)
    ]
    if timed:
        learn = r.learn_seconds or [None] * len(rows)
        for row, v in zip(rows, learn, strict=True):
            row.append("" if v is None else f"{v:.4f}")
    if returns:
        stats = r.returns or [None] * len(rows)
        for row, ret in zip(rows, stats, strict=True):
            row.extend([""] * len(RETURN_CSV_FIELDS) if ret is None else [f"{v:.6g}" for v in ret])
    return rows


def reusable_runs(spec: ExperimentSpec, folder: Path | str) -> list[RunResult]:
    """The runs of an earlier output folder that belong to ``spec`` (for ``reuse=``).

    ``folder`` holds ``spec.json`` and ``results.csv`` (or, from an interrupted experiment,
    ``partial.csv``). Its experiment must match ``spec`` in world, budget, evaluation period,
    seed and options -- otherwise its runs would be other runs under the same names, and a
    ValueError says which field differs. Of its runs, those of ``spec``'s curves with a run
    index below ``spec.runs`` are returned.

    """
    folder = Path(folder)
    spec.validate()
    spec_path = folder / "spec.json"
    csv_path = folder / "results.csv"
    if not csv_path.is_file():
        csv_path = folder / "partial.csv"
    if not spec_path.is_file() or not csv_path.is_file():
        raise ValueError(f"{folder} holds no spec.json and results.csv (or partial.csv)")
    try:
        earlier = json.loads(spec_path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        raise ValueError(f"{spec_path} is not readable JSON: {error}") from None
    if not isinstance(earlier, dict):
        raise ValueError(f"{spec_path} does not hold an experiment spec")
    mine = json.loads(json.dumps(dataclasses.asdict(spec)))
    for key in ("world", "budget", "eval_every", "seed", "options"):
        if earlier.get(key) != mine[key]:
            raise ValueError(
                f"{folder} is another experiment: {key} {earlier.get(key)!r} there, "
                f"{mine[key]!r} here"
            )
    wanted = set(spec.curves)
    return [
        r
        for r in read_csv(csv_path)
        if r.world == spec.world and (r.method, r.epsilon) in wanted and r.run < spec.runs
    ]


def read_csv(path: Path | str) -> list[RunResult]:
    """Read ``results.csv`` back into RunResults (for re-plotting and merging)."""
    rows: dict[tuple, RunResult] = {}
    with open(path, newline="") as f:
        for row in csv.DictReader(f):
            eps = None if row["epsilon"] == "" else float(row["epsilon"])
            key = (row["world"], row["mode"], eps, int(row["run"]))
            r = rows.get(key)
            if r is None:
                r = rows[key] = RunResult(
                    row["world"], row["mode"], eps, int(row["run"]), int(row["seed"]), [], [], 0.0
                )
            r.points.append((int(row["trajectories"]), float(row["success"])))
            r.elapsed.append(float(row["wall_seconds"]))
            if row.get("learn_seconds"):
                r.learn_seconds = [*(r.learn_seconds or []), float(row["learn_seconds"])]
            if row.get("return"):  # results.csv files before returns lack the columns
                ret = tuple(float(row[k]) for k in RETURN_CSV_FIELDS)
                r.returns = [*(r.returns or []), ret]
            r.seconds = max(r.seconds, r.elapsed[-1])
    return list(rows.values())


def markdown_table(summary: dict, at: Sequence[int] | None = None) -> str:
    """Success (mean ± std) of every curve at the given trajectory counts, as Markdown.

    Parameters
    ----------
    summary : dict
        A summary.json content.
    at : sequence of int, optional
        Trajectory counts (columns); default every 100 up to the largest evaluated.

    """
    curves = summary["curves"]
    if at is None:
        top = max((max(c["trajectories"]) for c in curves), default=0)
        at = list(range(100, top + 1, 100)) or sorted(
            {n for c in curves for n in c["trajectories"]}
        )
    head = "| curve | runs | " + " | ".join(str(n) for n in at) + " | s / run |"
    lines = [head, "|---" * (len(at) + 3) + "|"]
    for c in curves:
        vals = dict(zip(c["trajectories"], zip(c["mean"], c["std"], strict=True), strict=True))
        name = c["mode"] + ("" if c["epsilon"] is None else f" ε={c['epsilon']:g}")
        cells = [f"{vals[n][0]:.3f} ± {vals[n][1]:.3f}" if n in vals else "" for n in at]
        lines.append(
            f"| {name} | {c['runs']} | " + " | ".join(cells) + f" | {c['seconds_per_run']:.0f} |"
        )
    o = summary["oracle"]
    lines.append("| POMDP optimum | | " + " | ".join(f"{o['pomdp']:.3f}" for _ in at) + " | |")
    lines.append("| MDP bound | | " + " | ".join(f"{o['mdp']:.3f}" for _ in at) + " | |")
    return "\n".join(lines)


def markdown_returns(summary: dict, oracle: dict, at: Sequence[int] | None = None) -> str:
    """Mean return per episode (± 95 % interval over runs) of every curve, as Markdown.

    The table of a world without a goal: the curves' ``return_mean`` and
    ``discounted_return_mean`` at the trajectory counts ``at`` (default: every evaluated one),
    then the oracle's undiscounted returns (``pomdp``, ``mdp``, ``random``).
    """
    curves = [c for c in summary["curves"] if "return_mean" in c]
    if at is None:
        at = sorted({n for c in curves for n in c["trajectories"]})
    lines = [
        "| curve | runs | " + " | ".join(str(n) for n in at) + " | discounted at the last |",
        "|---" * (len(at) + 3) + "|",
    ]

    def cell(mean, ci) -> str:
        if mean is None:
            return ""
        return f"{mean:.2f}" + ("" if ci is None else f" ± {ci:.2f}")

    for c in curves:
        vals = dict(
            zip(
                c["trajectories"],
                zip(c["return_mean"], c["return_ci95"], strict=True),
                strict=True,
            )
        )
        name = c["mode"] + ("" if c["epsilon"] is None else f" ε={c['epsilon']:g}")
        cells = [cell(*vals[n]) if n in vals else "" for n in at]
        last = cell(c["discounted_return_mean"][-1], c["discounted_return_ci95"][-1])
        lines.append(f"| {name} | {c['runs']} | " + " | ".join(cells) + f" | {last} |")
    exact = oracle.get("pomdp_exact", True)
    for key, label in (
        ("pomdp", "POMDP optimum" if exact else "POMDP lower bound (PBVI)"),
        ("mdp", "MDP bound"),
        ("random", "uniform random"),
    ):
        if oracle.get(key) is not None:
            lines.append(f"| {label} | | " + " | ".join(f"{oracle[key]:.2f}" for _ in at) + " | |")
    return "\n".join(lines)


def _measure(r: RunResult, value: str) -> dict[int, float]:
    """``{trajectories: value}`` of a run: its success, or its mean return per episode."""
    if value == "success":
        return dict(r.points)
    if value == "return":
        if not r.returns:
            return {}
        return {int(n): float(ret[0]) for (n, _), ret in zip(r.points, r.returns, strict=True)}
    raise ValueError(f"value must be 'success' or 'return', got {value!r}")


def paired_differences(
    runs: Iterable[RunResult], a: tuple, b: tuple, at: Sequence[int], value: str = "success"
) -> list[tuple[int, float, float, int]]:
    """Success (or return) of curve ``a`` minus curve ``b``, run by run, at trajectory counts.

    Run ``r`` of every curve of an experiment starts from the same seed (the same first
    batch), so the paired difference has a much smaller spread than the two curves.

    Parameters
    ----------
    runs : iterable of RunResult
    a, b : (method, epsilon)
        The two curves.
    at : sequence of int
        Trajectory counts.
    value : {"success", "return"}, default="success"
        What is compared: the success rate, or the mean undiscounted return per episode
        (a run without returns has no pair).

    Returns
    -------
    list of (trajectories, mean, standard error, pairs)
        Mean difference and its standard error over the runs evaluated at that count in both
        curves (standard error NaN with fewer than two pairs).

    """
    by_curve: dict[tuple, dict[int, dict[int, float]]] = {}
    for r in runs:
        by_curve.setdefault((r.method, r.epsilon), {})[r.run] = _measure(r, value)
    ra, rb = by_curve.get(tuple(a), {}), by_curve.get(tuple(b), {})
    out = []
    for n in at:
        d = np.array(
            [ra[i][n] - rb[i][n] for i in sorted(set(ra) & set(rb)) if n in ra[i] and n in rb[i]]
        )
        se = float(d.std(ddof=1) / np.sqrt(d.size)) if d.size >= 2 else float("nan")
        out.append((int(n), float(d.mean()) if d.size else float("nan"), se, int(d.size)))
    return out


def paired_counts(curves: Sequence[dict]) -> list[int]:
    """The rows of a paired table: every hundredth trajectory that some curve was evaluated at.

    ``curves``: a summary's curves (each with its ``trajectories``). Where no evaluation falls
    on a multiple of 100, every evaluated count.
    """
    evaluated = sorted({int(n) for c in curves for n in c["trajectories"]})
    return [n for n in evaluated if n % 100 == 0] or evaluated


def markdown_paired(
    runs: Sequence[RunResult], curves: Sequence, at: Sequence[int], value: str = "success"
) -> str:
    """Markdown table of every curve minus the first, paired by run (mean ± standard error).

    ``value``: what is compared (:func:`paired_differences`); returns get two decimals.
    """
    curves = [tuple(c) for c in curves]

    def name(c: tuple) -> str:
        return c[0] + ("" if c[1] is None else f" ε={c[1]:g}")

    first = curves[0]
    cols = curves[1:]
    lines = [
        "| trajectories | " + " | ".join(f"{name(c)} − {name(first)}" for c in cols) + " |",
        "|---" * (len(cols) + 1) + "|",
    ]
    diffs = [paired_differences(runs, c, first, at, value) for c in cols]
    digits = 3 if value == "success" else 2
    for i, n in enumerate(at):
        cells = [f"{d[i][1]:+.{digits}f} ± {d[i][2]:.{digits}f}" if d[i][3] else "" for d in diffs]
        lines.append(f"| {n} | " + " | ".join(cells) + " |")
    return "\n".join(lines)

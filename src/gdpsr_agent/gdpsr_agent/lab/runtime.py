"""Figure 3: the run time each method needs to reach the same levels of success.

An experiment with option ``learning_time`` (preset ``fig3``) records, at every evaluation of
every run, the wall-clock seconds of learning work behind the evaluated policy (sampling,
relearning and replanning; evaluations excluded; see
:func:`gdpsr_agent.lab.run.learning_seconds`). Here, for every run and every success level
``L`` on a grid, the time to ``L`` is that number at the run's first evaluation whose success
is at least ``L``; a run that never reaches ``L`` has no time for it, and the count of runs
that do is reported beside the mean and standard deviation over them. (A regular run times its
learn-and-plan from scratch only at those evaluations, where it first reaches a new multiple of
:data:`gdpsr_agent.lab.run.LEVEL_STEP`; its other points hold NaN.)

``python -m gdpsr_agent.lab.runtime RUN_DIR [PNG]`` prints the table of a run folder of
``scripts/experiment`` and writes its ``runtime.json`` (and the plot).
"""

from __future__ import annotations

import json
import sys
from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np

from gdpsr_agent.lab.registry import RunResult

__all__ = [
    "first_reaching",
    "level_grid",
    "markdown_runtime",
    "plot_runtime",
    "runtime_summary",
    "time_to_level",
]


def level_grid(runs: Iterable[RunResult], step: float = 0.1) -> list[float]:
    """Success levels ``step, 2 step, ...`` up to the highest success any run evaluated."""
    top = max((s for r in runs for _, s in r.points), default=0.0)
    k = int(np.floor(top / step + 1e-9))
    return [round(step * i, 10) for i in range(1, k + 1)]


def first_reaching(run: RunResult, level: float) -> tuple[int, float] | None:
    """``(trajectories, learning seconds)`` at the first evaluation with success >= ``level``.

    None if the run never reaches ``level``; ValueError if it recorded no learning seconds.
    """
    if run.learn_seconds is None or len(run.learn_seconds) != len(run.points):
        raise ValueError(
            f"run {run.method} eps={run.epsilon} #{run.run} recorded no learning seconds "
            "(run it with option learning_time)"
        )
    for (n, success), seconds in zip(run.points, run.learn_seconds, strict=True):
        if success >= level - 1e-12:
            if not np.isfinite(seconds):
                raise ValueError(
                    f"run {run.method} eps={run.epsilon} #{run.run} was not timed at {n} "
                    f"trajectories, where it first reaches {level:g} (levels are multiples "
                    "of gdpsr_agent.lab.run.LEVEL_STEP)"
                )
            return int(n), float(seconds)
    return None


def time_to_level(run: RunResult, level: float) -> float | None:
    """Learning seconds of ``run`` at its first evaluation with success >= ``level`` (or None)."""
    hit = first_reaching(run, level)
    return None if hit is None else hit[1]


def runtime_summary(
    runs: Sequence[RunResult], curves: Sequence, levels: Sequence[float] | None = None
) -> dict:
    """Time to every level, per curve: mean, std and the number of runs reaching it.

    Parameters
    ----------
    runs : sequence of RunResult
        Runs with ``learn_seconds``.
    curves : sequence of (method, epsilon)
        The curves, in order; the first is the numerator of ``ratio``.
    levels : sequence of float, optional
        Success levels; default :func:`level_grid` of the runs.

    Returns
    -------
    dict
        ``{"levels": [...], "curves": [{"mode", "epsilon", "runs", "reached": [int],
        "mean": [float | None], "std": [float | None], "trajectories": [float | None]}],
        "ratio": [float | None], "paired": [{"pairs", "mean", "se"}]}``: per level, the
        runs reaching it, the mean and std of their seconds and their mean trajectories at
        that point. ``ratio`` is the first curve's mean time over the second's (None where
        either has no run reaching the level); ``paired`` the first curve's seconds minus the
        second's, run by run (same run index, same seed) over the runs where both reach the
        level, mean and standard error (None with fewer than two pairs).

    """
    levels = [float(v) for v in (level_grid(runs) if levels is None else levels)]
    out: dict = {"levels": levels, "curves": []}
    hits: list[dict] = []
    for method, eps in curves:
        group = [r for r in runs if (r.method, r.epsilon) == (method, eps)]
        entry: dict = {
            "mode": method,
            "epsilon": None if eps is None else float(eps),
            "runs": len(group),
            "reached": [],
            "mean": [],
            "std": [],
            "trajectories": [],
        }
        by_level = {}
        for level in levels:
            got = {r.run: h for r in group if (h := first_reaching(r, level)) is not None}
            by_level[level] = got
            t = np.array([h[1] for h in got.values()])
            n = np.array([h[0] for h in got.values()])
            entry["reached"].append(int(t.size))
            entry["mean"].append(float(t.mean()) if t.size else None)
            entry["std"].append(float(t.std()) if t.size else None)
            entry["trajectories"].append(float(n.mean()) if n.size else None)
        out["curves"].append(entry)
        hits.append(by_level)
    if len(out["curves"]) >= 2:
        a, b = out["curves"][0]["mean"], out["curves"][1]["mean"]
        out["ratio"] = [x / y if x is not None and y else None for x, y in zip(a, b, strict=True)]
        out["paired"] = []
        for level in levels:
            ha, hb = hits[0][level], hits[1][level]
            d = np.array([ha[i][1] - hb[i][1] for i in sorted(set(ha) & set(hb))])
            out["paired"].append(
                {
                    "pairs": int(d.size),
                    "mean": float(d.mean()) if d.size else None,
                    "se": float(d.std(ddof=1) / np.sqrt(d.size)) if d.size >= 2 else None,
                }
            )
    return out


def _name(c: dict) -> str:
    return c["mode"] + ("" if c["epsilon"] is None else f" ε={c['epsilon']:g}")


def markdown_runtime(summary: dict) -> str:
    """The summary as a Markdown table, one row per level.

    Per curve the mean ± std seconds over the runs reaching the level (how many of all) and
    their mean trajectories there; then the ratio of the first curve's mean to the second's
    and their paired difference (mean ± standard error, pairs).
    """
    curves = summary["curves"]
    head = "| success ≥ | " + " | ".join(f"{_name(c)}: s (runs)" for c in curves)
    head += " | " + " | ".join(f"{_name(c)}: trajectories" for c in curves)
    ratio, paired = summary.get("ratio"), summary.get("paired")
    extra = 0
    if ratio is not None:
        a, b = _name(curves[0]), _name(curves[1])
        head += f" | {a} / {b} | {a} − {b}: s, paired (pairs)"
        extra = 2
    lines = [head + " |", "|---" * (2 * len(curves) + 1 + extra) + "|"]
    for i, level in enumerate(summary["levels"]):
        cells = []
        for c in curves:
            n, m, s = c["reached"][i], c["mean"][i], c["std"][i]
            cells.append(f"{m:.1f} ± {s:.1f} ({n}/{c['runs']})" if n else f"— (0/{c['runs']})")
        for c in curves:
            n = c.get("trajectories", [None] * len(summary["levels"]))[i]
            cells.append("—" if n is None else f"{n:.0f}")
        if ratio is not None:
            cells.append("—" if ratio[i] is None else f"{ratio[i]:.1f}")
            p = paired[i] if paired else {"pairs": 0, "mean": None, "se": None}
            if p["pairs"] >= 2:
                cells.append(f"{p['mean']:+.1f} ± {p['se']:.1f} ({p['pairs']})")
            else:
                cells.append(f"— ({p['pairs']})")
        lines.append(f"| {level:g} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def plot_runtime(path: Path | str, summary: dict, title: str = "") -> Path:
    """Mean ± std seconds to each level per curve (log scale), runs reaching written beside.

    Parameters
    ----------
    path : path-like
        The PNG to write.
    summary : dict
        :func:`runtime_summary`'s result.
    title : str, optional
        The plot's title.

    Returns
    -------
    Path
        ``path``.

    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.5))
    levels = np.asarray(summary["levels"])
    n_curves = len(summary["curves"])
    width = 0.02
    for j, c in enumerate(summary["curves"]):
        x = levels + (j - (n_curves - 1) / 2) * width
        have = [i for i, n in enumerate(c["reached"]) if n]
        if not have:
            continue
        mean = np.array([c["mean"][i] for i in have])
        std = np.array([c["std"][i] for i in have])
        # A log axis cannot show mean - std <= 0: the lower bar stops at a tenth of the mean.
        lower = np.minimum(std, 0.9 * mean)
        bars = ax.errorbar(x[have], mean, yerr=[lower, std], marker="o", capsize=3, label=_name(c))
        for i, m in zip(have, mean, strict=True):
            ax.annotate(
                f"{c['reached'][i]}/{c['runs']}",
                (x[i], m),
                textcoords="offset points",
                xytext=(6, -10 if j % 2 else 6),
                fontsize=7,
                color=bars[0].get_color(),
            )
    ax.set_yscale("log")
    ax.set_xlabel("success rate reached (first evaluation at or above)")
    ax.set_ylabel("learning seconds (sampling + relearn + replan)")
    ax.set_xticks(levels)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(loc="upper left")
    if title:
        ax.set_title(title)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def main(argv: list[str] | None = None) -> int:
    """``RUN_DIR [PNG]``: print the table of a run folder, write its runtime.json and plot."""
    from gdpsr_agent.lab.registry import ExperimentSpec
    from gdpsr_agent.lab.results import read_csv

    args = sys.argv[1:] if argv is None else argv
    if not args or len(args) > 2:
        print("usage: python -m gdpsr_agent.lab.runtime RUN_DIR [PNG]", file=sys.stderr)
        return 2
    folder = Path(args[0])
    spec_json = json.loads((folder / "spec.json").read_text())
    spec = ExperimentSpec(
        **{k: v for k, v in spec_json.items() if k in ExperimentSpec.__dataclass_fields__}
    ).validate()
    runs = read_csv(folder / "results.csv")
    summary = runtime_summary(runs, spec.curves)
    if "machine" in spec_json:
        summary["machine"] = spec_json["machine"]
    (folder / "runtime.json").write_text(json.dumps(summary, indent=2) + "\n")
    print(markdown_runtime(summary))
    if len(args) == 2:
        title = f"{spec.world}, {spec.runs} runs: learning seconds to each success level"
        plot_runtime(args[1], summary, title)
    return 0


if __name__ == "__main__":
    sys.exit(main())

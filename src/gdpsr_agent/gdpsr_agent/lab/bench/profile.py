"""Sections ``split`` and ``profile``: where the time of one adaptive GW-25 run goes.

``split``: the learner's own timers; ``profile`` (only with ``--profile``): pyinstrument.
"""

from __future__ import annotations

from pathlib import Path

from gdpsr_agent.lab.bench.common import learn, say

#: The profile of a full run, as measured on the date it gives.
PROFILE_NOTE = (
    "pyinstrument on one adaptive GW-25 run of 600 trajectories (seed 0; `scripts/bench "
    "--profile` runs the same at `--profile-budget`), 33.1 s under the profiler on "
    "2026-12-17: 71 % is scikit-learn's Cython tree builder itself (25 trees per growth, 10 "
    "growths per plan, one plan per batch of 10 trajectories, so 51 plans, each on every "
    "stored trajectory); 11.5 % the new trees' leaf indices on the distinct [state, action] "
    "rows (scikit-learn's `Tree.apply`); 4 % the frozen iterations (two sparse products per "
    "iteration on those indices); the distinct rows and the targets 2.5 %; the online TPSR "
    "update 2.5 %, sampling and evaluation 2.7 %. Before the FQI changes of 2026-12-17 the "
    "same run took 50.1 s under the profiler: cloning and re-validating the 25-tree forest at "
    "every growth was a third of the growth time, the training inputs were predicted "
    "separately from the successors, a new `RandomState(seed)` per tree (~125 µs each, "
    "12,075 trees) was another 5 %, and the estimator's own `fit` around the builder (tags, "
    "parameter and pruning checks) 5 % more: each tree's state now comes from re-seeding one "
    "instance (2 µs), and the tree is built by scikit-learn's builder called directly. Those "
    "are gone and the results are bit-for-bit the same (the committed runs reproduce "
    "exactly); what is left is the tree builder itself and its leaf lookups, so the remaining "
    "levers change the algorithm (growths per plan, trees per forest, plans per run), which "
    "this project has not done to meet a speed target (EXPERIMENTS.md, *Ablation: growing "
    "iterations*)."
)


def bench_profile(args) -> dict:
    """Pyinstrument of one adaptive GW-25 run; the learner's own timing split."""
    from pyinstrument import Profiler

    profiler = Profiler(interval=0.005)
    profiler.start()
    lr, _, seconds = learn("gw25", "adaptive", args.profile_budget, args.seed)
    profiler.stop()
    text = profiler.output_text(unicode=False, color=False, show_all=False)
    Path(args.out_dir).mkdir(parents=True, exist_ok=True)
    (Path(args.out_dir) / "profile.txt").write_text(text)
    say(text[:6000])
    return {"seconds": seconds, "timings": lr.total_timings_, "budget": args.profile_budget}


def split_run(args) -> dict:
    """The learner's timing split over one adaptive GW-25 run (cheap profile)."""
    lr, _, seconds = learn("gw25", "adaptive", args.split_budget, args.seed)
    t = dict(lr.total_timings_)
    say(
        f"[split] adaptive gw25 {args.split_budget} trajectories: {seconds:.1f} s = relearn "
        f"{t['relearn']:.1f} + filter {t['filter']:.1f} + FQI {t['fqi']:.1f} + sampling and "
        f"evaluation {seconds - t['relearn'] - t['replan']:.1f}"
    )
    return {"seconds": seconds, **t, "budget": args.split_budget}


def report(res: dict, args) -> str:
    """The section's markdown (empty without its numbers)."""
    L: list[str] = []
    if "split" in res or "profile" in res:
        L += ["## Where the time goes", ""]
        if "split" in res:
            s = res["split"]
            other = s["seconds"] - s["relearn"] - s["replan"]
            L += [
                f"One adaptive GW-25 run of {s['budget']} trajectories (the learner's own "
                f"timers): {s['seconds']:.1f} s = FQI {s['fqi']:.1f} s "
                f"({100 * s['fqi'] / s['seconds']:.0f} %), relearn (statistics + Brand + "
                f"model) {s['relearn']:.1f} s ({100 * s['relearn'] / s['seconds']:.0f} %), "
                f"filtering for FQI {s['filter']:.2f} s, sampling and evaluation "
                f"{other:.1f} s ({100 * other / s['seconds']:.0f} %).",
                "",
            ]
        L += [PROFILE_NOTE, ""]
    return "\n".join(L)

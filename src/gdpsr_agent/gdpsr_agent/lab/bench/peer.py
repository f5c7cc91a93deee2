"""Section ``peer``: our learner on PSRToolbox's gridworld next to PSRToolbox's own numbers.

The world is the builtin ``psrtoolbox52``, transcribed from PSRToolbox's ``GridWorld.java``.
"""

from __future__ import annotations

from gdpsr_agent.lab.bench.common import say

#: The builtin world: PSRToolbox's gridworld, transcribed from its GridWorld.java.
PEER_WORLD = "psrtoolbox52"
#: PSRToolbox's own numbers on its gridworld: random exploration then plan, TPSR rank 5,
#: 10 seeds, success of 100 greedy episodes of length 11.
PEER_NUMBERS = {100: (0.094, 0.185, 9.0), 200: (0.124, 0.233, 23.0), 300: (0.209, 0.271, 39.0)}


def bench_peer(args) -> dict:
    """Our learner on PSRToolbox's gridworld (the builtin world psrtoolbox52), both modes."""
    from gdpsr_agent.lab.registry import ExperimentSpec
    from gdpsr_agent.lab.run import run_experiment
    from gdpsr_env.oracle import mdp_success, pomdp_value
    from gdpsr_env.worlds import load_world

    pomdp = load_world(PEER_WORLD)
    opt = pomdp_value(pomdp)
    oracle = {
        "mdp": float(mdp_success(pomdp).value),
        "pomdp": float(opt),
        "pomdp_exact": bool(opt.exact),
    }
    say(
        f"[peer] {PEER_WORLD}: {pomdp.n_states} states, MDP {oracle['mdp']:.3f}, POMDP "
        f"{oracle['pomdp']:.3f} ({'exact' if opt.exact else 'bound'})"
    )
    spec = ExperimentSpec(
        world=PEER_WORLD,
        curves=[("regular", None), ("adaptive", 0.2)],
        budget=300,
        eval_every=100,
        runs=args.peer_runs,
        seed=args.seed,
    )
    result = run_experiment(spec, jobs=1, oracle=oracle)
    curves = result.summary()["curves"]
    for c in curves:
        cells = ", ".join(
            f"{n}: {m:.3f} ± {s:.3f}"
            for n, m, s in zip(c["trajectories"], c["mean"], c["std"], strict=True)
        )
        say(
            f"[peer] ours {c['mode']:8s} ({c['runs']} runs, {c['seconds_per_run']:.1f} s/run):"
            f" {cells}"
        )
    say(
        "[peer] PSRToolbox random-then-plan: "
        + ", ".join(f"{n}: {m:.3f} ± {s:.3f} ({t:.0f} s)" for n, (m, s, t) in PEER_NUMBERS.items())
    )
    return {"oracle": oracle, "curves": curves, "runs": args.peer_runs}


def report(res: dict, args) -> str:
    """The section's markdown (empty without its numbers)."""
    L: list[str] = []
    if res.get("peer"):
        p = res["peer"]
        L += [
            "## Our learner on PSRToolbox's gridworld",
            "",
            "World: the builtin world `psrtoolbox52`, transcribed from PSRToolbox's "
            f"`GridWorld.java`: MDP bound {p['oracle']['mdp']:.3f}, POMDP optimum "
            f"{p['oracle']['pomdp']:.3f}. Success = fraction of 100 greedy test episodes of "
            "length 11 reaching G, mean ± std over runs.",
            "",
            "| learner | 100 traj. | 200 traj. | 300 traj. | s per run |",
            "|---|---|---|---|---|",
            "| PSRToolbox, random then plan (rank 5, 10 seeds) | "
            + " | ".join(f"{m:.3f} ± {s:.3f}" for m, s, _ in PEER_NUMBERS.values())
            + " | 39 |",
            "| PSRToolbox, goal-directed | diverged (~1e194), crashed at 150-180 | | | |",
        ]
        for c in p["curves"]:
            vals = dict(zip(c["trajectories"], zip(c["mean"], c["std"], strict=True), strict=True))
            name = (
                "ours, regular (random then plan, rank 3)"
                if c["mode"] == "regular"
                else f"ours, goal-directed ε = {c['epsilon']:g}"
            )
            L.append(
                f"| {name} ({c['runs']} runs) | "
                + " | ".join(
                    f"{vals[n][0]:.3f} ± {vals[n][1]:.3f}" if n in vals else ""
                    for n in (100, 200, 300)
                )
                + f" | {c['seconds_per_run']:.1f} |"
            )
        L.append("")
    return "\n".join(L)

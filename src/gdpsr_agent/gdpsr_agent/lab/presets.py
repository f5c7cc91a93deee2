"""The paper's experiments as presets (``scripts/experiment --preset NAME``).

The settings are the paper's as read in ``EXPERIMENTS.md``: trajectories of length 11, 100 in
the first batch then 10 per iteration, 600 in all, greedy evaluation on 100 test episodes; 100
runs per curve in Figure 2 and 40 in Figure 3.
"""

from __future__ import annotations

from gdpsr_agent.lab.registry import register_preset

_PAPER = {"budget": 600, "eval_every": 50, "seed": 0}
register_preset(
    "fig2a",
    {
        **_PAPER,
        "world": "gw25",
        "runs": 100,
        "curves": [("adaptive", 0.2), ("regular", None)],
        "description": "Figure 2(a): GW-25, goal-directed (eps 0.2) vs regular (uniform random)",
    },
)
register_preset(
    "fig2b",
    {
        **_PAPER,
        "world": "gw47",
        "runs": 100,
        "curves": [("adaptive", 0.2), ("regular", None)],
        "description": "Figure 2(b): GW-47, goal-directed (eps 0.2) vs regular",
    },
)
# Figure 2(b) and (d) run on to 2000 trajectories (40 runs, Figure 3's number): on our GW-47
# little is learned by 600 (EXPERIMENTS.md).
_LONG = {"world": "gw47", "budget": 2000, "eval_every": 100, "seed": 0, "runs": 40}
register_preset(
    "fig2b-long",
    {
        **_LONG,
        "curves": [("adaptive", 0.2), ("regular", None)],
        "description": "Figure 2(b) extended: GW-47, goal-directed (eps 0.2) vs regular, "
        "to 2000 trajectories",
    },
)
register_preset(
    "fig2c",
    {
        **_PAPER,
        "world": "gw25",
        "runs": 100,
        "curves": [("adaptive", 0.5), ("adaptive", 0.2), ("regular", None)],
        "description": "Figure 2(c): GW-25, eps 0.5 vs eps 0.2 vs regular",
    },
)
register_preset(
    "fig2d",
    {
        **_PAPER,
        "world": "gw47",
        "runs": 100,
        "curves": [("adaptive", 0.5), ("adaptive", 0.2), ("regular", None)],
        "description": "Figure 2(d): GW-47, eps 0.5 vs eps 0.2 vs regular",
    },
)
register_preset(
    "fig2d-long",
    {
        **_LONG,
        "curves": [("adaptive", 0.5), ("adaptive", 0.2), ("regular", None)],
        "description": "Figure 2(d) extended: GW-47, eps 0.5 vs eps 0.2 vs regular, "
        "to 2000 trajectories",
    },
)
register_preset(
    "fig3",
    {
        **_PAPER,
        "world": "gw25",
        "runs": 40,
        "curves": [("adaptive", e) for e in (0.0, 0.1, 0.2, 0.3, 0.5, 0.7, 1.0)],
        "description": "Figure 3: GW-25, goal-directed learning over a sweep "
        "of epsilon (eps 1.0 = uniform random behaviour, replanned online)",
    },
)
register_preset(
    "quick",
    {
        "world": "gw25",
        "runs": 2,
        "budget": 150,
        "eval_every": 50,
        "seed": 0,
        "curves": [("adaptive", 0.2), ("regular", None)],
        "options": {"learner": {"fqi_iterations": 20}},
        "description": "smoke test: 2 runs, 150 trajectories, 20 FQI iterations",
    },
)

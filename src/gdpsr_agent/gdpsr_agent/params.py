"""The agent parameters that configure the learner: one table for every place that builds one.

The agent node (its ROS parameters), the offline relearner (``scripts/relearn``, which reads the
parameters a bag recorded) and the experiment command line (``--set``) all turn agent
parameters into a learner through :func:`make_learner`. Which learner: the ``learner``
parameter when set (a kind of :mod:`gdpsr_agent.learners`, or ``module:Class``), else the
``preset``'s:

- ``default``: :class:`~gdpsr_agent.suffix.learner.SuffixLearner`, a suffix-tree predictive
  model planned by value iteration (better than the paper's learner at every budget on every
  world measured, see EXPERIMENTS.md, "A model-based learner");
- ``paper``: :class:`~gdpsr_agent.tpsr.learner.GoalDirectedLearner`, the paper's TPSR + FQI,
  with the paper's settings.

A learner's parameters come from its own table (:attr:`~gdpsr_agent.learner.Learner.parameters`),
by their agent names (``seed`` for ``random_state``, ``fqi_tol`` for ``tol``); a preset sets
the defaults of the parameters every learner has but tunes differently (:data:`PRESET_DEFAULTS`:
the learner's own defaults); a value given explicitly always wins.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from gdpsr_agent.learner import Learner
from gdpsr_agent.learners import learner_class, load_learner

__all__ = [
    "PRESETS",
    "PRESET_DEFAULTS",
    "PRESET_LEARNERS",
    "agent_names",
    "coerce",
    "learner_kwargs",
    "make_learner",
    "preset_of",
]

#: The values of the agent's ``preset`` parameter, and the learner kind of each.
PRESET_LEARNERS: dict[str, str] = {"default": "suffix", "paper": "tpsr"}
PRESETS = tuple(PRESET_LEARNERS)


def _preset_defaults(kind: str) -> dict[str, Any]:
    cls = learner_class(kind)
    return {"epsilon": cls.param("epsilon").default, "first_batch": int(cls.first_batch)}


#: Per preset, the defaults of the agent parameters that depend on it: its learner's epsilon
#: and first batch (the suffix learner's were chosen on generated maps, EXPERIMENTS.md; the
#: paper's are its Algorithm 1 and Figure 2 (a)).
PRESET_DEFAULTS: dict[str, dict[str, Any]] = {
    preset: _preset_defaults(kind) for preset, kind in PRESET_LEARNERS.items()
}


def coerce(value: str) -> Any:
    """A command line's ``NAME=VALUE`` value: an int, a float, true / false, else the string.

    The ``--set`` of ``scripts/experiment``, ``scripts/relearn`` and ``scripts/demo``.
    """
    for kind in (int, float):
        try:
            return kind(value)
        except ValueError:
            pass
    return {"true": True, "false": False}.get(value.lower(), value)


def agent_names(cls: type[Learner]) -> dict[str, str]:
    """The agent parameters that are arguments of ``cls``: agent name -> learner name."""
    return {p.agent_name: p.name for p in cls.parameters if p.agent_name is not None}


def learner_kwargs(cls: type[Learner], params: Mapping[str, Any]) -> dict[str, Any]:
    """The keyword arguments of ``cls`` among agent parameters ``params``.

    Parameters that configure no learner argument (``first_batch``, ``bag_path``...) are left
    out; those missing from ``params`` keep the learner's defaults.
    """
    names = agent_names(cls)
    return {names[name]: value for name, value in params.items() if name in names}


def preset_of(params: Mapping[str, Any], missing: str = "default") -> str:
    """The preset among ``params`` (``missing`` when absent); ``ValueError`` if unknown."""
    preset = params.get("preset", missing)
    if preset not in PRESETS:
        raise ValueError(f"preset must be one of {list(PRESETS)}, got {preset!r}")
    return str(preset)


def learner_of(params: Mapping[str, Any], missing: str = "default") -> type[Learner]:
    """The learner class that agent parameters ``params`` name (``learner``, else preset)."""
    name = params.get("learner") or PRESET_LEARNERS[preset_of(params, missing)]
    return load_learner(str(name))


def make_learner(
    params: Mapping[str, Any], n_actions: int, n_observations: int, missing: str = "default"
) -> Learner:
    """The learner that agent parameters ``params`` configure, for a world of these sizes.

    ``missing``: the preset assumed when ``params`` has none (``"paper"`` for parameters
    recorded before presets existed, which were all the paper's learner's).
    """
    cls = learner_of(params, missing)
    return cls(n_actions=int(n_actions), n_observations=int(n_observations),
               **learner_kwargs(cls, params))  # fmt: skip

"""The agent parameters that configure the learner: one table for every place that builds one.

The agent node (``agent_node``'s ROS parameters), the offline relearner (``scripts/relearn``,
which reads the parameters a bag recorded) and the experiment command line (``--set``) all turn
agent parameters into :class:`~gdpsr_agent.learner.GoalDirectedLearner` arguments through
:func:`learner_kwargs`.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

__all__ = ["LEARNER_PARAMS", "learner_kwargs"]

#: Agent parameters that are GoalDirectedLearner arguments (agent name -> learner name).
LEARNER_PARAMS = {
    "mode": "mode", "epsilon": "epsilon", "rank": "rank", "max_history": "max_history",
    "max_test": "max_test", "estimator": "estimator", "forgetting": "forgetting",
    "svd_update": "svd_update", "gamma": "gamma", "fqi_iterations": "fqi_iterations",
    "n_estimators": "n_estimators",
    "min_samples_split": "min_samples_split", "fqi_mode": "fqi_mode",
    "grow_iterations": "grow_iterations", "fqi_tol": "tol", "seed": "random_state",
}  # fmt: skip


def learner_kwargs(params: Mapping[str, Any]) -> dict[str, Any]:
    """The GoalDirectedLearner keyword arguments among agent parameters ``params``.

    Parameters that configure no learner argument (``first_batch``, ``bag_path``...) are left
    out; those missing from ``params`` keep the learner's defaults.
    """
    return {
        LEARNER_PARAMS[name]: value for name, value in params.items() if name in LEARNER_PARAMS
    }

"""The agent's parameter table, its defaults file and the learner stay in step (no ROS graph)."""

from __future__ import annotations

import inspect

import yaml
from rosutil import ROOT

from gdpsr_agent.learner import GoalDirectedLearner
from gdpsr_agent.ros.agent_node import PARAMS
from gdpsr_env.ros.lifecycle import LIFECYCLE_PARAMS


def test_defaults_file_lists_every_agent_parameter_with_its_default():
    config = yaml.safe_load((ROOT / "src/gdpsr_agent/config/gdpsr.yaml").read_text())
    defaults = config["/**/gdpsr_agent"]["ros__parameters"]
    # publish_markers is declared by the markers attachment (gdpsr_agent.ros.markers),
    # autostart by every managed node (gdpsr_env.ros.lifecycle).
    specs = (*PARAMS, *LIFECYCLE_PARAMS)
    assert defaults == {spec.name: spec.default for spec in specs} | {"publish_markers": False}


def test_learner_arguments_are_agent_parameters_with_the_learners_defaults():
    from gdpsr_agent.params import LEARNER_PARAMS, learner_kwargs

    specs = {spec.name: spec for spec in PARAMS}
    signature = inspect.signature(GoalDirectedLearner).parameters
    # Every learner argument but the world's sizes and the window (a preset option of the
    # non-stationary experiments) is a parameter of the agent node, with the same default.
    learner_args = set(signature) - {"n_actions", "n_observations", "fqi_window"}
    assert set(LEARNER_PARAMS.values()) == learner_args
    for agent_name, learner_name in LEARNER_PARAMS.items():
        if learner_name != "random_state":
            assert specs[agent_name].default == signature[learner_name].default, agent_name
    # The node builds its learner from its parameters through the same table.
    defaults = {spec.name: spec.default for spec in PARAMS}
    kwargs = learner_kwargs(defaults)
    assert set(kwargs) == learner_args and kwargs["tol"] == defaults["fqi_tol"]
    assert kwargs["random_state"] == defaults["seed"]

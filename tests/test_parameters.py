"""The agent's parameter table, its defaults file and the learner stay in step (no ROS graph)."""

from __future__ import annotations

import pytest
import yaml
from rosutil import ROOT

from gdpsr_agent.ros.agent_params import PARAMS, preset_params
from gdpsr_agent.suffix.learner import SuffixLearner
from gdpsr_agent.tpsr.learner import GoalDirectedLearner
from gdpsr_env.ros.lifecycle import LIFECYCLE_PARAMS


def test_defaults_file_lists_every_agent_parameter_with_its_default():
    from gdpsr_agent.params import PRESET_DEFAULTS

    config = yaml.safe_load((ROOT / "src/gdpsr_agent/config/gdpsr.yaml").read_text())
    defaults = config["/**/gdpsr_agent"]["ros__parameters"]
    # publish_markers is declared by the markers attachment (gdpsr_agent.ros.markers),
    # autostart by every managed node (gdpsr_env.ros.lifecycle); the preset (the launch
    # file's argument) and its defaults are left out, else the file would fix them for every
    # preset.
    by_preset = {"preset", *PRESET_DEFAULTS["default"]}
    assert set(PRESET_DEFAULTS["default"]) == set(PRESET_DEFAULTS["paper"])
    assert not by_preset & set(defaults)
    specs = (*PARAMS, *LIFECYCLE_PARAMS)
    expected = {spec.name: spec.default for spec in specs if spec.name not in by_preset}
    assert defaults == expected | {"publish_markers": False}


@pytest.mark.parametrize(
    ("preset", "learner", "ignored"),
    [
        ("paper", GoalDirectedLearner, {"fqi_window"}),
        ("default", SuffixLearner, {"horizon"}),
    ],
)
def test_learner_arguments_are_agent_parameters_with_the_presets_defaults(
    preset, learner, ignored
):
    from gdpsr_agent import params

    specs = {spec.name: spec for spec in preset_params(preset)}
    table = {p.name: p for p in learner.parameters}
    # Every learner argument but the world's sizes and those the world decides (the paper's
    # learner's window, a preset option of the non-stationary experiments; the suffix
    # learner's horizon, the longest episode seen) is a parameter of the agent node, with the
    # same default under the learner's preset.
    learner_args = set(table) - {"n_actions", "n_observations"} - ignored
    names = params.agent_names(learner)
    assert set(names.values()) == learner_args
    for agent_name, learner_name in names.items():
        if learner_name != "random_state":
            assert specs[agent_name].default == table[learner_name].default, agent_name
    # The node builds its learner from its parameters through the same table.
    defaults = {spec.name: spec.default for spec in specs.values()}
    made = params.make_learner(defaults, 4, 16)
    assert isinstance(made, learner)
    assert made.get_params() | {"random_state": 0} == {
        **{k: v.default for k, v in table.items()},
        "n_actions": 4,
        "n_observations": 16,
        "random_state": 0,
    }


def test_bags_from_before_presets_relearn_with_the_papers_learner():
    from gdpsr_agent.lab.relearn import bag_params

    assert bag_params({"params": {"rank": 3}}, [])["preset"] == "paper"
    assert bag_params({"params": {"preset": "default"}}, [])["preset"] == "default"
    assert bag_params({"params": {}}, ["preset=default", "max_depth=4"])["max_depth"] == 4
    # another learner than the recorded one, with its own parameters
    other = bag_params({"params": {"preset": "default"}}, ["learner=psr", "psr_rank=20"])
    assert other["learner"] == "psr" and other["psr_rank"] == 20
    with pytest.raises(SystemExit, match="not NAME=VALUE"):
        bag_params({"params": {}}, ["bag_path=x"])

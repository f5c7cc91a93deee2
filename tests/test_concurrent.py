"""Service and parameter calls at a high rate while the agent learns (issue 30): each one is
served or refused with a reason, none is half applied, and learning goes on."""

from __future__ import annotations

import pytest
from rosutil import FAST_AGENT as FAST
from rosutil import RosClient, set_parameters, statuses, wait_for

pytestmark = [pytest.mark.ros, pytest.mark.slow]

ROUNDS = 25


def latest(box, predicate, timeout, what):
    return wait_for(lambda: next((m for m in reversed(box) if predicate(m)), None), timeout, what)


def test_service_and_parameter_calls_during_learning(nodes, ros_context, tmp_path):
    from rcl_interfaces.srv import SetParametersAtomically
    from rclpy.parameter import Parameter

    from gdpsr_env.ros import interface as itf
    from gdpsr_msgs.msg import EnvStatus
    from gdpsr_msgs.srv import DescribeEnv, LoadModel, Reset

    run = tmp_path / "run"
    client = RosClient(ros_context)
    box = statuses(client)
    env_box = client.collect(EnvStatus, itf.ENV_STATUS_TOPIC, itf.LATCHED_QOS)
    env = nodes.start("gdpsr_env", "env_node", "--ros-args", "-p", "seed:=5")
    agent = nodes.start(
        "gdpsr_agent", "agent_node", "--ros-args", *FAST, "-p", "max_trajectories:=0",
        "-p", f"checkpoint_dir:={run}", "-p", "bag_path:='off'",
    )  # fmt: skip
    try:
        first = latest(
            box, lambda s: s.iteration >= 1, 90, f"a first iteration\n{nodes.log_of(agent)}"
        )
        wait_for(lambda: (run / "checkpoint.json").is_file(), 30, "the first checkpoint")
        refused_resets = loads = 0
        for i in range(ROUNDS):
            # env/reset from a client that is not the agent the env serves: refused, with why.
            r = client.call(Reset, itf.RESET_SERVICE, Reset.Request())
            assert not r.success and "serves agent" in r.message, r.message
            refused_resets += 1
            # Env settings: a valid goal change is served; a wall, a world of another size
            # (atomically with other settings) are refused with a reason, nothing applied.
            [ok] = set_parameters(client, "gdpsr_env", goal=[1, 3] if i % 2 else [-1, -1])
            assert ok.successful, ok.reason
            [bad] = set_parameters(client, "gdpsr_env", goal=[0, 0])
            assert not bad.successful and bad.reason
            request = SetParametersAtomically.Request(parameters=[
                Parameter("world", value="tiger").to_parameter_msg(),
                Parameter("goal", value=[-1, -1]).to_parameter_msg(),
                Parameter("max_steps", value=3).to_parameter_msg(),
            ])  # fmt: skip
            bad = client.call(
                SetParametersAtomically, "gdpsr_env/set_parameters_atomically", request
            ).result
            assert not bad.successful and "observations" in bad.reason
            # Agent parameters and checkpoints.
            [ok] = set_parameters(client, "gdpsr_agent", epsilon=0.1 + 0.01 * i)
            assert ok.successful, ok.reason
            [bad] = set_parameters(client, "gdpsr_agent", epsilon=1.5)
            assert not bad.successful and "epsilon" in bad.reason
            r = client.call(LoadModel, itf.LOAD_SERVICE, LoadModel.Request(path=str(run / "x")))
            assert not r.success and r.message.startswith("load refused"), r.message
            if i % 8 == 0:  # a real load: served whole (the checkpoint's trajectories)
                r = client.call(
                    LoadModel, itf.LOAD_SERVICE, LoadModel.Request(path=str(run / "checkpoint")),
                    timeout=60,
                )  # fmt: skip
                assert r.success and r.iteration >= 1 and r.n_trajectories >= 20, r.message
                loads += 1
        d = client.call(DescribeEnv, itf.DESCRIBE_SERVICE, DescribeEnv.Request())
        assert (d.world, d.n_actions, d.n_observations, d.max_steps) == ("gw25", 4, 16, 11)
        # Learning went on throughout; a budget set now is reached exactly. The latest status
        # can be a learning cycle or half a second old (tens of trajectories): the budget
        # leaves room for that.
        n = box[-1].n_trajectories
        [ok] = set_parameters(client, "gdpsr_agent", max_trajectories=n + 300)
        assert ok.successful, ok.reason
        done = latest(box, lambda s: s.done, 180, f"the budget\n{nodes.log_of(agent)}")
        # A load abandons the episode in progress (counted as dropped), nothing else does.
        assert done.n_trajectories == n + 300 and done.n_dropped_episodes <= loads
        assert done.iteration > first.iteration
        assert done.epsilon == pytest.approx(0.1 + 0.01 * (ROUNDS - 1))
        e = latest(
            env_box,
            lambda e: (
                dict(zip(e.rejected_kinds, e.rejected_counts, strict=True)).get("foreign_agent", 0)
                >= refused_resets
            ),
            30,
            "the refused resets counted",
        )
        assert e.world == "gw25" and loads >= 3
        assert agent.poll() is None and env.poll() is None
        assert "learning failed" not in nodes.log_of(agent)
    finally:
        client.close()
    assert nodes.stop(agent) == 0 and nodes.stop(env) == 0

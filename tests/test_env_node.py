"""The env node over DDS on loopback: episodes, one observation per action, goal changes,
rejections of malformed actions."""

from __future__ import annotations

import time

import pytest
from rosutil import EnvDriver, RosClient, set_parameters

pytestmark = pytest.mark.ros

N, E, S, W = range(4)
TO_MAP_GOAL = [N, N, E, E, E, E, N]  # gw25: S (5,1) -> G (2,5), deterministic moves
TO_NEW_GOAL = [N, N, E, E, N, N]  # gw25: S (5,1) -> (1,3)


def run_episode(env: EnvDriver, episode: int, actions, first_step: int = 1):
    return [env.step(episode, first_step + i, a) for i, a in enumerate(actions)]


def test_env_node_serves_episodes_goal_changes_and_rejections(nodes, ros_context):
    from gdpsr_msgs.srv import DescribeEnv, Reset

    proc = nodes.start(
        "gdpsr_env", "env_node", "--ros-args", "-p", "success_prob:=1.0", "-p", "seed:=3"
    )
    client = RosClient(ros_context)
    try:
        d = client.call(DescribeEnv, "env/describe", DescribeEnv.Request())
        assert (d.world, d.n_actions, d.n_observations, d.max_steps) == ("gw25", 4, 16, 11)
        assert list(d.action_names) == ["N", "E", "S", "W"] and len(d.observation_names) == 16
        assert (d.episode_id, d.next_step) == (1, 1)
        env = EnvDriver(client)

        # Episode 1: exactly one observation per action; the goal ends it with reward 1.
        obs = run_episode(env, 1, TO_MAP_GOAL)
        assert [o.step for o in obs] == list(range(1, 8))
        assert [o.action for o in obs] == TO_MAP_GOAL
        assert all(o.episode_id == 1 for o in obs)
        assert [o.reward for o in obs] == [0.0] * 6 + [1.0]
        assert obs[-1].terminal and not any(o.terminal for o in obs[:-1])
        time.sleep(0.5)
        assert len(env.observations) == 7, "an action was answered more than once"

        # Episode 2: the goal changes mid-episode; the change applies from episode 3.
        run_episode(env, 2, TO_MAP_GOAL[:2])
        [ok] = set_parameters(client, "gdpsr_env", goal=[1, 3])
        assert ok.successful, ok.reason
        rest = run_episode(env, 2, TO_MAP_GOAL[2:], first_step=3)
        assert rest[-1].terminal and rest[-1].reward == 1.0
        st = env.status(lambda s: s.episode_id == 3)
        assert (st.goal_row, st.goal_col) == (1, 3) and st.episodes_succeeded == 2
        # Episode 3: the old goal is an ordinary cell now; the new one ends the episode.
        obs = run_episode(env, 3, TO_MAP_GOAL)
        assert not any(o.terminal for o in obs) and sum(o.reward for o in obs) == 0.0
        d = client.call(DescribeEnv, "env/describe", DescribeEnv.Request())
        assert (d.episode_id, d.next_step) == (3, 8)
        r = client.call(Reset, "env/reset", Reset.Request())
        assert r.success and r.episode_id == 4
        obs = run_episode(env, 4, TO_NEW_GOAL)
        assert obs[-1].terminal and obs[-1].reward == 1.0 and obs[-1].step == 6

        # Malformed and out-of-turn actions: rejected, counted, nothing answered.
        before = len(env.observations)
        env.send(5, 1, 7)  # index out of range
        env.send(99, 1, N)  # unknown episode
        env.send(5, 4, N)  # wrong step
        env.send(4, 1, N)  # finished episode
        env.pub.publish(b"\x00\x01\x00\x00" + bytes(9))  # not an Action (CDR cut short)
        st = env.status(lambda s: sum(s.rejected_counts) >= 5)
        counts = dict(zip(st.rejected_kinds, st.rejected_counts, strict=True))
        assert counts == {"malformed": 1, "out_of_range": 1, "unknown_episode": 2, "wrong_step": 1}
        assert len(env.observations) == before
        # ...and the node keeps serving valid traffic.
        assert env.step(5, 1, N).episode_id == 5

        # Bad parameter values are refused with a reason; the node keeps running.
        bad = set_parameters(client, "gdpsr_env", success_prob=1.5)
        assert not bad[0].successful and "success_prob" in bad[0].reason
        bad = set_parameters(client, "gdpsr_env", goal=[0, 0])  # a wall
        assert not bad[0].successful and bad[0].reason
        bad = set_parameters(client, "gdpsr_env", seed=5)
        assert not bad[0].successful
        assert env.step(5, 2, N).step == 2
        # A world of another size (tiger: 3 actions, 2 observations) is refused whole: no
        # setting of it applies (it used to overwrite the settings, then fail).
        from rcl_interfaces.srv import SetParametersAtomically
        from rclpy.parameter import Parameter

        values = {"world": "tiger", "goal": [-1, -1], "max_steps": 5}
        request = SetParametersAtomically.Request(
            parameters=[Parameter(k, value=v).to_parameter_msg() for k, v in values.items()]
        )
        bad = client.call(
            SetParametersAtomically, "gdpsr_env/set_parameters_atomically", request
        ).result
        assert not bad.successful and "3 actions and 2 observations" in bad.reason
        d = client.call(DescribeEnv, "env/describe", DescribeEnv.Request())
        assert (d.world, d.n_actions, d.n_observations, d.max_steps) == ("gw25", 4, 16, 11)
        # episode 5's step 2: an older status of another episode at step 2 must not match
        st = env.status(lambda s: s.episode_id == 5 and s.step == 2)
        assert (st.world, st.goal_row, st.goal_col) == ("gw25", 1, 3)
        assert env.step(5, 3, N).step == 3
    finally:
        client.close()
    assert proc.poll() is None, nodes.log_of(proc)
    assert nodes.stop(proc) == 0


def test_env_node_serves_a_pomdp_file_world(nodes, ros_context):
    from gdpsr_msgs.srv import DescribeEnv

    proc = nodes.start(
        "gdpsr_env", "env_node", "--ros-args", "-p", "world:=tiger", "-p", "max_steps:=3"
    )
    client = RosClient(ros_context)
    try:
        d = client.call(DescribeEnv, "env/describe", DescribeEnv.Request())
        assert (d.n_actions, d.n_observations, d.max_steps) == (3, 2, 3)
        assert list(d.action_names) == ["listen", "open-left", "open-right"]
        env = EnvDriver(client)
        obs = run_episode(env, 1, [0, 0, 0])
        assert [o.reward for o in obs] == [-1.0] * 3
        assert obs[-1].truncated and not obs[-1].terminal
        assert env.step(2, 1, 0).episode_id == 2
    finally:
        client.close()
    assert nodes.stop(proc) == 0


def test_env_node_refuses_a_bad_world_at_start(nodes):
    proc = nodes.start("gdpsr_env", "env_node", "--ros-args", "-p", "world:=/no/such.map")
    assert proc.wait(30) == 2
    assert "no/such.map" in nodes.log_of(proc)

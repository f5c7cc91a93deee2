"""Sim time: the env as the clock source, nodes on use_sim_time, waits that say why."""

from __future__ import annotations

import time

import pytest
from rosutil import FAST_AGENT, RosClient, statuses, wait_for

pytestmark = [pytest.mark.ros, pytest.mark.slow]

#: Simulated seconds per env step in these tests.
STEP = 0.25


def test_sim_clock_advances_a_fixed_step_per_action():
    from gdpsr_env.ros.clock import SimClock

    c = SimClock(STEP)
    first = c.now_ns
    assert first > 0  # ROS time 0 reads "no time yet" to a sim-time node
    assert [c.advance() - first for _ in range(3)] == [k * int(STEP * 1e9) for k in (1, 2, 3)]
    assert c.message().clock.sec * 10**9 + c.message().clock.nanosec == c.now_ns
    with pytest.raises(ValueError):
        SimClock(0.0)


def test_waits_are_logged_after_a_while_and_when_over():
    from gdpsr_env.ros.clock import Waits

    now = [0.0]
    lines: list[tuple[str, str]] = []
    w = Waits(lambda level, text: lines.append((level, text)), after=3, period=10,
              clock=lambda: now[0])  # fmt: skip
    w.waiting("env", "for env/describe")
    now[0] = 2.0
    w.waiting("env", "for env/describe")
    assert lines == []  # a short wait is not worth a line
    now[0] = 3.5
    w.waiting("env", "for env/describe")
    now[0] = 5.0
    w.waiting("env", "for env/describe")
    assert len(lines) == 1 and "for env/describe" in lines[0][1]
    now[0] = 14.0
    w.waiting("env", "for env/describe", "info")
    assert len(lines) == 2 and lines[1][0] == "info"
    now[0] = 15.0
    w.waiting("env", "for an answer of env/describe")  # the same wait, another reason
    assert len(lines) == 2 and w.active() == {"env": "for an answer of env/describe"}
    now[0] = 24.5
    w.waiting("env", "for an answer of env/describe")
    assert len(lines) == 3 and "24 s: for an answer" in lines[-1][1]
    w.done("env")
    assert "no longer waiting" in lines[-1][1] and w.active() == {}
    w.waiting("policy", "for a policy")
    w.done("policy")  # never logged: its end is not either
    assert len(lines) == 4


def test_env_and_agent_on_sim_time_learn_to_the_budget(nodes, ros_context):
    from rosgraph_msgs.msg import Clock

    from gdpsr_env.ros.clock import CLOCK_TOPIC
    from gdpsr_env.ros.interface import LATCHED_QOS
    from gdpsr_msgs.msg import EnvStatus

    client = RosClient(ros_context)
    try:
        box = statuses(client)
        clocks = client.collect(Clock, CLOCK_TOPIC, 10)
        env_box = client.collect(EnvStatus, "env/status", LATCHED_QOS)
        env = nodes.start(
            "gdpsr_env", "env_node", "--ros-args", "-p", "seed:=5", "-p", "use_sim_time:=true",
            "-p", "publish_clock:=true", "-p", f"clock_step:={STEP}",
        )  # fmt: skip
        # the idle env publishes /clock once a second: once one has arrived, this client hears
        # every /clock of the run (a late match would miss a run that ends within a second)
        wait_for(lambda: clocks, 60, f"a first /clock\n{nodes.log_of(env)}")
        agent = nodes.start(
            "gdpsr_agent", "agent_node", "--ros-args", *FAST_AGENT, "-p", "use_sim_time:=true",
            "-p", "max_trajectories:=30",
        )  # fmt: skip
        done = wait_for(
            lambda: next((s for s in reversed(box) if s.done), None), 180,
            f"the budget on sim time\n{nodes.log_of(agent)}\n{nodes.log_of(env)}",
        )  # fmt: skip
        assert done.n_trajectories == 30 and done.iteration >= 2
        # /clock moved by whole steps, and the nodes' stamps are simulated time: within what
        # /clock said, far below the wall clock.
        step_ns = int(STEP * 1e9)

        def ns(t) -> int:
            return t.sec * 10**9 + t.nanosec

        stamp = ns(done.header.stamp)
        wait_for(lambda: clocks and ns(clocks[-1].clock) >= stamp, 30, "/clock past the stamp")
        seen = [ns(c.clock) for c in clocks]
        assert all(t % step_ns == 0 for t in seen)
        assert seen == sorted(seen) and seen[-1] > seen[0]
        assert 0 < stamp < time.time_ns() // 1000
        status = wait_for(
            lambda: next((s for s in reversed(env_box) if s.actions_executed > 0), None),
            30, "an env status",
        )  # fmt: skip
        assert ns(status.header.stamp) % step_ns == 0
        assert 0 < ns(status.header.stamp) <= (status.actions_executed + 1) * step_ns
    finally:
        client.close()
    assert nodes.stop(agent) == 0 and nodes.stop(env) == 0


def test_agent_on_sim_time_alone_says_what_it_waits_for(nodes):
    agent = nodes.start(
        "gdpsr_agent", "agent_node", "--ros-args", "-p", "use_sim_time:=true",
        "-r", "__ns:=/lonely",
    )  # fmt: skip
    log = wait_for(
        lambda: (lambda t: t if "/clock" in t and "/lonely/env/describe" in t
                 and "waiting" in t else None)(nodes.log_of(agent)),
        60, "the waits in the log",
    )  # fmt: skip
    assert "is the env node running?" in log
    assert nodes.stop(agent) == 0

"""/diagnostics: one DiagnosticStatus per node at 1 Hz; a bad input raises WARN, a dead recorder
ERROR."""

from __future__ import annotations

import shutil
import statistics

import pytest

pytest.importorskip("diagnostic_msgs")

from rosutil import EnvDriver, RosClient, wait_for  # noqa: E402

from gdpsr_env.ros import diagnostics as diag  # noqa: E402


class FakeClock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def test_rate_and_recent_count_follow_a_counter():
    clock = FakeClock()
    rate, recent = diag.Rate(clock), diag.RecentCount(window=5.0, clock=clock)
    assert rate.update(0) == 0.0 and recent.update(0) == 0
    clock.t += 2.0
    assert rate.update(10) == pytest.approx(5.0)
    assert recent.update(3) == 3
    clock.t += 4.0
    assert recent.update(3) == 3  # still inside the window
    clock.t += 2.0
    assert recent.update(3) == 0  # the window moved past it
    assert rate.update(10) == 0.0


def test_the_report_keeps_the_worst_level():
    r = diag.Report()
    assert (r.level, r.message) == (diag.OK, "ok")
    r.raise_to(diag.ERROR, "broken")
    r.raise_to(diag.WARN, "odd")
    assert r.level == diag.ERROR and r.message == "broken; odd"


def statuses_of(arrays, node: str) -> list:
    return [s for a in list(arrays) for s in a.status if s.name.startswith(f"{node}:")]


@pytest.mark.ros
def test_env_diagnostics_ok_then_warn_on_a_bad_action_then_ok(nodes, ros_context):
    from diagnostic_msgs.msg import DiagnosticArray

    nodes.start("gdpsr_env", "env_node", "--ros-args", "-p", "seed:=3")
    client = RosClient(ros_context)
    try:
        arrays = client.collect(DiagnosticArray, diag.DIAGNOSTICS_TOPIC, diag.DIAGNOSTICS_QOS)
        env = EnvDriver(client)
        first = wait_for(lambda: statuses_of(arrays, "gdpsr_env"), 30, "env diagnostics")[0]
        assert first.level == diag.OK, first.message
        assert first.hardware_id == "/gdpsr_env"
        keys = {kv.key for kv in first.values}
        assert {"step_rate_hz", "actions_executed", "rejected_actions"} <= keys
        env.step(1, 1, 0)
        before = len(statuses_of(arrays, "gdpsr_env"))
        env.send(1, 2, 7)  # no such action: rejected
        warn = wait_for(
            lambda: next(
                (s for s in statuses_of(arrays, "gdpsr_env")[before:] if s.level == diag.WARN),
                None,
            ),  # fmt: skip
            30,
            "a WARN after the bad action",
        )
        assert "rejected" in warn.message
        values = {kv.key: kv.value for kv in warn.values}
        assert values["rejected_recent"] == "1" and values["actions_executed"] == "1"
        # the warning clears once the window has passed with no more bad input
        n = len(statuses_of(arrays, "gdpsr_env"))
        wait_for(
            lambda: any(s.level == diag.OK for s in statuses_of(arrays, "gdpsr_env")[n:]),
            diag.WARN_WINDOW + 30,
            "OK again",
        )
    finally:
        client.close()


@pytest.mark.ros
def test_agent_diagnostics_at_1_hz_and_error_when_the_recorder_dies(nodes, ros_context, tmp_path):
    from diagnostic_msgs.msg import DiagnosticArray

    nodes.start("gdpsr_env", "env_node", "--ros-args", "-p", "seed:=5")
    client = RosClient(ros_context)
    try:
        arrays = client.collect(DiagnosticArray, diag.DIAGNOSTICS_TOPIC, diag.DIAGNOSTICS_QOS)
        run = tmp_path / "run"
        # No learning in this test: a first batch it never reaches, episodes until stopped.
        agent = nodes.start(
            "gdpsr_agent", "agent_node", "--ros-args", "-p", f"checkpoint_dir:={run}",
            "-p", "first_batch:=1000000", "-p", "eval_every:=0",
        )  # fmt: skip

        def recording():
            for s in statuses_of(arrays, "gdpsr_agent"):
                values = {kv.key: kv.value for kv in s.values}
                if values.get("recorder", "").startswith("recording") and int(
                    values["trajectories"]
                ):
                    return s
            return None

        ok = wait_for(recording, 90, f"the agent recording\n{nodes.log_of(agent)}")
        assert ok.level == diag.OK, ok.message
        wait_for(lambda: len(statuses_of(arrays, "gdpsr_agent")) >= 4, 30, "4 agent reports")
        stamps = [
            a.header.stamp.sec + a.header.stamp.nanosec * 1e-9
            for a in list(arrays)
            if any(st.name.startswith("gdpsr_agent:") for st in a.status)
        ]
        gap = statistics.median(b - a for a, b in zip(stamps, stamps[1:], strict=False))
        assert 0.5 <= gap <= 2.0, stamps  # about once a second
        shutil.rmtree(run / "bag")  # the recording can no longer be committed
        error = wait_for(
            lambda: next(
                (s for s in statuses_of(arrays, "gdpsr_agent") if s.level == diag.ERROR), None
            ),
            60,
            f"an ERROR once the bag is gone\n{nodes.log_of(agent)}",
        )
        assert "recording failed" in error.message
        assert agent.poll() is None  # the agent goes on acting, unrecorded
        assert any(s.level == diag.OK for s in statuses_of(arrays, "gdpsr_env"))
    finally:
        client.close()

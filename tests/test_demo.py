"""The README's first command, at a tiny budget: nodes learn, the runner evaluates, files land."""

from __future__ import annotations

import json
import subprocess

import pytest
from rosutil import ROOT

from gdpsr_env.oracle import random_value
from gdpsr_env.worlds import load_world

pytestmark = [pytest.mark.ros, pytest.mark.slow]


def test_demo_runs_end_to_end(tmp_path):
    out = tmp_path / "run"
    r = subprocess.run(
        [
            str(ROOT / "scripts" / "demo"),
            "--budget",
            "40",
            "--eval-every",
            "20",
            "--eval-episodes",
            "10",
            "--fqi-iterations",
            "5",
            "--seed",
            "3",
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    assert "iteration" in r.stdout and "learned policy (runner)" in r.stdout
    assert "POMDP optimum (exact)" in r.stdout
    summary = json.loads((out / "summary.json").read_text())
    assert summary["world"] == "gw25" and summary["budget"] == 40
    assert summary["preset"] == "default" and "suffix model" in r.stdout
    assert summary["final"]["episodes"] == 10
    assert 0.0 <= summary["final"]["success"] <= 1.0
    assert summary["oracle"]["pomdp"] <= summary["oracle"]["mdp"]
    # The random baseline is the exact value, not a sample of it.
    assert summary["oracle"]["random"] == random_value(load_world("gw25"))
    assert "uniform random (exact)" in r.stdout
    assert [c["trajectories"] for c in summary["curve"]] == sorted(
        c["trajectories"] for c in summary["curve"]
    )
    png = (out / "learning_curve.png").read_bytes()
    assert png.startswith(b"\x89PNG") and len(png) > 10_000
    assert (out / "checkpoint.npz").is_file() and (out / "checkpoint.json").is_file()
    for node in ("env", "agent", "runner"):
        assert (out / f"{node}.log").stat().st_size > 0


def test_progress_lines_show_the_return_where_the_world_is_judged_by_it():
    import time
    from types import SimpleNamespace

    from gdpsr_agent.tools.demo import judged_by_return, progress_line

    assert judged_by_return("tiger") and judged_by_return("network")
    assert not judged_by_return("gw25")  # a goal world: success is its measure
    status = SimpleNamespace(
        iteration=3, n_trajectories=300, eval_episodes=100, last_success=0.0,
        last_success_trajectories=300, last_return=92.794, relearn_seconds=0.1,
        replan_seconds=0.2,
    )  # fmt: skip
    t0 = time.monotonic()
    line = progress_line(t0, status, 600, by_return=True)
    assert "| success 0.00, return 92.79 (at 300) |" in line, line
    # Goal worlds keep their line as it was.
    plain = progress_line(t0, status, 600)
    assert "| success 0.00 (at 300) |" in plain and "return" not in plain, plain
    status.eval_episodes = 0  # not evaluated yet
    assert "| success  -  , return  -   |" in progress_line(t0, status, 600, by_return=True)
    assert "| success  -   |" in progress_line(t0, status, 600)


def test_the_demo_runs_another_learner_than_the_presets(tmp_path, capsys):
    import yaml

    from gdpsr_agent.ros.launch import write_params
    from gdpsr_agent.tools.demo import parse_args, run_params

    args = parse_args(["--learner", "psr"])
    assert args.learner_label == "spectral PSR + point-based value iteration"
    write_params(tmp_path / "p.yaml", run_params(args, tmp_path))
    agent = yaml.safe_load((tmp_path / "p.yaml").read_text())["/**/gdpsr_agent"]
    assert agent["ros__parameters"]["learner"] == "psr"
    write_params(tmp_path / "q.yaml", run_params(parse_args([]), tmp_path))
    assert "learner" not in (tmp_path / "q.yaml").read_text()  # the preset's learner
    with pytest.raises(SystemExit) as info:
        parse_args(["--learner", "nope"])
    assert info.value.code == 2 and "unknown learner kind 'nope'" in capsys.readouterr().err

    # the learner's own parameters, as the agent's -p NAME:=VALUE
    args = parse_args(["--learner", "psr", "--set", "psr_explore=novelty", "--set", "psr_rank=20"])
    write_params(tmp_path / "s.yaml", run_params(args, tmp_path))
    agent = yaml.safe_load((tmp_path / "s.yaml").read_text())["/**/gdpsr_agent"]
    assert agent["ros__parameters"]["psr_explore"] == "novelty"
    assert agent["ros__parameters"]["psr_rank"] == 20
    for bad, why in (
        ("psr_explore=sideways", "must be one of"),
        ("psr_rank", "not NAME=VALUE"),
        ("max_depth=4", "not NAME=VALUE"),
        ("epsilon=0.3", "not NAME=VALUE"),
    ):
        with pytest.raises(SystemExit) as info:
            parse_args(["--learner", "psr", "--set", bad])
        assert info.value.code == 2 and why in capsys.readouterr().err
    # the preset's learner takes its own: the suffix learner's depth
    assert parse_args(["--set", "max_depth=4"]).agent_params == {"max_depth": 4}

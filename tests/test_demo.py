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

"""scripts/bench: every section runs at small scale and lands in its markdown report."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
from rosutil import ROOT


def test_bench_runs_the_in_process_sections_and_writes_their_report(tmp_path):
    out = tmp_path / "BENCH.md"
    r = subprocess.run(
        [
            sys.executable, str(ROOT / "scripts" / "lib" / "bench.py"),
            "--only", "split", "fqi", "brand", "memory", "memory_oneshot",
            "--fqi-trajectories", "110", "--fqi-repeats", "2", "--fqi-episodes", "20",
            "--split-budget", "120", "--brand-trajectories", "150", "--brand-extra", "10",
            "--brand-refine", "3",
            "--memory-sizes", "110", "--memory-oneshot-sizes", "110",
            "--out", str(out), "--out-dir", str(tmp_path / "runs"),
        ],
        capture_output=True, text=True, timeout=300, stdin=subprocess.DEVNULL,
    )  # fmt: skip
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-4000:]
    res = json.loads((tmp_path / "runs" / "bench.json").read_text())
    assert {"split", "fqi", "brand", "memory", "memory_oneshot"} <= set(res)
    fqi = res["fqi"]
    assert fqi["ratio"] == fqi["refit"]["seconds"] / fqi["frozen"]["seconds"]
    assert all(0.0 <= fqi[k]["success"] <= 1.0 for k in ("frozen", "refit", "frozen_grow5"))
    assert 0.0 < res["load"]["probe_start"] and 0.0 < res["load"]["probe_end"]
    brand = res["brand"]
    assert brand["trajectories"] == 150
    # Wedin's theorem: the sine of the measured angle never exceeds the bound reported with it.
    assert 0.0 < brand["gap"] and np.sin(brand["angle"]) <= brand["wedin_bound"]
    assert brand["singular_values"][0] == 1.0
    # Subspace iterations against P_TH after each update remove most of the truncation error.
    (refined,) = brand["refined"]
    assert refined["iterations"] == 3 and refined["angle"] < brand["angle"] / 10
    text = out.read_text()
    assert "Brand update" in text and "Wedin's theorem" in text
    assert [row["trajectories"] for row in res["memory_oneshot"]["rows"]] == [110]

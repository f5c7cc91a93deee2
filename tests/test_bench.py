"""scripts/bench: every section runs at small scale and lands in its markdown report."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

pytestmark = pytest.mark.slow  # each test starts the benchmark program


def test_bench_runs_the_in_process_sections_and_writes_their_report(tmp_path):
    out = tmp_path / "BENCH.md"
    r = subprocess.run(
        [
            sys.executable, "-m", "gdpsr_agent.lab.bench",
            "--only", "split", "fqi", "brand", "memory", "memory_oneshot",
            "--fqi-trajectories", "110", "--fqi-repeats", "2", "--fqi-episodes", "20",
            "--split-budget", "120", "--brand-trajectories", "150", "--brand-extra", "10",
            "--brand-refine", "3", "--brand-warm", "1", "3", "--brand-scale", "160",
            "--brand-learned", "1",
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
    # MushroomRL's refit loop grows our refit's trees: the same Q on every state and successor,
    # so the same success, in the same number of iterations.
    assert fqi["mushroom_identical"] is True
    assert fqi["mushroom"]["success"] == fqi["refit"]["success"]
    assert fqi["mushroom"]["iterations"] == fqi["refit"]["iterations"]
    assert fqi["ratio_mushroom"] == fqi["mushroom"]["seconds"] / fqi["frozen"]["seconds"]
    assert 0.0 < res["load"]["probe_start"] and 0.0 < res["load"]["probe_end"]
    brand = res["brand"]
    assert brand["trajectories"] == 150
    # The ratio is against the fastest recompute: svds of the working rank's triplets, of the
    # model's rank-3 ones alone, or a dense SVD.
    recomputes = [brand["svds_seconds"], brand["svds_model_seconds"], brand["dense_seconds"]]
    assert brand["recompute_seconds"] == min(t for t in recomputes if t is not None)
    assert brand["ratio"] == brand["recompute_seconds"] / brand["brand_seconds"]
    # The same update at more data: a larger P_TH, its own fastest recompute.
    (more,) = brand["scale"]
    assert more["trajectories"] == 160 and more["nnz"] > brand["nnz"]
    assert more["shape"][0] >= brand["shape"][0] and more["shape"][1] >= brand["shape"][1]
    fastest = min(more["svds_seconds"], more["svds_model_seconds"])
    assert more["ratio"] == fastest / more["brand_seconds"] and 0.0 < more["angle"] < 0.5
    # Wedin's theorem: the sine of the measured angle never exceeds the bound reported with it.
    assert 0.0 < brand["gap"] and np.sin(brand["angle"]) <= brand["wedin_bound"]
    assert brand["singular_values"][0] == 1.0
    # Subspace iterations against P_TH after each update remove most of the truncation error.
    (learned,) = brand["learned"]  # one goal-directed run of 150 trajectories, seed 0
    assert learned["seed"] == 0 and 0.0 <= learned["angle"] < 0.5
    assert learned["singular_values"][0] == 1.0 and learned["shape"][0] > 0
    (refined,) = brand["refined"]
    assert refined["iterations"] == 3 and refined["angle"] < brand["angle"] / 10
    # So do they from the previous batch's factors alone, the more of them the closer.
    one, three = brand["warm"]
    assert (one["iterations"], three["iterations"]) == (1, 3)
    assert three["angle"] < one["angle"] / 10 and three["angle"] < brand["angle"] / 10
    text = out.read_text()
    assert "Brand update" in text and "Wedin's theorem" in text
    assert "| refit as MushroomRL does |" in text and "Q-values on every state" in text
    assert "| subspace iterations from the previous factors, no Brand |" in text
    assert "| 160 | " in text and "| 150 | " in text  # the scaling table, this run's row first
    assert "at the end of 1 goal-directed learning run (" in text and "seed 0)" in text
    assert "svd_update=recompute" in text
    assert [row["trajectories"] for row in res["memory_oneshot"]["rows"]] == [110]


def test_fig2_reports_a_whole_measured_figure(tmp_path):
    # Two experiment folders (all GW-25 curves, all GW-47 curves) at 100 runs: their wall
    # times add up to the figure's, reported as measured rather than extrapolated.
    runs = tmp_path / "runs"
    curves = [("adaptive", 0.2), ("adaptive", 0.5), ("regular", None)]
    for world, wall, per_run in (("gw25", 2400.0, 16.0), ("gw47", 900.0, 6.0)):
        folder = runs / f"fig2-{world}"
        folder.mkdir(parents=True)
        summary = {
            "world": world,
            "oracle": {"mdp": 0.9, "pomdp": 0.8},
            "curves": [
                {
                    "mode": m,
                    "epsilon": e,
                    "trajectories": [600],
                    "mean": [0.5],
                    "std": [0.1],
                    "runs": 100,
                    "seconds_per_run": per_run,
                }  # fmt: skip
                for m, e in curves
            ],
        }
        (folder / "summary.json").write_text(json.dumps(summary))
        (folder / "spec.json").write_text(json.dumps({"world": world, "seconds": wall}))
    out = tmp_path / "BENCH.md"
    r = subprocess.run(
        [
            sys.executable, "-m", "gdpsr_agent.lab.bench", "--only", "fig2",
            "--fig2-from", str(runs), "--fig2-full", str(runs / "fig2-gw25"),
            str(runs / "fig2-gw47"), "--out", str(out), "--out-dir", str(tmp_path / "b"),
        ],
        capture_output=True, text=True, timeout=120, stdin=subprocess.DEVNULL,
    )  # fmt: skip
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-4000:]
    full = json.loads((tmp_path / "b" / "bench.json").read_text())["fig2"]["full"]
    assert full["runs"] == [100] and np.isclose(full["hours"], 3300.0 / 3600)
    row = next(line for line in out.read_text().splitlines() if "Figure 2 at 100 runs" in line)
    assert "0.92 h (measured" in row and row.endswith("| yes |")


@pytest.mark.ros
def test_bench_times_the_ros_run_and_its_replay_on_the_same_trajectories(tmp_path):
    # Two runs through the nodes of one seed learn the same trajectories (lockstep learning,
    # seeded nodes), so the fastest of each side is a ratio on the same data.
    out = tmp_path / "BENCH.md"
    r = subprocess.run(
        [
            sys.executable, "-m", "gdpsr_agent.lab.bench", "--only", "ros",
            "--ros-budget", "40", "--ros-repeats", "2",
            "--out", str(out), "--out-dir", str(tmp_path / "runs"),
        ],
        capture_output=True, text=True, timeout=300, stdin=subprocess.DEVNULL,
    )  # fmt: skip
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-4000:]
    ros = json.loads((tmp_path / "runs" / "bench.json").read_text())["ros"]
    assert ros["repeats"] == 2 and ros["repeats_identical"]
    assert ros["ros_seconds"] == min(ros["ros_seconds_all"])
    assert ros["same_data_seconds"] == min(ros["same_data_seconds_all"])
    assert ros["ratio"] == ros["ros_seconds"] / ros["same_data_seconds"]
    assert ros["steps_per_second"] > 0 and ros["steps_per_second_no_recording"] > 0
    # The learner's own time on each side (the agent's statuses; the replay's own clock).
    assert 0 < ros["ros_learn_seconds"] < ros["ros_seconds"]
    assert 0 < ros["same_data_learn_seconds"] < ros["same_data_seconds"]
    text = out.read_text()
    assert "the learner's own relearn and replan took" in text
    assert "Each side is the fastest of 2 runs" in text
    assert "all of them learned the same trajectories" in text

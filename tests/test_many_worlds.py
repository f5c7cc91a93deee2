"""lab.many_worlds: the same curves on several worlds, paired by world and run."""

import json

import pytest

from gdpsr_agent.lab.many_worlds import WORLD_SETS, main, parse_curve, run_many

MAPS = {
    "a": "#####\n#S..#\n##.G#\n#####\n",
    "b": "######\n#S...#\n#.##G#\n######\n",
}


def test_parse_curve():
    assert parse_curve("suffix:0.1") == ("suffix", 0.1)
    assert parse_curve("adaptive") == ("adaptive", 0.2)
    assert parse_curve("regular") == ("regular", None)
    with pytest.raises(ValueError):
        parse_curve(":0.2")


def test_world_sets_are_disjoint_generated_maps():
    tuning, heldout = set(WORLD_SETS["tuning"]), set(WORLD_SETS["heldout"])
    assert tuning and heldout and not tuning & heldout
    assert all(w.startswith("random:") for w in tuning | heldout)


def test_runs_every_world_pairs_runs_and_reuses(tmp_path):
    worlds = []
    for name, text in MAPS.items():
        path = tmp_path / f"{name}.map"
        path.write_text(text)
        worlds.append(str(path))
    out = tmp_path / "out"
    args = [
        "--worlds",
        *worlds,
        "--curves",
        "suffix-regular",
        "suffix:0.1",
        "--runs",
        "2",
        "--budget",
        "20",
        "--eval-every",
        "10",
        "--out",
        str(out),
    ]
    assert main(args) == 0
    for name in MAPS:
        summary = json.loads((out / name / "summary.json").read_text())
        assert [c["mode"] for c in summary["curves"]] == ["suffix-regular", "suffix"]
        assert all(c["runs"] == 2 for c in summary["curves"])
    table = (out / "summary.md").read_text()
    assert "mean fraction of the optimum" in table
    assert "(4 pairs)" in table  # 2 worlds x 2 runs, paired by world and run
    first = (out / "a" / "results.csv").read_text()
    assert main(args) == 0
    # every run was reused, not rerun: even the recorded wall-clock seconds are the same
    assert (out / "a" / "results.csv").read_text() == first


def test_a_learner_parameter_at_the_top_of_the_options_is_refused(tmp_path, capsys):
    argv = ["--worlds", "gw25", "--curves", "psr:0.1", "--budget", "10", "--eval-every", "10",
            "--runs", "1", "--out", str(tmp_path / "out")]  # fmt: skip
    with pytest.raises(SystemExit) as info:
        main([*argv, "--options", '{"explore": "bootstrap"}'])
    assert info.value.code == 2 and not (tmp_path / "out").exists()
    assert 'give them as {"psr": {"explore": ...}}' in capsys.readouterr().err
    with pytest.raises(ValueError, match='"learner"'):
        run_many(["gw25"], [("adaptive", 0.2)], tmp_path / "b", budget=10, eval_every=10,
                 runs=1, options={"rank": 3})  # fmt: skip


def test_one_curve_has_no_paired_table():
    from gdpsr_agent.lab.many_worlds import summary_table
    from gdpsr_agent.lab.registry import RunResult

    summary = {"oracle": {"pomdp": 0.5},
               "curves": [{"mode": "suffix", "epsilon": 0.1, "trajectories": [10],
                           "mean": [0.25]}]}  # fmt: skip
    runs = [RunResult("w", "suffix", 0.1, 0, 0, [(10, 0.25)], [0.0], 1.0)]
    table = summary_table({"w": {"summary": summary, "runs": runs}}, [("suffix", 0.1)], [10])
    assert table.splitlines()[-1] == "| mean fraction of the optimum | 1 | 0.500 |"
    assert "trajectories" not in table

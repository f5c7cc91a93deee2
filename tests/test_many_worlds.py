"""lab.many_worlds: the same curves on several worlds, paired by world and run."""

import json

import pytest

from gdpsr_agent.lab.many_worlds import WORLD_SETS, main, parse_curve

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

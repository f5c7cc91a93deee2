"""Random maps (gdpsr_env.mapgen) and the random:SEED worlds built from them."""

from __future__ import annotations

import math
import subprocess
import sys
from collections import deque

import numpy as np
import pytest
import yaml
from rosutil import ROOT

from gdpsr_env.gridworld import DIRECTIONS, make_gridworld, parse_map, shortest_path_length
from gdpsr_env.mapgen import MapGenerationError, describe_map, generate_map, main
from gdpsr_env.oracle import mdp_success, random_value
from gdpsr_env.worlds import builtin_worlds, load_world, random_world_seed, world_map, world_path

SEEDS = range(50)
BAD_NAMES = ["random:x", "random:-1", "random:", "random:1.5", "random: 3", "random:3a"]


def reachable(grid, src):
    """Free cells reachable from ``src`` (4-connected), by a BFS of the test's own."""
    seen, queue = {src}, deque([src])
    while queue:
        r, c = queue.popleft()
        for dr, dc in DIRECTIONS:
            nxt = (r + dr, c + dc)
            if not grid.is_wall(*nxt) and nxt not in seen:
                seen.add(nxt)
                queue.append(nxt)
    return seen


def check_map(text, cells=(20, 60), path=(5, 11)):
    lines = text.splitlines()
    assert text.endswith("\n") and len({len(line) for line in lines}) == 1  # a rectangle
    assert set(lines[0]) == set(lines[-1]) == {"#"}  # closed by a wall border
    assert all(line[0] == line[-1] == "#" for line in lines)
    grid = parse_map(text)  # exactly one S and one G, nothing but # . S G
    assert grid.start != grid.goal
    assert reachable(grid, grid.start) == set(grid.cells)  # connected
    assert cells[0] <= grid.n_cells <= cells[1]
    assert path[0] <= shortest_path_length(grid) <= path[1]
    return grid


@pytest.fixture(scope="module")
def maps():
    return {seed: generate_map(seed) for seed in SEEDS}


def test_same_seed_same_map(maps):
    for seed in (0, 3, 49):
        assert generate_map(seed) == maps[seed]
    assert generate_map(np.int64(3)) == maps[3]


@pytest.mark.parametrize("name", ["t02", "h26", "t42"])
def test_random_worlds_stay_the_maps_they_were(name):
    # Maps drawn by the scratch prototype this generator was adopted from (seed = the number in
    # the name): a random:SEED world must not change under the experiments recorded with it.
    expected = (ROOT / "tests/data/mapgen" / f"{name}.map").read_text()
    assert generate_map(int(name[1:])) == expected


def test_different_seeds_give_different_maps(maps):
    assert len({maps[s] for s in range(20)}) == 20


@pytest.mark.parametrize("seed", SEEDS)
def test_every_map_satisfies_the_constraints(maps, seed):
    check_map(maps[seed])


def test_the_maps_vary_in_size_and_path(maps):
    grids = [parse_map(t) for t in maps.values()]
    assert len({g.n_cells for g in grids}) >= 10
    assert len({(g.rows, g.cols) for g in grids}) >= 10
    assert len({shortest_path_length(g) for g in grids}) >= 4


def test_the_goal_is_biased_towards_long_paths(maps):
    # Same seed, same box and start: only the goal's draw depends on path_bias.
    def mean_path(texts):
        return np.mean([shortest_path_length(parse_map(t)) for t in texts])

    uniform = [generate_map(s, path_bias=0.0) for s in SEEDS]
    assert [parse_map(u).start for u in uniform] == [parse_map(maps[s]).start for s in SEEDS]
    assert mean_path(maps.values()) > mean_path(uniform) + 0.5


def test_knobs_are_respected():
    for seed in range(10):
        text = generate_map(
            seed, height=(3, 4), width=(3, 5), wall_lines=(0, 0), cells=(6, 12), path=(2, 3)
        )
        grid = check_map(text, cells=(6, 12), path=(2, 3))
        assert grid.rows - 2 <= 4 and grid.cols - 2 <= 5
    # no blocks, no lines: the whole box is free
    grid = parse_map(generate_map(1, wall_lines=(0, 0), block_fraction=0.0, cells=(20, 96)))
    assert grid.n_cells == (grid.rows - 2) * (grid.cols - 2)
    # more doors than a line is long is no error
    check_map(generate_map(2, height=(4, 4), width=(4, 4), doors=(6, 6), cells=(5, 16),
                           path=(1, 6)), cells=(5, 16), path=(1, 6))  # fmt: skip


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"seed": -1}, "seed must be at least 0"),
        ({"seed": 1.5}, "seed must be an integer"),
        ({"seed": True}, "seed must be an integer"),
        ({"seed": "3"}, "seed must be an integer"),
        ({"height": (5, 4)}, "height must have min <= max"),
        ({"width": 7}, r"width must be a \(min, max\) pair"),
        ({"width": (0, 3)}, "width min must be at least 1"),
        ({"cells": (1, 30)}, "cells min must be at least 2"),
        ({"path": (0, 4)}, "path min must be at least 1"),
        ({"doors": (0, 1)}, "doors min must be at least 1"),
        ({"wall_lines": (-1, 2)}, "wall_lines min must be at least 0"),
        ({"block_fraction": -0.1}, "block_fraction must be finite and at least 0"),
        ({"path_bias": math.nan}, "path_bias must be finite"),
        ({"max_tries": 0}, "max_tries must be at least 1"),
    ],
)
def test_bad_arguments_are_refused(kwargs, match):
    kwargs = {"seed": 0, **kwargs}
    with pytest.raises(ValueError, match=match):
        generate_map(kwargs.pop("seed"), **kwargs)


def test_unsatisfiable_constraints_raise_a_clear_error():
    with pytest.raises(MapGenerationError, match="only 96 cells"):
        generate_map(0, cells=(100, 200))  # larger than the largest box: refused at once
    with pytest.raises(MapGenerationError, match=r"shortest path 40\.\.50 moves.*in 30 tries"):
        generate_map(0, path=(40, 50), max_tries=30)
    assert issubclass(MapGenerationError, ValueError)


# ------------------------------------------------------------------------------------ worlds
def test_random_worlds_load_like_builtin_maps():
    expected = make_gridworld(parse_map(generate_map(3)))
    pomdp = load_world("random:3")
    assert pomdp.key() == expected.key()
    assert pomdp.state_names == expected.state_names
    assert pomdp.observation_names == expected.observation_names
    assert (pomdp.name, pomdp.max_steps) == ("random:3", 11)
    assert world_map("random:3").text == parse_map(generate_map(3)).text
    assert random_world_seed("random:3") == 3 and random_world_seed("gw25") is None
    assert load_world("random:003").name == "random:3"
    grid = world_map("random:3")
    goal = next(c for c in grid.cells if c not in (grid.start, grid.goal))
    changed = load_world("random:3", max_steps=20, success_prob=0.9, goal=goal)
    assert changed.key() == make_gridworld(grid, 0.9, 20, goal=goal).key()
    assert "random:3" not in builtin_worlds()


@pytest.mark.parametrize("name", BAD_NAMES)
def test_bad_random_names_are_refused(name):
    for call in (load_world, world_map, random_world_seed):
        with pytest.raises(ValueError, match="bad random world.*non-negative integer"):
            call(name)


def test_random_worlds_have_no_file():
    with pytest.raises(ValueError, match="generated map without a file"):
        world_path("random:3")


def test_the_unknown_world_error_names_random_worlds():
    with pytest.raises(ValueError, match="unknown world 'nope'.*random:SEED"):
        load_world("nope")


# -------------------------------------------------------------------------------------- CLI
def test_describe_map_gives_the_oracle_numbers():
    text = generate_map(5)
    grid, world = parse_map(text), load_world("random:5")
    d = describe_map(text)
    assert (d["cells"], d["path"]) == (grid.n_cells, shortest_path_length(grid))
    assert d["mdp"] == mdp_success(world).value and d["random"] == random_value(world)
    assert 0.0 < d["random"] < d["mdp"] <= 1.0
    assert "pomdp" not in d


def test_main_prints_each_map_with_its_numbers(capsys):
    assert main(["4", "9"]) == 0
    out = capsys.readouterr().out
    for seed in (4, 9):
        d = describe_map(generate_map(seed))
        assert f"random:{seed}: {d['cells']} cells, shortest path {d['path']}, " in out
        assert generate_map(seed) in out
    with pytest.raises(SystemExit):
        main(["-1"])


@pytest.mark.slow
def test_module_runs_as_a_program():
    r = subprocess.run(
        [sys.executable, "-m", "gdpsr_env.mapgen", "7", "--pomdp"],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("random:7: ") and "POMDP optimum" in r.stdout
    assert generate_map(7) in r.stdout


# ----------------------------------------------------------------------------- the env node
@pytest.mark.ros
def test_env_node_builds_random_worlds():
    from gdpsr_env.ros.env_node import PARAMS, build_world

    settings = {spec.name: spec.default for spec in PARAMS}
    # the node's parameters come as YAML (params files, -p world:=random:7): a string
    settings.update(yaml.safe_load("world: random:7"))
    assert settings["world"] == "random:7"
    pomdp, grid = build_world(settings)
    assert grid.text == world_map("random:7").text
    assert pomdp.key() == load_world("random:7").key() and pomdp.name == "random:7"
    goal = next(c for c in grid.cells if c not in (grid.start, grid.goal))
    pomdp, _ = build_world({**settings, "goal": list(goal), "success_prob": 1.0})
    assert pomdp.key() == load_world("random:7", success_prob=1.0, goal=goal).key()
    with pytest.raises(ValueError, match="bad random world"):
        build_world({**settings, "world": "random:x"})

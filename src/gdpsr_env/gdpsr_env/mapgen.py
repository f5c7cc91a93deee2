"""Seeded random gridworld maps: many worlds that nobody tuned on.

:func:`generate_map` draws a map from a seed: the interior of a random box (``height`` x
``width`` free cells inside a wall border), split by straight wall lines (their number drawn
from ``wall_lines``) with ``doors`` openings each, plus scattered single wall blocks. A start
cell is drawn among the free cells and only its connected component is kept (the rest becomes
wall); the goal is drawn among the cells ``path`` moves away (shortest path), with probability
proportional to the distance to the power ``path_bias``, so long paths are favoured. Boxes
whose start component has a number of cells outside ``cells``, or no cell at a distance in
``path``, are redrawn, up to ``max_tries`` times. The same seed and knobs always give the same
map; the generator is ``numpy.random.default_rng(seed)`` (no global random state).

``load_world("random:SEED")`` (:mod:`gdpsr_env.worlds`) builds the gridworld of
``generate_map(SEED)`` with the defaults of the builtin maps. ``python -m gdpsr_env.mapgen
SEED...`` prints the maps with their oracle numbers.
"""

from __future__ import annotations

import argparse
import math
import numbers
import sys
from collections import deque
from collections.abc import Sequence

import numpy as np

__all__ = ["MapGenerationError", "describe_map", "generate_map", "main"]

_STEPS = ((-1, 0), (0, 1), (1, 0), (0, -1))


class MapGenerationError(ValueError):
    """No map satisfying the constraints was found within the allowed tries."""


def _int(name: str, value: object, low: int) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise ValueError(f"{name} must be an integer, got {value!r}")
    if value < low:
        raise ValueError(f"{name} must be at least {low}, got {value}")
    return int(value)


def _span(name: str, value: object, low: int) -> tuple[int, int]:
    """Validate an inclusive ``(lo, hi)`` range of integers, each at least ``low``."""
    try:
        lo, hi = value  # type: ignore[misc]
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a (min, max) pair of integers, got {value!r}") from exc
    lo, hi = _int(f"{name} min", lo, low), _int(f"{name} max", hi, low)
    if lo > hi:
        raise ValueError(f"{name} must have min <= max, got ({lo}, {hi})")
    return lo, hi


def _real(name: str, value: object, low: float | None = None) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ValueError(f"{name} must be a real number, got {value!r}")
    x = float(value)
    if not math.isfinite(x) or (low is not None and x < low):
        bound = "finite" if low is None else f"finite and at least {low}"
        raise ValueError(f"{name} must be {bound}, got {value!r}")
    return x


def _distances(free: np.ndarray, src: tuple[int, int]) -> np.ndarray:
    """Moves from ``src`` to every free cell (4-connected), -1 where unreachable."""
    rows, cols = free.shape
    dist = np.full(free.shape, -1, dtype=int)
    dist[src] = 0
    queue = deque([src])
    while queue:
        r, c = queue.popleft()
        for dr, dc in _STEPS:
            rr, cc = r + dr, c + dc
            if 0 <= rr < rows and 0 <= cc < cols and free[rr, cc] and dist[rr, cc] < 0:
                dist[rr, cc] = dist[r, c] + 1
                queue.append((rr, cc))
    return dist


def generate_map(
    seed: int,
    *,
    height: tuple[int, int] = (4, 8),
    width: tuple[int, int] = (5, 12),
    wall_lines: tuple[int, int] = (0, 3),
    doors: tuple[int, int] = (1, 2),
    block_fraction: float = 0.125,
    cells: tuple[int, int] = (20, 60),
    path: tuple[int, int] = (5, 11),
    path_bias: float = 3.0,
    max_tries: int = 500,
) -> str:
    """Draw a random gridworld map (see the module docstring for the algorithm).

    All ranges are inclusive ``(min, max)`` pairs of integers, drawn uniformly.

    Parameters
    ----------
    seed : int
        Seed of ``numpy.random.default_rng`` (a non-negative integer); the map is a function
        of the seed and the knobs below.
    height, width : (int, int)
        Size of the box's interior in cells (default 4..8 rows, 5..12 columns); the map adds a
        wall border.
    wall_lines : (int, int)
        Number of straight wall lines drawn across the box (default 0..3), each vertical or
        horizontal with probability 1/2 (a line is skipped when the box is under 4 cells in
        its direction).
    doors : (int, int)
        Openings per wall line (default 1..2; at most the line's length).
    block_fraction : float
        The number of scattered single wall blocks is drawn from
        ``0 .. floor(block_fraction * height * width)`` (default 1/8).
    cells : (int, int)
        Free cells the map must have: the start's connected component (default 20..60).
    path : (int, int)
        Moves of the shortest path from start to goal (default 5..11).
    path_bias : float
        The goal is drawn with probability proportional to ``distance ** path_bias``
        (default 3: long paths favoured; 0: uniform among the admissible cells).
    max_tries : int
        Boxes drawn before giving up (default 500).

    Returns
    -------
    str
        The map drawing (``#`` wall, ``.`` free, ``S`` start, ``G`` goal), one line per row,
        each ending with a newline; :func:`gdpsr_env.gridworld.parse_map` reads it.

    Raises
    ------
    ValueError
        On a bad seed or knob.
    MapGenerationError
        When no map satisfying ``cells`` and ``path`` was drawn in ``max_tries`` boxes (a
        :class:`ValueError`).

    """
    seed = _int("seed", seed, 0)
    h_lo, h_hi = _span("height", height, 1)
    w_lo, w_hi = _span("width", width, 1)
    n_lines = _span("wall_lines", wall_lines, 0)
    n_doors = _span("doors", doors, 1)
    block_fraction = _real("block_fraction", block_fraction, 0.0)
    c_lo, c_hi = _span("cells", cells, 2)
    p_lo, p_hi = _span("path", path, 1)
    path_bias = _real("path_bias", path_bias)
    max_tries = _int("max_tries", max_tries, 1)
    constraints = f"cells {c_lo}..{c_hi}, shortest path {p_lo}..{p_hi} moves"
    if h_hi * w_hi < c_lo:
        raise MapGenerationError(
            f"no map can satisfy {constraints}: a {h_hi}x{w_hi} box has only {h_hi * w_hi} cells"
        )
    rng = np.random.default_rng(seed)
    for _ in range(max_tries):
        h = int(rng.integers(h_lo, h_hi + 1))
        w = int(rng.integers(w_lo, w_hi + 1))
        free = np.zeros((h + 2, w + 2), dtype=bool)
        free[1:-1, 1:-1] = True
        for _ in range(int(rng.integers(n_lines[0], n_lines[1] + 1))):
            if rng.random() < 0.5 and w >= 4:  # vertical line at an inner column
                col = int(rng.integers(2, w))
                free[1:-1, col] = False
                k = min(int(rng.integers(n_doors[0], n_doors[1] + 1)), h)
                free[rng.choice(np.arange(1, h + 1), size=k, replace=False), col] = True
            elif h >= 4:  # horizontal line at an inner row
                row = int(rng.integers(2, h))
                free[row, 1:-1] = False
                k = min(int(rng.integers(n_doors[0], n_doors[1] + 1)), w)
                free[row, rng.choice(np.arange(1, w + 1), size=k, replace=False)] = True
        n_blocks = int(rng.integers(0, 1 + math.floor(block_fraction * h * w)))
        for _ in range(n_blocks):
            free[int(rng.integers(1, h + 1)), int(rng.integers(1, w + 1))] = False
        free_cells = np.argwhere(free)
        if len(free_cells) < c_lo:
            continue
        r0, c0 = free_cells[rng.integers(len(free_cells))]
        start = (int(r0), int(c0))
        dist = _distances(free, start)
        component = dist >= 0
        if not c_lo <= int(component.sum()) <= c_hi:
            continue
        candidates = np.argwhere((dist >= p_lo) & (dist <= p_hi))
        if len(candidates) == 0:
            continue
        weights = dist[candidates[:, 0], candidates[:, 1]].astype(float) ** path_bias
        goal = tuple(candidates[rng.choice(len(candidates), p=weights / weights.sum())])
        grid = np.full(free.shape, "#")
        grid[component] = "."
        grid[start] = "S"
        grid[goal] = "G"
        return "\n".join("".join(row) for row in grid) + "\n"
    raise MapGenerationError(
        f"no map with {constraints} found in {max_tries} tries (seed {seed}); loosen the "
        "constraints or raise max_tries"
    )


def describe_map(text: str, *, pomdp: bool = False, max_beliefs: int = 100_000) -> dict:
    """Oracle numbers of a map's gridworld (the builtin maps' defaults: horizon 11, p = 0.8).

    Parameters
    ----------
    text : str
        A map drawing.
    pomdp : bool
        Also compute the POMDP optimum (:func:`gdpsr_env.oracle.pomdp_value`; slower).
    max_beliefs : int
        Belief cap of the exact POMDP search (beyond it a point-based lower bound).

    Returns
    -------
    dict
        ``cells`` (free cells), ``path`` (shortest path in moves), ``mdp`` (MDP optimum),
        ``random`` (uniform random policy's success); with ``pomdp``: ``pomdp`` (optimum) and
        ``pomdp_exact``.

    """
    from gdpsr_env.gridworld import make_gridworld, parse_map, shortest_path_length
    from gdpsr_env.oracle import mdp_success, pomdp_value, random_value

    grid = parse_map(text)
    world = make_gridworld(grid)
    out: dict = {
        "cells": grid.n_cells,
        "path": shortest_path_length(grid),
        "mdp": float(mdp_success(world).value),
        "random": float(random_value(world)),
    }
    if pomdp:
        value = pomdp_value(world, max_beliefs=max_beliefs)
        out.update(pomdp=float(value), pomdp_exact=bool(value.exact))
    return out


def main(argv: Sequence[str] | None = None) -> int:
    """Print the maps of the given seeds with their oracle numbers."""
    parser = argparse.ArgumentParser(
        prog="python -m gdpsr_env.mapgen",
        description="Print random:SEED maps (default knobs) with their cell count, shortest "
        "path, MDP optimum and uniform random policy's success (horizon 11, p = 0.8).",
    )
    parser.add_argument("seeds", type=int, nargs="+", metavar="SEED")
    parser.add_argument(
        "--pomdp", action="store_true", help="also compute the POMDP optimum (slower)"
    )
    args = parser.parse_args(argv)
    for seed in args.seeds:
        try:
            text = generate_map(seed)
        except ValueError as exc:
            parser.error(str(exc))
        d = describe_map(text, pomdp=args.pomdp)
        line = (
            f"random:{seed}: {d['cells']} cells, shortest path {d['path']}, "
            f"MDP optimum {d['mdp']:.3f}, random walk {d['random']:.3g}"
        )
        if args.pomdp:
            line += f", POMDP optimum {d['pomdp']:.3f}" + ("" if d["pomdp_exact"] else " (bound)")
        print(line)
        print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())

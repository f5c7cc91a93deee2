"""Named worlds: the builtin maps and models shipped with the package, and user files."""

from __future__ import annotations

from pathlib import Path

from gdpsr_env.gridworld import load_map, make_gridworld
from gdpsr_env.pomdp import POMDP
from gdpsr_env.pomdp_file import load_pomdp
from gdpsr_env.tmaze import make_tmaze, parse_tmaze_name

__all__ = ["WORLDS_DIR", "builtin_worlds", "load_world", "world_path"]

#: Folder of the builtin worlds (installed as package data).
WORLDS_DIR = Path(__file__).parent / "worlds"
_BUILTIN = {
    "gw25": "gw25.map",
    "gw47": "gw47.map",
    "psrtoolbox52": "psrtoolbox52.map",
    "tiger": "tiger.pomdp",
}
_MAP_SUFFIXES = (".map", ".txt")
#: Step limit of ``.pomdp`` worlds when none is given (the format has none).
DEFAULT_POMDP_STEPS = 100


def builtin_worlds() -> list[str]:
    """Return the names of the builtin worlds."""
    return sorted(_BUILTIN)


def world_path(name_or_path: str | Path) -> Path:
    """Return the file of a builtin world name, or the given path."""
    key = str(name_or_path)
    if key in _BUILTIN:
        return WORLDS_DIR / _BUILTIN[key]
    return Path(name_or_path)


def load_world(
    name_or_path: str | Path,
    *,
    max_steps: int | None = None,
    success_prob: float | None = None,
    goal: tuple[int, int] | int | None = None,
) -> POMDP:
    """Load a world.

    Parameters
    ----------
    name_or_path : str or Path
        A builtin name (see :func:`builtin_worlds`), a generated T-maze (``tmaze``,
        ``tmaze:LENGTH``, ``tmaze-grid:LENGTH``; :func:`gdpsr_env.tmaze.make_tmaze`, length 5
        unless given), a map file (``.map`` / ``.txt``) or a ``.pomdp`` file.
    max_steps : int, optional
        Step limit (default 11 for maps, 100 for ``.pomdp`` files, ``LENGTH + 4`` for T-mazes).
    success_prob : float, optional
        Probability that a move succeeds (default 0.8 for maps, 1 for T-mazes); maps and
        T-mazes only.
    goal : (row, col) or int, optional
        Goal cell replacing the map's ``G``; maps only.

    """
    key = str(name_or_path)
    tmaze = parse_tmaze_name(key) if not isinstance(name_or_path, Path) else None
    if tmaze is not None:
        if goal is not None:
            raise ValueError("goal only applies to gridworld maps")
        corridor, length = tmaze
        return make_tmaze(
            length,
            corridor=corridor,
            success_prob=1.0 if success_prob is None else success_prob,
            max_steps=max_steps,
            name=key,
        )
    path = world_path(name_or_path)
    name = key if key in _BUILTIN else path.stem
    suffix = path.suffix.lower()
    if suffix in _MAP_SUFFIXES:
        return make_gridworld(
            load_map(path),
            success_prob=0.8 if success_prob is None else success_prob,
            max_steps=11 if max_steps is None else max_steps,
            goal=goal,
            name=name,
        )
    if suffix == ".pomdp":
        if success_prob is not None or goal is not None:
            raise ValueError("success_prob and goal only apply to gridworld maps")
        steps = DEFAULT_POMDP_STEPS if max_steps is None else max_steps
        return load_pomdp(path, max_steps=steps, name=name)
    raise ValueError(
        f"unknown world {key!r}: expected one of {builtin_worlds()}, tmaze[:LENGTH], "
        "tmaze-grid[:LENGTH], a .map/.txt map file or a .pomdp file"
    )

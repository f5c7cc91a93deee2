"""A T-maze: a cue seen once at the start must be remembered down a corridor of look-alike cells.

Layout (for each of the two cues ``N`` and ``S``, a copy of the maze)::

                                 goal / wrong   (arm N)
    start -> cue -> c1 -> c2 -> ... -> cL -> junction
                                 wrong / goal   (arm S)

The episode begins in ``start``, a cell the agent has not yet looked at (the POMDPs of this
package emit an observation only after an action). Its first action, whatever it is, puts it on
the cue cell, where it sees ``cue-N`` or ``cue-S``: the start distribution picks the cue with
probability 1/2 each (two start states). Every corridor cell ``c1 .. cL`` shows ``corridor`` and
the junction shows ``junction``, whatever the cue. At the junction action ``N`` enters the north
arm and ``S`` the south arm; the arm the cue named is the goal (reward 1, terminal), the other
one is a dead end (reward ``wrong_reward`` on entering it, 0 by default) that the agent cannot
leave: the episode runs on there until the step limit, like a gridworld episode that missed
its goal. The goal is the only terminal state, as in the gridworlds, because the lab counts an
episode that ends in a terminal state as a success. Both arms look alike (``arm``). ``E`` and
``W`` at the junction bump into the wall (the agent stays and sees ``junction`` again).

Actions are the gridworld's ``N E S W``. Two corridors:

- ``"passive"`` (default): in the cue cell and the corridor every action moves the agent one cell
  east (a conveyor belt), so the only decision is the turn at the junction. This isolates
  memory from exploration: a uniform random policy reaches the junction in every episode.
- ``"grid"``: a gridworld corridor. ``E`` moves east, ``W`` west, ``N`` and ``S`` bump (``W``
  on the cue cell bumps too); the cue is seen again whenever the agent stands on the cue cell.
  Random actions then seldom reach the junction before the step limit.

Every action other than ``E`` taken on the cue cell or in the corridor costs
``corridor_penalty`` (default 1). Without it the passive corridor would hand every window
learner a free memory: all four actions move the agent east, so it can write the cue into its
own actions (``N`` all the way for cue N, ``S`` for cue S) and read it back from the last pair
at the junction. With the cost, a window of ``k`` pairs must pay for a non-``E`` marker at
least every ``k`` steps on one of the cues, which for a corridor longer than ``k`` costs more
than the 1/2 it could gain over guessing. (A measured pilot with no cost: ``rival-window-3``
and ``suffix`` reached the goal in every test episode.)

Slips as in the gridworld: a move goes the intended way with probability ``success_prob``
(default 1, deterministic), otherwise to one of the two perpendicular directions with half the
rest each (on the conveyor only the junction is affected). The default step limit is
``length + 4``: the shortest episode takes ``length + 3`` steps (enter the cue cell, ``length``
corridor moves, reach the junction, turn), so there is one step to spare and no time to walk
back to the cue cell and read it again.

The exact optimum is 1 (deterministic moves): remember the cue, turn towards it. A policy that
acts on the last observation only (memoryless) gets at most 1/2: the observations after the
cue cell do not depend on the cue, so whichever arm such a policy enters, it is the goal for
one cue and the dead end for the other. A policy on the last ``k`` action-observation pairs with
``k < length + 2`` (the number of steps from the cue to the turn) can carry the cue only in its
own actions, which the corridor cost above makes a losing bet.
"""

from __future__ import annotations

from fractions import Fraction

import numpy as np

from gdpsr_env.gridworld import ACTION_NAMES
from gdpsr_env.pomdp import POMDP

__all__ = [
    "CORRIDORS",
    "OBSERVATION_NAMES",
    "make_tmaze",
    "memoryless_value",
    "parse_tmaze_name",
]

#: Corridor kinds of :func:`make_tmaze`.
CORRIDORS = ("passive", "grid")
#: Observation names in index order.
OBSERVATION_NAMES = ("cue-N", "cue-S", "corridor", "junction", "arm")
_CUES = ("N", "S")
_N, _E, _S, _W = range(4)
_OBS = {name: i for i, name in enumerate(OBSERVATION_NAMES)}
#: Corridor length of the world named plain ``tmaze``.
DEFAULT_LENGTH = 5


def _moves(success: Fraction, action: int) -> list[tuple[int, Fraction]]:
    """``(direction, probability)`` of ``action`` with perpendicular slips."""
    slip = (1 - success) / 2
    moves = [(action, success), ((action + 1) % 4, slip), ((action + 3) % 4, slip)]
    return [(d, p) for d, p in moves if p > 0]


def make_tmaze(
    length: int = DEFAULT_LENGTH,
    *,
    corridor: str = "passive",
    success_prob: float = 1.0,
    max_steps: int | None = None,
    wrong_reward: float = 0.0,
    corridor_penalty: float = 1.0,
    discount: float = 0.95,
    name: str = "",
) -> POMDP:
    """Build the T-maze POMDP (see the module docstring for the layout).

    Parameters
    ----------
    length : int
        Number of look-alike corridor cells between the cue cell and the junction (at least 1).
    corridor : {"passive", "grid"}
        ``"passive"``: every action moves the agent east along the corridor; ``"grid"``: the
        gridworld's moves (``E`` forward, ``W`` back, ``N`` / ``S`` bump).
    success_prob : float
        Probability that a move goes the intended way (else a perpendicular slip).
    max_steps : int, optional
        Step limit (default ``length + 4``).
    wrong_reward : float
        Reward on entering the wrong arm (a dead end, not terminal).
    corridor_penalty : float
        Cost (negative reward) of every action other than ``E`` taken on the cue cell or a
        corridor cell; 0 turns the actions of the passive corridor into free memory.
    discount : float
        Discount factor stored in the POMDP.
    name : str
        Name of the world (default ``"tmaze:<length>"``, ``"tmaze-grid:<length>"``).

    Returns
    -------
    POMDP
        ``2 * (length + 3) + 2`` states: ``"<cue>:start"``, ``"<cue>:cue"``, ``"<cue>:c1"`` ..
        ``"<cue>:c<length>"``, ``"<cue>:junction"`` for cue ``N`` and ``S``, then ``"goal"`` and
        ``"wrong"``; actions ``N E S W``; observations :data:`OBSERVATION_NAMES`.

    """
    if isinstance(length, bool) or not isinstance(length, int | np.integer) or length < 1:
        raise ValueError(f"length must be a positive integer, got {length!r}")
    if corridor not in CORRIDORS:
        raise ValueError(f"corridor must be one of {CORRIDORS}, got {corridor!r}")
    success_prob = float(success_prob)
    if not 0.0 <= success_prob <= 1.0:
        raise ValueError(f"success_prob must lie in [0, 1], got {success_prob}")
    length = int(length)
    cells = ["start", "cue", *(f"c{i}" for i in range(1, length + 1)), "junction"]
    per_cue = len(cells)  # start, cue, c1..cL, junction
    goal, wrong = 2 * per_cue, 2 * per_cue + 1
    S, A, n_obs = 2 * per_cue + 2, 4, len(OBSERVATION_NAMES)
    success = Fraction(repr(success_prob))
    junction = per_cue - 1

    def target(cue: int, pos: int, direction: int) -> int:
        """State reached from position ``pos`` of cue ``cue``'s copy moving ``direction``."""
        base = cue * per_cue
        if pos == 0:  # start: the first step always lands on the cue cell
            return base + 1
        if pos == junction:
            if direction in (_N, _S):
                return goal if _CUES[cue] == ACTION_NAMES[direction] else wrong
            if direction == _W and corridor == "grid":
                return base + pos - 1
            return base + pos
        if corridor == "passive" or direction == _E:
            return base + pos + 1
        if direction == _W and pos > 1:
            return base + pos - 1
        return base + pos  # bump

    T = np.zeros((A, S, S))
    for cue in range(2):
        for pos in range(per_cue):
            s = cue * per_cue + pos
            for a in range(A):
                row: dict[int, Fraction] = {}
                for d, p in _moves(success, a):
                    nxt = target(cue, pos, d)
                    row[nxt] = row.get(nxt, Fraction(0)) + p
                for nxt, p in row.items():
                    T[a, s, nxt] = float(p)
    T[:, goal, goal] = 1.0  # absorbing (never used: the goal ends the episode)
    T[:, wrong, wrong] = 1.0  # the dead end: stuck until the step limit
    obs = np.empty(S, dtype=np.int64)
    for cue in range(2):
        base = cue * per_cue
        obs[base] = _OBS["corridor"]  # never observed: nothing enters a start state
        obs[base + 1] = _OBS[f"cue-{_CUES[cue]}"]
        obs[base + 2 : base + junction] = _OBS["corridor"]
        obs[base + junction] = _OBS["junction"]
    obs[[goal, wrong]] = _OBS["arm"]
    Z = np.zeros((A, S, n_obs))
    Z[:, np.arange(S), obs] = 1.0
    R = np.zeros((A, S, S, n_obs))
    R[:, :, goal, :] = 1.0
    R[:, :, wrong, :] = float(wrong_reward)
    R[:, goal, goal, :] = 0.0
    R[:, wrong, wrong, :] = 0.0
    walking = [cue * per_cue + pos for cue in range(2) for pos in range(1, junction)]
    for a in (_N, _S, _W):
        R[a, walking, :, :] -= float(corridor_penalty)
    start = np.zeros(S)
    start[[0, per_cue]] = 0.5
    terminal = np.zeros(S, dtype=bool)
    terminal[goal] = True
    default_name = f"tmaze{'-grid' if corridor == 'grid' else ''}:{length}"
    return POMDP(
        T=T,
        Z=Z,
        R=R,
        start=start,
        discount=discount,
        max_steps=length + 4 if max_steps is None else max_steps,
        terminal=terminal,
        state_names=(*(f"{c}:{cell}" for c in _CUES for cell in cells), "goal", "wrong"),
        action_names=ACTION_NAMES,
        observation_names=OBSERVATION_NAMES,
        name=name or default_name,
    )


def parse_tmaze_name(name: str) -> tuple[str, int] | None:
    """``(corridor, length)`` of a world name ``tmaze[:L]`` / ``tmaze-grid[:L]``, else None.

    Raises
    ------
    ValueError
        On a T-maze name whose length is not a positive integer.

    """
    head, sep, tail = str(name).partition(":")
    kinds = {"tmaze": "passive", "tmaze-grid": "grid"}
    if head not in kinds:
        return None
    if not sep:
        return kinds[head], DEFAULT_LENGTH
    if not tail.isdigit() or int(tail) < 1:
        raise ValueError(f"world {name!r}: the corridor length must be a positive integer")
    return kinds[head], int(tail)


def memoryless_value(pomdp: POMDP, policy: np.ndarray, horizon: int | None = None) -> float:
    """Exact expected undiscounted return of a memoryless (last-observation) policy.

    Parameters
    ----------
    pomdp : POMDP
        The world.
    policy : numpy.ndarray
        ``(O + 1, A)`` action probabilities: row ``o`` after observation ``o``, the last row
        for the first step (nothing observed yet).
    horizon : int, optional
        Steps (default ``pomdp.max_steps``).

    Returns
    -------
    float
        The return, by forward propagation of the joint law of (state, last observation).

    """
    policy = np.asarray(policy, dtype=np.float64)
    S, A, n_obs = pomdp.n_states, pomdp.n_actions, pomdp.n_observations
    if policy.shape != (n_obs + 1, A) or np.any(policy < 0):
        raise ValueError(f"policy must be ({n_obs + 1}, {A}) non-negative, got {policy.shape}")
    if not np.allclose(policy.sum(axis=1), 1.0):
        raise ValueError("every row of policy must sum to 1")
    H = pomdp.max_steps if horizon is None else int(horizon)
    # mass[s, o]: probability of being in (live) state s having last observed o (n_obs: none)
    mass = np.zeros((S, n_obs + 1))
    mass[:, n_obs] = pomdp.start
    # joint[a, s, s', o'] = T Z, and its expected reward
    joint = pomdp.T[:, :, :, None] * pomdp.Z[:, None, :, :]
    reward = np.einsum("asto,asto->ast", joint, pomdp.R)  # (A, S, S')
    live = ~pomdp.terminal
    value = 0.0
    for _ in range(H):
        act = mass @ policy  # (S, A): probability of (s, a)
        value += float(np.einsum("sa,ast->", act, reward))
        nxt = np.einsum("sa,asto->to", act, joint)  # (S', O')
        mass = np.zeros((S, n_obs + 1))
        mass[:, :n_obs] = nxt * live[:, None]
    return value

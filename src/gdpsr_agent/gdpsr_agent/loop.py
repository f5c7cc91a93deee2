"""The learning loop: sampling episodes, evaluating policies, and running a learner.

The loop of the paper's Algorithm 1 around a :class:`~gdpsr_agent.learner.GoalDirectedLearner`:
sample a batch with the learner's behaviour policy, feed it to the learner, evaluate the greedy
policy every so often. Sampling runs many episodes in lockstep, filtering their states with the
model's batch filter, so the states seen while acting are exactly those planning sees. Numpy
only; the agent node runs the same learner one episode at a time over ROS.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING, Protocol

import numpy as np

from gdpsr_agent.forest import FlatForest
from gdpsr_agent.fqi import q_values_flat
from gdpsr_agent.policies import GreedyPolicy, QPolicy
from gdpsr_agent.tpsr import TPSRModel
from gdpsr_agent.trajectory import Trajectory

if TYPE_CHECKING:  # the learner imports this module
    from gdpsr_agent.learner import GoalDirectedLearner

__all__ = [
    "EpisodeStates",
    "LearningPoint",
    "TPSRStates",
    "evaluate",
    "run_episodes",
    "run_learning",
    "sample_trajectories",
]


def _q_or_zeros(
    forest: FlatForest | None, states: np.ndarray | None, n: int, n_actions: int
) -> np.ndarray:
    """Q-values of the rows of ``states``; rows that are not finite get zeros."""
    if forest is None or states is None:
        return np.zeros((n, n_actions))
    finite = np.all(np.isfinite(states), axis=1)
    if finite.all():
        return q_values_flat(forest, states, n_actions)
    q = np.zeros((n, n_actions))
    if finite.any():
        q[finite] = q_values_flat(forest, states[finite], n_actions)
    return q


# ------------------------------------------------------------------------------------- sampling
def sample_trajectories(
    world,
    policy: QPolicy,
    model: TPSRModel | None,
    forest: FlatForest | None,
    n: int,
    rng=None,
) -> list[Trajectory]:
    """Run ``n`` episodes in lockstep, choosing actions from Q-values of the filtered TPSR state.

    Each step filters the state of every running episode with ``model`` (its
    ``filter_batch``, so the states are exactly those that planning sees) and evaluates the numpy
    forest once for all of them (one ``predict`` call per step, not per episode).

    Parameters
    ----------
    world : POMDP or BatchSimulator
        A POMDP (a :class:`~gdpsr_env.pomdp.BatchSimulator` of ``n`` episodes is made for it) or
        a BatchSimulator with ``n`` episodes (kept, e.g. for a non-stationary world).
    policy : QPolicy
        Picks the actions from the Q-values; a policy that ignores the values
        (``uses_values = False``, e.g. uniform random) needs no model.
    model : TPSRModel or None
        Filter of the agent's state; required when the policy uses the values.
    forest : FlatForest or None
        Q ensemble over ``[state..., action]``; required with ``model`` when the policy uses
        the values.
    n : int
        Number of episodes.
    rng : int, numpy.random.Generator or None
        Seeds the world and the policy (two independent child streams); a BatchSimulator
        passed as ``world`` keeps its own random stream.

    Returns
    -------
    list of Trajectory
        In episode order; each ends at the goal (``terminal``) or at the step limit.

    """
    use_values = bool(getattr(policy, "uses_values", True))
    if use_values and (model is None or forest is None):
        raise ValueError(f"{policy!r} chooses from Q-values: it needs a model and a forest")
    if not use_values:
        model = forest = None
    n_actions = getattr(getattr(world, "pomdp", world), "n_actions", None)
    if model is not None and n_actions is not None and model.n_actions != n_actions:
        raise ValueError(f"the model has {model.n_actions} actions, the world {n_actions}")
    # a world without n_actions is refused by run_episodes before the states are used
    return run_episodes(world, policy, TPSRStates(model, forest, n_actions or 1), n, rng)


class EpisodeStates(Protocol):
    """The agent's state of many lockstep episodes, as :func:`run_episodes` drives it."""

    def start(self, n: int) -> None:
        """Begin ``n`` episodes."""

    def q_values(self, idx: np.ndarray, steps_taken: int) -> np.ndarray:
        """``(len(idx), A)`` action values of the running episodes ``idx``."""

    def advance(
        self,
        idx: np.ndarray,
        steps_taken: int,
        actions: np.ndarray,
        observations: np.ndarray,
        terminal: np.ndarray,
    ) -> None:
        """Update episodes ``idx`` after their step number ``steps_taken``.

        Columns ``< steps_taken`` of the ``(n, max_steps)`` arrays are filled; ``terminal`` is
        this step's flag.
        """


class TPSRStates:
    """Filtered TPSR states and a Q ensemble over them (:class:`EpisodeStates`).

    Every step re-filters the prefixes with the model's own batch filter: the states seen while
    acting are then exactly those FQI is trained on (``T <= max_steps`` keeps it cheap). With no
    model or forest every value is zero.
    """

    def __init__(self, model: TPSRModel | None, forest: FlatForest | None, n_actions: int):
        self.model = model
        self.forest = forest
        self.n_actions = int(n_actions)
        self.states: np.ndarray | None = None

    def start(self, n: int) -> None:
        """Every episode starts at the model's initial state."""
        model = self.model
        self.states = None if model is None else np.tile(np.asarray(model.b1, np.float64), (n, 1))

    def q_values(self, idx: np.ndarray, steps_taken: int) -> np.ndarray:
        """The forest's values of the episodes' states (zeros without a forest)."""
        here = None if self.states is None else self.states[idx]
        return _q_or_zeros(self.forest, here, idx.size, self.n_actions)

    def advance(self, idx, steps_taken, actions, observations, terminal) -> None:
        """Re-filter the prefixes of episodes ``idx``."""
        if self.states is not None:
            t = int(steps_taken)
            prefix, _ = self.model.filter_batch(
                actions[idx, :t], observations[idx, :t], np.full(idx.size, t)
            )
            self.states[idx] = prefix[:, t]


def run_episodes(
    world, policy: QPolicy, states: EpisodeStates, n: int, rng=None
) -> list[Trajectory]:
    """Run ``n`` episodes in lockstep, choosing actions with ``policy`` from ``states``' values.

    Each step asks ``states`` for the values of every running episode at once, draws the
    actions, steps the world and lets ``states`` update.

    Parameters
    ----------
    world : POMDP or BatchSimulator
        A POMDP (a :class:`~gdpsr_env.pomdp.BatchSimulator` of ``n`` episodes is made for it) or
        a BatchSimulator with ``n`` episodes (kept, e.g. for a non-stationary world).
    policy : QPolicy
        Picks the actions from the values.
    states : EpisodeStates
        The agent's state of every episode (e.g. :class:`TPSRStates`).
    n : int
        Number of episodes.
    rng : int, numpy.random.Generator or None
        Seeds the world and the policy (two independent child streams); a BatchSimulator
        passed as ``world`` keeps its own random stream.

    Returns
    -------
    list of Trajectory
        In episode order; each ends at the goal (``terminal``) or at the step limit.

    """
    from gdpsr_env.pomdp import POMDP, BatchSimulator

    if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 1:
        raise ValueError(f"n must be a positive integer, got {n!r}")
    n = int(n)
    rng = np.random.default_rng(rng)
    env_rng, policy_rng = rng.spawn(2)
    if isinstance(world, BatchSimulator):
        sim = world
        if sim.n != n:
            raise ValueError(f"the BatchSimulator runs {sim.n} episodes, asked for {n}")
    elif isinstance(world, POMDP):
        sim = BatchSimulator(world, n, seed=env_rng)
    else:
        raise ValueError(f"world must be a POMDP or a BatchSimulator, got {type(world).__name__}")

    sim.reset()
    pomdp = sim.pomdp
    max_steps = int(pomdp.max_steps)
    acts = np.full((n, max_steps), -1, dtype=np.int64)
    obs = np.full((n, max_steps), -1, dtype=np.int64)
    rews = np.zeros((n, max_steps))
    lengths = np.zeros(n, dtype=np.int64)
    reached = np.zeros(n, dtype=bool)
    chosen = np.zeros(n, dtype=np.int64)
    states.start(n)
    for t in range(max_steps):
        idx = np.flatnonzero(sim.active)
        if idx.size == 0:
            break
        a = policy.select(states.q_values(idx, t), policy_rng)
        chosen[:] = 0
        chosen[idx] = a
        o, r, term, _ = sim.step(chosen)
        acts[idx, t] = a
        obs[idx, t] = o[idx]
        rews[idx, t] = r[idx]
        lengths[idx] += 1
        reached[idx] = term[idx]
        states.advance(idx, t + 1, acts, obs, term)
    return [
        Trajectory(acts[i, : lengths[i]], obs[i, : lengths[i]], rews[i, : lengths[i]], reached[i])
        for i in range(n)
    ]


def evaluate(
    pomdp, model: TPSRModel, forest: FlatForest, n_episodes: int = 100, seed=None
) -> float:
    """Success rate of the greedy policy ``argmax_a Q(b, a)`` over fresh episodes.

    Parameters
    ----------
    pomdp : POMDP
        Episodes start from its start distribution and last at most ``max_steps``.
    model : TPSRModel
        Filter of the agent's state.
    forest : FlatForest
        Q ensemble over ``[state..., action]``.
    n_episodes : int, default=100
        Number of test episodes.
    seed : int, numpy.random.Generator or None
        Seed of the test episodes.

    Returns
    -------
    float
        Fraction of the episodes that reached a terminal (goal) state.

    """
    trajectories = sample_trajectories(pomdp, GreedyPolicy(), model, forest, n_episodes, seed)
    return float(np.mean([t.terminal for t in trajectories]))


# ---------------------------------------------------------------------------------- experiment
LearningPoint = tuple[int, float]


def run_learning(
    world,
    learner: GoalDirectedLearner,
    budget: int,
    eval_every: int,
    first_batch: int = 100,
    batch: int = 10,
    seed=None,
    callback: Callable[[GoalDirectedLearner, int, float | None], None] | None = None,
    n_eval: int = 100,
    first_sampler: Callable[[object, int, np.random.Generator], list[Trajectory]] | None = None,
    world_changes: Mapping[int, object] | None = None,
    timings: list | None = None,
) -> list[LearningPoint]:
    """Run the learning loop up to ``budget`` trajectories, evaluating along the way.

    Iteration 1 samples ``first_batch`` trajectories, every later iteration ``batch``, each
    with ``learner.behaviour_policy()``, and feeds them to ``learner.partial_fit``. Whenever the
    number of trajectories reaches a multiple of ``eval_every`` (and at the budget), the learner
    is planned if needed and its greedy policy evaluated on ``n_eval`` fresh episodes.

    Everything is seeded from ``seed`` through ``numpy.random.SeedSequence`` children (sampling,
    evaluation and, when ``learner.random_state`` is None on an unfitted learner, the learner):
    the same seed gives the same run bit for bit.

    Parameters
    ----------
    world : str or POMDP
        A builtin world name or map/POMDP path (``gdpsr_env.worlds.load_world``) or a POMDP.
    learner : GoalDirectedLearner
        The learner (fed in place).
    budget : int
        Total number of trajectories.
    eval_every : int
        Evaluation period, in trajectories.
    first_batch : int, default=100
        Trajectories of the first iteration.
    batch : int, default=10
        Trajectories of each later iteration.
    seed : int, numpy.random.SeedSequence or None
        The one seed of the run.
    callback : callable, optional
        ``callback(learner, n_trajectories, success_or_None)`` after every iteration.
    n_eval : int, default=100
        Test episodes per evaluation.
    first_sampler : callable, optional
        ``first_sampler(world, n, rng) -> list of Trajectory`` samples the first iteration
        instead of the learner's behaviour policy (apprenticeship: an expert's trajectories,
        see :mod:`gdpsr_agent.lab.experts`); later iterations use the learner's policy.
    world_changes : mapping of int to POMDP or str, optional
        Non-stationary world: ``{n: world}`` replaces the world (sampling and evaluation) once
        ``n`` trajectories have been sampled, i.e. from trajectory ``n + 1`` on, as the env
        node's ``goal`` parameter does from its next episode. Build the new world with the
        env node's call, e.g. ``load_world("gw25", goal=(3, 7))``. It must keep the numbers
        of actions and observations. With batches of ``batch`` trajectories, ``n`` should be
        ``first_batch + j * batch``.

    Returns
    -------
    list of (int, float)
        ``(trajectories so far, success rate)`` at each evaluation.

    """
    from gdpsr_env.pomdp import POMDP
    from gdpsr_env.worlds import load_world

    def as_world(value):
        value = load_world(value) if isinstance(value, str) else value
        if not isinstance(value, POMDP):
            raise ValueError(f"world must be a POMDP or a world name, got {type(value).__name__}")
        return value

    world = as_world(world)
    changes = sorted((int(n), as_world(w)) for n, w in dict(world_changes or {}).items())
    for n, new in changes:
        if n < 0 or (new.n_actions, new.n_observations) != (world.n_actions, world.n_observations):
            raise ValueError(f"bad world change at {n}: same actions/observations, n >= 0")
    for name, value in (
        ("budget", budget),
        ("eval_every", eval_every),
        ("first_batch", first_batch),
        ("batch", batch),
        ("n_eval", n_eval),
    ):
        if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
            raise ValueError(f"{name} must be a positive integer, got {value!r}")
    if (world.n_actions, world.n_observations) != (learner.n_actions, learner.n_observations):
        raise ValueError("the learner's n_actions/n_observations do not match the world")
    ss = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
    sample_ss, eval_ss, learner_ss = ss.spawn(3)
    if learner.random_state is None and not hasattr(learner, "tpsr_"):
        learner.random_state = int(learner_ss.generate_state(1)[0])
    sample_rng = np.random.default_rng(sample_ss)

    points: list[LearningPoint] = []
    n_done = 0
    next_eval = int(eval_every)
    sampling = learning = 0.0
    while n_done < budget:
        while changes and changes[0][0] <= n_done:
            world = changes.pop(0)[1]
        size = min(first_batch if n_done == 0 else batch, budget - n_done)
        t0 = time.perf_counter()
        if n_done == 0 and first_sampler is not None:
            new = first_sampler(world, size, sample_rng)
        else:
            new = learner.sample(world, size, sample_rng)
        t1 = time.perf_counter()
        learner.partial_fit(new)
        sampling += t1 - t0
        learning += time.perf_counter() - t1
        n_done += size
        success = None
        if n_done >= next_eval or n_done >= budget:
            t1 = time.perf_counter()
            learner.plan()
            learning += time.perf_counter() - t1
            if timings is not None:
                timings.append((sampling, learning))
            eval_rng = np.random.default_rng(eval_ss.spawn(1)[0])
            success = learner.success_rate(world, n_eval, eval_rng)
            points.append((n_done, success))
            while next_eval <= n_done:
                next_eval += int(eval_every)
        if callback is not None:
            callback(learner, n_done, success)
    return points

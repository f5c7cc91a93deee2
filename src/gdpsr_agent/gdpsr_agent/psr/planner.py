"""Point-based value iteration in a learned PSR's own state space, and acting on its plan.

A PSR's finite-horizon value function is piecewise linear and convex in its state (James,
Wessling and Vlassis, 2007): ``V_h(b) = max_α α · b``. :func:`plan_alpha` backs up
α-vectors through the learned operators on a set of states the data visits (Pineau, Gordon
and Thrun's PBVI; Boots, Siddiqi and Gordon plan the same way in a learned PSR): for every point
``b`` and action ``a``,

    α_{a,b} = r_a + γ Σ_{y not terminal} B_ayᵀ argmax_{α ∈ Γ_{h-1}} α · B_ay b,

with the expected reward ``r_a · b`` and the predictions themselves from the model: the value of
an outcome that ends the episode is its reward alone. :class:`PSRPolicy` is the plan frozen with
its model, as the agent's session and the runner act on it; :class:`PSRStates` filters many
lockstep episodes. Numpy only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gdpsr_agent.acting.installed import InstalledPolicy, sticky_ties
from gdpsr_agent.psr.model import PredictiveState
from gdpsr_agent.suffix.model import START, SuffixModel

__all__ = ["AlphaPlan", "GatedStates", "GuidedPSRPolicy", "PSRPolicy", "PSRStates", "plan_alpha"]


@dataclass(frozen=True)
class AlphaPlan:
    """Action values as α-vectors: ``Q_h(b, a) = max_m alphas[h, a, m] · b``.

    Attributes
    ----------
    alphas : numpy.ndarray
        ``(horizon + 1, A, M, k)``; ``alphas[0] = 0`` (no step left).
    horizon : int

    """

    alphas: np.ndarray
    horizon: int

    def values(self, states: np.ndarray, steps_taken: int) -> np.ndarray:
        """``(N, A)`` action values of states ``(N, k)`` after ``steps_taken`` steps."""
        h = min(max(self.horizon - int(steps_taken), 0), self.horizon)
        return np.einsum("amk,nk->nam", self.alphas[h], np.atleast_2d(states)).max(axis=2)


def plan_alpha(
    model: PredictiveState, points: np.ndarray, horizon: int, gamma: float = 0.95
) -> AlphaPlan:
    """Point-based value iteration on ``model`` over ``points`` ``(M, k)``, ``horizon`` steps."""
    points = np.atleast_2d(np.asarray(points, dtype=np.float64))
    if points.ndim != 2 or points.shape[1] != model.k or points.shape[0] < 1:
        raise ValueError(f"points must have shape (M, {model.k}), got {points.shape}")
    horizon = int(horizon)
    if horizon < 1:
        raise ValueError(f"horizon must be >= 1, got {horizon}")
    B = model.B[:, : model.n_observations]  # the outcomes the episode goes on after
    A, M, k = model.n_actions, points.shape[0], model.k
    alphas = np.zeros((horizon + 1, A, M, k))
    n_o = B.shape[1]
    # (M, A, O, k): the unnormalised successors of every point, as rows
    Bb = (points @ B.reshape(A * n_o * k, k).T).reshape(M, A, n_o, k)
    flat = Bb.reshape(M * A * n_o, k)
    # Bᵀ per (a, o), to back the chosen vectors up: (A, O, k, k) with [a, o] = B_aoᵀ
    Bt = np.ascontiguousarray(B.transpose(0, 1, 3, 2))
    gamma_prev = np.zeros((1, k))
    for h in range(1, horizon + 1):
        best = (flat @ gamma_prev.T).argmax(axis=1).reshape(M, A, n_o)
        chosen = gamma_prev[best]  # (M, A, O, k)
        # Σ_o B_aoᵀ α_(m, a, o) for every point and action
        back = np.einsum("aoij,maoj->mai", Bt, chosen, optimize=True)
        alpha = model.r[None] + float(gamma) * back
        alphas[h] = alpha.transpose(1, 0, 2)
        q = np.einsum("mak,mk->ma", alpha, points)
        gamma_prev = np.unique(alpha[np.arange(M), q.argmax(axis=1)], axis=0)
    return AlphaPlan(alphas, horizon)


@dataclass(frozen=True, eq=False)
class PSRPolicy(InstalledPolicy):
    """A learned PSR and the α-vector plan on its states, learned at one iteration."""

    model: PredictiveState
    plan: AlphaPlan
    iteration: int = 0
    n_trajectories: int = 0
    sticky: bool = False

    @property
    def n_actions(self) -> int:
        """Actions of the model."""
        return self.model.n_actions

    @property
    def n_observations(self) -> int:
        """Observations of the model."""
        return self.model.n_observations

    def start(self) -> np.ndarray:
        """The model's initial state."""
        return np.array(self.model.b1, dtype=np.float64)

    def step(self, state: np.ndarray, action: int, observation: int, terminal: bool):
        """One filter update with the step's outcome (a normaliser fault keeps the state)."""
        outcome = int(observation) + (self.n_observations if terminal else 0)
        return self.model.update(state, action, outcome)

    def values(self, state: np.ndarray, steps_taken: int, explore: bool = False) -> np.ndarray:
        """The plan's action values at the state."""
        return self.plan.values(state[None], steps_taken)[0]

    def features(self, state: np.ndarray) -> np.ndarray:
        """The predictive state itself."""
        return np.array(state, dtype=np.float64)


class PSRStates:
    """Filtered states of ``n`` lockstep episodes and their values under a :class:`PSRPolicy`.

    With ``sticky``, exact ties are broken towards each episode's previous action (see
    :func:`~gdpsr_agent.acting.installed.sticky_ties`).
    """

    def __init__(self, policy: PSRPolicy, sticky: bool = False) -> None:
        self.policy = policy
        self.sticky = bool(sticky)
        self.states: np.ndarray | None = None
        self.previous: np.ndarray | None = None

    def start(self, n: int) -> None:
        """Every episode starts at ``b1``."""
        self.states = np.tile(self.policy.model.b1, (n, 1))
        self.previous = np.full(n, -1, dtype=np.int64)

    def q_values(self, idx: np.ndarray, steps_taken: int) -> np.ndarray:
        """The plan's values of the running episodes."""
        q = self.policy.plan.values(self.states[idx], steps_taken)
        if self.sticky:
            sticky_ties(q, self.previous[idx])
        return q

    def advance(self, idx, steps_taken, actions, observations, terminal) -> None:
        """Filter one more step of episodes ``idx``."""
        t = int(steps_taken) - 1
        model = self.policy.model
        a = actions[idx, t]
        y = observations[idx, t] + np.where(terminal[idx], model.n_observations, 0)
        new = np.einsum("nij,nj->ni", model.B[a, y], self.states[idx])
        norm = new @ model.b_inf
        ok = np.isfinite(norm) & (norm > 1e-12)
        self.states[idx] = np.where(ok[:, None], new / np.where(ok, norm, 1.0)[:, None],
                                    self.states[idx])  # fmt: skip
        self.previous[idx] = a


@dataclass(frozen=True, eq=False)
class GuidedPSRPolicy(InstalledPolicy):
    """A PSR policy whose behaviour is guided by a window model's plan.

    The greedy values (evaluation, the runner, the snapshot) are the PSR's; the behaviour's
    (``explore=True``) are the guide's, a suffix-model plan whose values stay exactly zero where
    it knows nothing, so the persistent walk keeps exploring there (see EXPERIMENTS.md, *A
    predictive state of the whole history*). With ``known`` the behaviour is gated instead: the
    PSR's own values while the episode's history is one the data holds, the guide's from the
    first step that leaves the data (its state there is the model's extrapolation). The state is
    the triple (PSR state, guide context, the history's tokens or None once it left the data);
    its features are the PSR state.

    Attributes
    ----------
    psr : PSRPolicy
        The greedy part.
    guide : InstalledPolicy
        The behaviour's plan (beyond the data, with ``known``).
    known : SuffixModel, optional
        The counts of the data's histories (contexts of the start token and each
        action-outcome pair, the last ``max_depth`` tokens); the data's are the nodes numbered
        below ``known_below``, so that the learner can go on counting into the same model.
    known_below : int
        Nodes counted when the policy was frozen.

    """

    psr: PSRPolicy
    guide: InstalledPolicy
    known: SuffixModel | None = None
    known_below: int = 0

    @property
    def iteration(self) -> int:  # type: ignore[override]
        """The PSR plan's iteration."""
        return self.psr.iteration

    @property
    def n_trajectories(self) -> int:  # type: ignore[override]
        """Trajectories of the PSR plan."""
        return self.psr.n_trajectories

    @property
    def sticky(self) -> bool:  # type: ignore[override]
        """The guide's tie-breaking."""
        return bool(self.guide.sticky)

    @property
    def n_actions(self) -> int:
        """Actions of the model."""
        return self.psr.n_actions

    @property
    def n_observations(self) -> int:
        """Observations of the model."""
        return self.psr.n_observations

    def start(self) -> tuple:
        """Both starts, and the start token's history."""
        return (self.psr.start(), self.guide.start(), self.start_history())

    def start_history(self) -> tuple | None:
        """An episode's first history, or None when the data holds none (or without ``known``)."""
        return self._held((START,))

    def _held(self, history: tuple | None) -> tuple | None:
        """``history`` if the data holds it (always None without ``known``)."""
        if history is None or self.known is None:
            return None
        node = self.known.index_.get(history)
        return history if node is not None and node < self.known_below else None

    def step(self, state: tuple, action: int, observation: int, terminal: bool):
        """Both updates and the history's; a fault is the PSR filter's."""
        b, fault = self.psr.step(state[0], action, observation, terminal)
        context, _ = self.guide.step(state[1], action, observation, terminal)
        return (b, context, self.step_history(state[2], action, observation, terminal)), fault

    def step_history(
        self, history: tuple | None, action: int, observation: int, terminal: bool
    ) -> tuple | None:
        """The history after one more step, or None once it is not one the data holds."""
        if history is None:
            return None
        counts = self.known
        return self._held(counts.push(history, action, counts.outcome(observation, terminal)))

    def values(self, state: tuple, steps_taken: int, explore: bool = False) -> np.ndarray:
        """The guide's values when exploring (beyond the data, with ``known``), else the PSR's."""
        if explore and state[2] is None:
            return self.guide.values(state[1], steps_taken, explore=True)
        return self.psr.values(state[0], steps_taken)

    def features(self, state: tuple) -> np.ndarray:
        """The PSR state."""
        return self.psr.features(state[0])


class GatedStates:
    """Lockstep episodes of a gated :class:`GuidedPSRPolicy`'s behaviour.

    The PSR's values (``PSRStates``) while an episode's history is one the data holds, the
    guide's (``guide_states``, tracking the guide's contexts) from its first step beyond.
    """

    def __init__(self, policy: GuidedPSRPolicy, guide_states, sticky: bool = False) -> None:
        if policy.known is None:
            raise ValueError("a gated behaviour needs the policy's known histories")
        self.policy = policy
        self.psr = PSRStates(policy.psr, sticky=sticky)
        self.guide = guide_states
        self.histories: list[tuple | None] = []

    def start(self, n: int) -> None:
        """Every episode starts at the start token, which the data holds once it holds any."""
        self.psr.start(n)
        self.guide.start(n)
        self.histories = [self.policy.start_history()] * int(n)

    def q_values(self, idx: np.ndarray, steps_taken: int) -> np.ndarray:
        """The PSR's values where the history is held, the guide's elsewhere."""
        held = np.fromiter((self.histories[i] is not None for i in idx), bool, len(idx))
        q = self.guide.q_values(idx, steps_taken)
        if held.any():
            q[held] = self.psr.q_values(idx[held], steps_taken)
        return q

    def advance(self, idx, steps_taken, actions, observations, terminal) -> None:
        """Both trackers one more step, and the histories still in the data."""
        self.psr.advance(idx, steps_taken, actions, observations, terminal)
        self.guide.advance(idx, steps_taken, actions, observations, terminal)
        t = int(steps_taken) - 1
        policy = self.policy
        for i in idx:
            if self.histories[i] is not None:
                self.histories[i] = policy.step_history(
                    self.histories[i], actions[i, t], observations[i, t], bool(terminal[i])
                )

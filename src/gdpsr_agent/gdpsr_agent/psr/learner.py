"""A predictive state of the whole history, planned in its own state space.

:class:`PSRLearner` keeps the paper's loop (relearn and replan after every batch, ε-greedy
behaviour, the best policy always at hand) with a transformed PSR that is a valid predictive
model and remembers: every batch is counted into a suffix model whose contexts are whole
histories (relearn); once the data has grown by ``refit_growth`` since the last estimate, a
plan estimates the PSR spectrally from its smoothed predictions
(:func:`~gdpsr_agent.psr.model.spectral_psr`), filters the stored trajectories with it and
runs point-based value iteration on the states they visit
(:func:`~gdpsr_agent.psr.planner.plan_alpha`). Before the first plan, and wherever the plan's
values tie, behaviour is the suffix learner's persistent random walk.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from gdpsr_agent.learner import Learner, Param
from gdpsr_agent.psr.model import (
    PredictiveState,
    frequent_tests,
    heldout_loglik,
    refine,
    spectral_psr,
)
from gdpsr_agent.psr.planner import (
    AlphaPlan,
    GatedStates,
    GuidedPSRPolicy,
    PSRPolicy,
    PSRStates,
    plan_alpha,
)
from gdpsr_agent.suffix.learner import SuffixLearner
from gdpsr_agent.suffix.model import SuffixModel
from gdpsr_agent.suffix.planner import SuffixPolicy, SuffixStates, plan_values
from gdpsr_agent.trajectory import Trajectory, pack

__all__ = ["RANKS", "PSRLearner", "backup_points", "outcomes_of"]

#: The ranks the held-out likelihood chooses among (``rank=0``).
RANKS = (5, 10, 20, 30, 40)


def backup_points(
    model: PredictiveState, data: tuple[np.ndarray, ...], limit: int
) -> tuple[np.ndarray, int]:
    """At most ``limit`` states the data visit under ``model``, evenly spaced, and its faults.

    ``data``: :func:`outcomes_of` the trajectories. Evenly spaced over every state before and
    after each step, so the choice is deterministic.
    """
    actions, observations, lengths, last = data
    outcomes = observations + last * model.n_observations
    states, faults = model.filter_batch(actions, outcomes, lengths)
    visited = states[np.arange(states.shape[1])[None, :] <= lengths[:, None]]
    if visited.shape[0] > int(limit):
        visited = visited[np.linspace(0, visited.shape[0] - 1, int(limit)).astype(int)]
    return visited, int(faults)


def outcomes_of(trajectories: list[Trajectory]) -> tuple[np.ndarray, ...]:
    """Padded actions, observations, lengths, and 1 where an observation ended the episode."""
    actions, observations, _, lengths, terminal = pack(trajectories)
    last = np.zeros_like(observations)
    rows = np.flatnonzero(terminal & (lengths > 0))
    last[rows, lengths[rows] - 1] = 1
    return actions, observations, lengths, last


class PSRLearner(Learner):
    """Spectral PSR over whole histories plus point-based value iteration, learned online.

    Parameters: :attr:`parameters` (``max_depth`` and ``smoothing`` go to the
    :class:`~gdpsr_agent.suffix.model.SuffixModel` the predictions come from). Learning is
    deterministic given the trajectories (the held-out split and the backup points are fixed
    by their order); ``random_state`` seeds only the bootstrap replicates' weights
    (``explore="bootstrap"``). The agent node names its parameters ``psr_rank``,
    ``psr_max_depth``, ...

    Attributes
    ----------
    counts_ : SuffixModel
        The counts of every history (contexts up to ``max_depth`` tokens).
    model_ : PredictiveState
        The PSR of the last plan.
    plan_ : AlphaPlan
        The α-vectors of the last plan.
    n_points_ : int
        States the last plan backed up on.
    rank_ : int
        The rank in use (``rank``, or the one the held-out likelihood chose).
    rank_scores_ : dict of int to float
        Held-out log-likelihood of each rank tried at the last choice.
    estimated_at_ : int
        Trajectories the PSR in use was estimated on.
    n_estimates_ : int
        Estimates so far.
    replicas_ : list of SuffixModel
        The bootstrap replicates' counts (``explore="bootstrap"``; else empty).

    """

    kind = "psr"
    label = "spectral PSR + point-based value iteration"
    saved_counts = ("rank_", "ranked_at_", "bootstrap_seed_", "estimated_at_", "n_estimates_")
    parameters = (
        *Learner.COMMON[:4],
        Param("rank", 0, "Dimension k of the predictive state (0: chosen among RANKS by the "
              "held-out likelihood of a fifth of the trajectories, again each time the data "
              "doubles, never below the rank in use).", int, low=0, high=200,
              agent="psr_rank"),
        Param("max_depth", 16, "Longest history counted, in tokens (the start and each "
              "action-outcome pair): at least the step limit + 1 for a state of the whole "
              "history.", int, low=1, high=200, agent="psr_max_depth"),
        Param("smoothing", 4.0, "Dirichlet weight of a history's shorter suffix in its "
              "predictions (larger: trust long histories later).", float, low=0.0, high=1e6,
              low_open=True, agent="psr_smoothing"),
        Param("tests", 200, "Longer tests: the most frequent continuations of 2 to "
              "max_test action-outcome pairs in the data (0: one-step tests only).", int,
              low=0, high=100_000, agent="psr_tests"),
        Param("max_test", 10, "Longest test, in action-outcome pairs.", int, low=2, high=200,
              agent="psr_max_test"),
        Param("points", 300, "Most states the point-based backups run on.", int, low=1,
              high=100_000, agent="psr_points"),
        Param("explore", "psr", "What the behaviour acts on: psr (the PSR's own values), "
              "bootstrap (the plan of a PSR learned from a bootstrap replicate of the data, "
              "each trajectory counted a Poisson(1) number of times; a new replicate at each "
              "plan, in turn: a replicate that holds no reward plans nothing, and the "
              "persistent walk goes on), suffix (the plan of the suffix learner's window "
              "model, counted beside: its values stay zero where it knows nothing) or novelty "
              "(the PSR's own values while the episode's history is one the data holds, the "
              "window model's plan from its first step beyond). The greedy policy is the "
              "PSR's either way.", str,
              choices=("suffix", "psr", "bootstrap", "novelty"), agent="psr_explore"),
        Param("replicates", 4, "Bootstrap replicates counted beside (explore=bootstrap).",
              int, low=1, high=64, agent="psr_replicates"),
        Param("refit_growth", 0.1, "Re-estimate the PSR and re-solve its plan once the data "
              "has grown by this fraction since the last estimate (0: at every plan); the "
              "counts take every batch at once. An estimate costs time linear in the data, "
              "so the whole run's cost stays linear too.", float, low=0.0, high=10.0,
              agent="psr_refit_growth"),
        Param("refine_steps", 0, "Adam steps on the outcomes' log-likelihood from the "
              "spectral estimate, through the filter (0: none; it overfits, EXPERIMENTS.md).",
              int, low=0, high=10_000, agent="psr_refine_steps"),
        Param("refine_rate", 1e-4, "Step size of those Adam steps.", float, low=0.0,
              high=1.0, low_open=True, agent="psr_refine_rate"),
        Param("sticky", True, "Behaviour breaks exact ties towards the previous action (a "
              "persistent random walk where the plan knows nothing, e.g. before the first "
              "reward).", bool),
        Learner.COMMON[4],
        Learner.COMMON[5],
    )  # fmt: skip

    def _init_fitted(self) -> None:
        self.counts_ = SuffixModel(
            self.n_actions, self.n_observations, max_depth=self.max_depth,
            smoothing=self.smoothing,
        )  # fmt: skip
        self.counts_._initialise()
        # the guide of the behaviour: the suffix learner's model, at its default depth
        self.window_ = SuffixModel(
            self.n_actions, self.n_observations,
            max_depth=SuffixLearner.param("max_depth").default,
            smoothing=SuffixLearner.param("smoothing").default,
        )  # fmt: skip
        self.window_._initialise()
        self.replicas_ = [
            SuffixModel(self.n_actions, self.n_observations, max_depth=self.max_depth,
                        smoothing=self.smoothing)
            for _ in range(int(self.replicates) if self.explore == "bootstrap" else 0)
        ]  # fmt: skip
        for replica in self.replicas_:
            replica._initialise()
        # the replicates' weights of trajectory i come from (bootstrap_seed_, i): a recount
        # after a checkpoint draws them again
        self.bootstrap_seed_ = int(np.random.default_rng(self.random_state).integers(2**62))
        for name in ("model_", "plan_", "guide_"):
            if hasattr(self, name):
                delattr(self, name)
        self._policy: PSRPolicy | None = None
        self.rank_ = int(self.rank)  # 0: not chosen yet
        self.ranked_at_ = 0  # trajectories when the rank was last chosen
        self.rank_scores_: dict[int, float] = {}
        self.estimated_at_ = 0  # trajectories the model in use was estimated on
        self.n_estimates_ = 0

    def _choose_rank(self, learned: list[Trajectory]) -> int:
        """The rank of best held-out likelihood: fit on four fifths, score the fifth left."""
        # every fifth trajectory is held out: a deterministic split, so that a checkpoint's
        # learner chooses as the saved one did
        fit = [t for i, t in enumerate(learned) if i % 5 != 4]
        test = [t for i, t in enumerate(learned) if i % 5 == 4] or fit
        counts = SuffixModel(self.n_actions, self.n_observations, max_depth=self.max_depth,
                             smoothing=self.smoothing).fit(fit or test)  # fmt: skip
        actions, observations, lengths, last = outcomes_of(test)
        outcomes = observations + last * int(self.n_observations)
        tests = self._tests(fit)
        scores = {}
        # never below the rank in use: more data supports more dimensions, not fewer, and a
        # smaller rank chosen on a noisy score can lose the rare goal outcome's directions
        # (EXPERIMENTS.md, the collapses at 600)
        for k in [k for k in RANKS if k >= self.rank_] or [RANKS[-1]]:
            model = spectral_psr(counts, k, tests)
            if model.k < k:  # fewer tests or histories than k: no larger rank exists
                scores[model.k] = heldout_loglik(model, actions, outcomes, lengths)
                break
            scores[k] = heldout_loglik(model, actions, outcomes, lengths)
        self.rank_scores_ = scores
        return max(scores, key=scores.get)

    def _tests(self, trajectories: list[Trajectory]) -> list[tuple[int, ...]]:
        return frequent_tests(
            trajectories, int(self.n_observations), int(self.tests), int(self.max_test)
        )

    def _relearn(self, batch: list[Trajectory]) -> None:
        self._count(batch, self.n_learned_)

    def _count(self, batch: list[Trajectory], first: int) -> None:
        """Count ``batch``, trajectories ``first, first + 1, ...`` of the data."""
        self.counts_.partial_fit(batch)
        if self._guided:
            self.window_.partial_fit(batch)
        if self.replicas_:
            weights = np.array([
                np.random.default_rng([self.bootstrap_seed_, first + i]).poisson(
                    1.0, len(self.replicas_))
                for i in range(len(batch))
            ]).reshape(len(batch), len(self.replicas_))  # fmt: skip
            for r, replica in enumerate(self.replicas_):
                replica.partial_fit(batch, weights[:, r])

    def _replan(self) -> dict[str, float]:
        learned = self.trajectories_[: self.n_learned_]  # (a restored learner has pending ones)
        self._plan_window()
        if self.is_planned and len(learned) < (1.0 + self.refit_growth) * self.estimated_at_:
            return {}  # too little new data: the model and its plan stay (``refit_growth``)
        self._estimate(learned)
        return {}

    @property
    def _guided(self) -> bool:
        """Whether the behaviour acts on the window model's plan (somewhere)."""
        return self.explore in ("suffix", "novelty")

    def _plan_window(self) -> None:
        """The guide's plan on every count, as the suffix learner replans at every batch.

        Cheap (exact value iteration on a depth-3 window); kept in step with ``window_``,
        whose states are those of the guide's policy.
        """
        if self._guided and self.window_.n_trajectories_:
            horizon = max(int(self.window_.max_length_), 1)
            self.window_plan_ = plan_values(self.window_, horizon, gamma=float(self.gamma))

    def _estimate(self, learned: list[Trajectory]) -> None:
        """The PSR of the counts (``learned`` counted), its plan, and the guide's."""
        n = len(learned)
        if not self.rank and (not self.rank_ or n >= 2 * self.ranked_at_):
            self.rank_, self.ranked_at_ = self._choose_rank(learned), n
        tests, data = self._tests(learned), outcomes_of(learned)
        horizon = max(int(self.counts_.max_length_), 1)
        self.model_, self.plan_, self.n_points_, self.n_faults_ = self._solve(
            self.counts_, tests, data, horizon
        )
        if self.replicas_:  # this estimate's replicate, in turn
            replica = self.replicas_[int(self.n_estimates_) % len(self.replicas_)]
            self.guide_ = None
            if replica.n_trajectories_:
                model, plan, _, _ = self._solve(replica, tests, data, horizon)
                self.guide_ = PSRPolicy(model, plan, int(self.n_estimates_), n,
                                        bool(self.sticky))  # fmt: skip
        self.n_estimates_ += 1
        self.estimated_at_ = n

    def _solve(
        self, counts: SuffixModel, tests: list, data: tuple[np.ndarray, ...], horizon: int
    ) -> tuple[PredictiveState, AlphaPlan, int, int]:
        """The PSR of ``counts`` and its plan on (at most ``points``) states the data visits.

        ``data``: :func:`outcomes_of` the learned trajectories. Returns the model, the plan,
        the number of points and the filter's faults.
        """
        model = spectral_psr(counts, int(self.rank_), tests)
        if self.refine_steps:
            actions, observations, lengths, last = data
            outcomes = observations + last * int(self.n_observations)
            model = refine(model, actions, outcomes, lengths, int(self.refine_steps),
                           float(self.refine_rate))  # fmt: skip
        visited, faults = backup_points(model, data, int(self.points))
        plan = plan_alpha(model, visited, horizon, gamma=float(self.gamma))
        return model, plan, int(visited.shape[0]), faults

    @property
    def is_planned(self) -> bool:
        """Whether a plan is available."""
        return hasattr(self, "plan_")

    # ------------------------------------------------------------------------ acting
    def installed_policy(self) -> GuidedPSRPolicy | PSRPolicy | SuffixPolicy | None:
        """The last plan, frozen; before it, with ``sticky``, the blank persistent walk."""
        if not self.is_initialised:
            self._initialise()
        if not self.is_planned:
            if not self.sticky:
                return None
            return SuffixPolicy.blank(int(self.n_actions), int(self.n_observations), 1, True)
        policy = self._policy
        if policy is None or policy.iteration != self.n_plans_:
            policy = PSRPolicy(
                self.model_, self.plan_, int(self.n_plans_), int(self.n_learned_),
                bool(self.sticky),
            )  # fmt: skip
            if self._guided:
                guide = SuffixPolicy.from_plan(
                    self.window_, self.window_plan_, self.n_plans_, self.n_learned_,
                    bool(self.sticky),
                )  # fmt: skip
                gate = {}
                if self.explore == "novelty":  # the counts' histories, as they are now
                    gate = {"known": self.counts_, "known_below": self.counts_.n_nodes_}
                policy = GuidedPSRPolicy(policy, guide, **gate)
            elif self.explore == "bootstrap":
                guide = self.guide_ or SuffixPolicy.blank(
                    int(self.n_actions), int(self.n_observations), 1, bool(self.sticky)
                )
                policy = GuidedPSRPolicy(policy, guide)
            self._policy = policy
        return policy

    def episode_states(self, explore: bool = False) -> PSRStates | SuffixStates | GatedStates:
        """Filtered states of lockstep episodes (sticky ties while exploring)."""
        policy = self.installed_policy()
        if not self.is_planned:
            blank = policy or SuffixPolicy.blank(int(self.n_actions), int(self.n_observations), 1)
            return SuffixStates(blank, sticky=bool(self.sticky))
        if isinstance(policy, GuidedPSRPolicy):
            if explore and policy.known is not None:
                guide = SuffixStates(policy.guide, sticky=bool(self.sticky))
                return GatedStates(policy, guide, sticky=bool(self.sticky))
            if explore and isinstance(policy.guide, PSRPolicy):
                return PSRStates(policy.guide, sticky=bool(self.sticky))
            if explore:
                return SuffixStates(policy.guide, sticky=bool(self.sticky))
            policy = policy.psr
        return PSRStates(policy, sticky=explore and bool(self.sticky))

    def status_fields(self) -> dict[str, Any]:
        """The base fields, the state's dimension and the leading singular values."""
        out = {**super().status_fields(), "rank": int(self.rank or 0)}
        if self.is_planned:
            out["rank"] = int(self.model_.k)
            out["singular_values"] = [float(v) for v in self.model_.singular_values]
            out["filter_faults"] = int(self.n_faults_)
        return out

    def plan_summary(self) -> str:
        """The state's size and the plan's."""
        return f"rank {self.model_.k}, {self.counts_.n_nodes_} histories, {self.n_points_} points"

    # ------------------------------------------------------------------------ saving
    def _restore_fitted(self, arrays: Mapping[str, np.ndarray], counts: dict[str, int]) -> None:
        """Recount the learned trajectories and re-solve their plan (both deterministic)."""
        super()._restore_fitted(arrays, counts)  # the rank, the last estimate's size and turn
        learned = self.trajectories_[: self.n_learned_]
        first = min(int(self.estimated_at_), len(learned)) if self.n_plans_ > 0 else 0
        # the model in use was estimated on the first estimated_at_ trajectories: count them,
        # estimate again (as that estimate's turn), then count the rest
        self._count(learned[:first], 0)
        if first > 0:
            self.n_estimates_ -= 1
            self._estimate(learned[:first])
        self._count(learned[first:], first)
        if self.n_plans_ > 0:
            self._plan_window()

"""A variable-order Markov predictive model of action-outcome histories, and planning on it.

:class:`SuffixModel` predicts the next *outcome* of an action from the recent history: the
outcome is the observation, marked terminal when the step ended the episode (so reaching the
goal is predicted like any observation, not censored). Its states are the nodes of a suffix
tree: every context of at most ``max_depth`` action-outcome pairs seen in the data, the start of
an episode being a token of its own, with predictions smoothed from each context towards its
one-shorter suffix (interpolated Dirichlet smoothing, as in variable-order Markov models and
PPM), so rarely seen long contexts borrow from well-seen short ones. A history's state is its
deepest context in the tree: the state update is deterministic, and the model is a proper
predictive model (non-negative predictions that sum to one at every history).

:func:`plan_values` solves the finite-horizon control problem on that model exactly, by value
iteration with expected backups over all nodes (every outcome weighted by its predicted
probability, not one sampled successor), optionally with a count-based exploration bonus
(optimism for rarely tried context-actions). :class:`SuffixStates` tracks the contexts of many
episodes for the lockstep sampler of :mod:`gdpsr_agent.loop`. Numpy only.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from gdpsr_agent.acting import InstalledPolicy, sticky_ties
from gdpsr_agent.trajectory import Trajectory

__all__ = [
    "SuffixModel", "SuffixPlan", "SuffixPolicy", "SuffixStates", "plan_values", "time_token",
]  # fmt: skip

#: Token of the start of an episode (pairs are non-negative integers).
START = -1


def time_token(step: int) -> int:
    """The token of step number ``step`` (0-based) of an episode (below :data:`START`)."""
    return -2 - int(step)


_ROOT_PSEUDOCOUNT = 1e-3


def _positive_int(value, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")
    return int(value)


class SuffixModel:
    """Variable-order Markov model of outcomes given action-outcome histories.

    Parameters
    ----------
    n_actions, n_observations : int
        Alphabet sizes. Outcomes are ``o`` (the episode goes on) and ``n_observations + o``
        (the step entered a terminal state).
    max_depth : int, default=3
        Longest context, in tokens (action-outcome pairs and the start token).
    smoothing : float, default=4.0
        Dirichlet weight ``alpha`` of the shorter context:
        ``p(y | c, a) = (N(c, a, y) + alpha p(y | c', a)) / (N(c, a) + alpha)`` with ``c'`` the
        context ``c`` without its oldest token. Larger values trust long contexts later.
    timed : bool, default=False
        Also count every full context stamped with the step number ``t`` of the episode (a
        token older than all others, so it is the first detail smoothing drops): a
        finite-horizon problem from a fixed start is not stationary, and the step number
        tells apart places whose recent pairs look alike.
    min_count : int, default=1
        A context is a state only once it has been seen this many times (its outcomes are
        counted from the first time, and it smooths the predictions of longer contexts
        before it is a state). Rare long contexts then do not split the states, so contexts
        can be longer (as probabilistic suffix trees grow only where the data support it).

    Attributes
    ----------
    n_nodes_ : int
        Contexts in the tree (the empty context is node 0).
    counts_ : numpy.ndarray
        ``(n_nodes_, A, Y)`` outcome counts per context and action.
    reward_sums_ : numpy.ndarray
        ``(n_nodes_, A, Y)`` sum of the rewards received with those outcomes.
    n_trajectories_ : int
        Trajectories counted.
    max_length_ : int
        Longest trajectory counted.

    """

    def __init__(
        self,
        n_actions: int,
        n_observations: int,
        max_depth: int = 3,
        smoothing: float = 4.0,
        timed: bool = False,
        min_count: int = 1,
    ) -> None:
        self.n_actions = n_actions
        self.n_observations = n_observations
        self.max_depth = max_depth
        self.smoothing = smoothing
        self.timed = timed
        self.min_count = min_count

    # ---------------------------------------------------------------------------- helpers
    @property
    def n_outcomes(self) -> int:
        """Outcome alphabet size ``Y = 2 n_observations``."""
        return 2 * int(self.n_observations)

    def outcome(self, observation: int, terminal: bool) -> int:
        """The outcome symbol of an observation received with or without termination."""
        return int(observation) + (int(self.n_observations) if terminal else 0)

    def token(self, action: int, outcome: int) -> int:
        """The context token of one action-outcome pair."""
        return int(action) * self.n_outcomes + int(outcome)

    def push(self, context: tuple, action: int, outcome: int) -> tuple:
        """The context after one more pair (the oldest tokens beyond ``max_depth`` dropped)."""
        return (*context, self.token(action, outcome))[-int(self.max_depth) :]

    def _validate(self) -> None:
        _positive_int(self.n_actions, "n_actions")
        _positive_int(self.n_observations, "n_observations")
        _positive_int(self.max_depth, "max_depth")
        _positive_int(self.min_count, "min_count")
        smoothing = float(self.smoothing)
        if not np.isfinite(smoothing) or smoothing <= 0:
            raise ValueError(f"smoothing must be a positive number, got {self.smoothing!r}")

    def _initialise(self) -> None:
        self._validate()
        self.index_: dict[tuple, int] = {(): 0}
        self.keys_: list[tuple] = [()]
        shape = (64, int(self.n_actions), self.n_outcomes)
        self._counts = np.zeros(shape)
        self._rewards = np.zeros(shape)
        self.n_trajectories_ = 0
        self.max_length_ = 0

    def _node(self, key: tuple) -> int:
        i = self.index_.get(key)
        if i is None:
            i = len(self.keys_)
            if i == self._counts.shape[0]:  # grow by doubling: amortised O(1) per node
                self._counts = np.concatenate([self._counts, np.zeros_like(self._counts)])
                self._rewards = np.concatenate([self._rewards, np.zeros_like(self._rewards)])
            self.index_[key] = i
            self.keys_.append(key)
        return i

    @property
    def n_nodes_(self) -> int:
        """Contexts in the tree."""
        return len(self.keys_)

    @property
    def counts_(self) -> np.ndarray:
        """``(n_nodes_, A, Y)`` outcome counts."""
        return self._counts[: self.n_nodes_]

    @property
    def reward_sums_(self) -> np.ndarray:
        """``(n_nodes_, A, Y)`` reward sums."""
        return self._rewards[: self.n_nodes_]

    # ---------------------------------------------------------------------------- learning
    def partial_fit(self, trajectories: Sequence[Trajectory]) -> SuffixModel:
        """Count the outcomes of ``trajectories`` in every suffix of their contexts."""
        if not hasattr(self, "index_"):
            self._initialise()
        n_a, n_o = int(self.n_actions), int(self.n_observations)
        for i, tr in enumerate(trajectories):
            if not isinstance(tr, Trajectory):
                raise ValueError(f"item {i} is a {type(tr).__name__}, not a Trajectory")
            if len(tr) and (tr.actions.max() >= n_a or tr.observations.max() >= n_o):
                raise ValueError(f"trajectory {i} has an action or observation out of range")
        for tr in trajectories:
            context: tuple = (START,)
            n = len(tr)
            for t in range(n):
                a = int(tr.actions[t])
                y = self.outcome(tr.observations[t], tr.terminal and t == n - 1)
                r = float(tr.rewards[t])
                for k in range(len(context) + 1):
                    node = self._node(context[len(context) - k :])
                    self._counts[node, a, y] += 1.0
                    self._rewards[node, a, y] += r
                if self.timed:
                    node = self._node((time_token(t), *context))
                    self._counts[node, a, y] += 1.0
                    self._rewards[node, a, y] += r
                context = self.push(context, a, y)
            self.n_trajectories_ += 1
            self.max_length_ = max(self.max_length_, n)
        return self

    def fit(self, trajectories: Sequence[Trajectory]) -> SuffixModel:
        """Forget everything, then count ``trajectories``."""
        self._initialise()
        return self.partial_fit(trajectories)

    # ---------------------------------------------------------------------------- prediction
    def active(self) -> np.ndarray:
        """``(n_nodes_,)``: which nodes are states (seen at least ``min_count`` times).

        A context is seen at least as often as any longer one ending with it, so the states
        are closed under suffixes; the empty context always is one.
        """
        seen = self.counts_.sum(axis=(1, 2)) >= int(self.min_count)
        seen[0] = True
        return seen

    def node(self, context: tuple, step: int | None = None) -> int:
        """The deepest state of the tree that is a suffix of ``context``.

        With ``timed`` and the episode's ``step`` given, the step-stamped context is tried
        first.
        """
        if not hasattr(self, "index_"):
            raise ValueError("not fitted: call fit / partial_fit first")
        index, active = self.index_, self.active()
        if self.timed and step is not None:
            i = index.get((time_token(step), *context))
            if i is not None and active[i]:
                return i
        for k in range(len(context), 0, -1):
            i = index.get(context[len(context) - k :])
            if i is not None and active[i]:
                return i
        return 0

    def timed_nodes(self, horizon: int) -> np.ndarray:
        """``(horizon + 1, n_nodes_)``: the step-``t`` stamped node of each plain node.

        Row ``t`` maps a node to its stamped version at step ``t`` where the tree has one and
        to itself elsewhere (all rows are the identity unless ``timed``).
        """
        table = np.tile(np.arange(self.n_nodes_, dtype=np.int64), (int(horizon) + 1, 1))
        if self.timed:
            index, active = self.index_, self.active()
            for i, key in enumerate(self.keys_):
                if key and key[0] <= time_token(0) and active[i]:
                    t = time_token(0) - key[0]
                    if t <= horizon:
                        table[t, index[key[1:]]] = i
        return table

    def depths(self) -> np.ndarray:
        """``(n_nodes_,)`` context length of every node."""
        return np.fromiter((len(k) for k in self.keys_), dtype=np.int64, count=self.n_nodes_)

    def parents(self) -> np.ndarray:
        """``(n_nodes_,)`` node of each context without its oldest token (the root: itself)."""
        index = self.index_
        return np.fromiter(
            (index[k[1:]] if k else 0 for k in self.keys_), dtype=np.int64, count=self.n_nodes_
        )

    def predictions(self) -> tuple[np.ndarray, np.ndarray]:
        """Smoothed outcome probabilities and expected rewards of every node.

        Returns
        -------
        probabilities : numpy.ndarray
            ``(n_nodes_, A, Y)``; every ``[node, a]`` row sums to one.
        rewards : numpy.ndarray
            ``(n_nodes_, A, Y)`` mean reward received with each outcome (the shorter
            context's where this one never saw it).

        """
        N, S = self.counts_, self.reward_sums_
        depth, parent = self.depths(), self.parents()
        Y = self.n_outcomes
        alpha = float(self.smoothing)
        P = np.empty_like(N)
        R = np.empty_like(N)
        root = N[0]
        total = root.sum(axis=1, keepdims=True)
        P[0] = (root + _ROOT_PSEUDOCOUNT) / (total + _ROOT_PSEUDOCOUNT * Y)
        R[0] = np.where(root > 0, S[0] / np.maximum(root, 1.0), 0.0)
        for d in range(1, int(depth.max()) + 1):  # parents are one level up: done already
            nodes = np.flatnonzero(depth == d)
            n, par = N[nodes], parent[nodes]
            total = n.sum(axis=2, keepdims=True)
            P[nodes] = (n + alpha * P[par]) / (total + alpha)
            R[nodes] = np.where(n > 0, S[nodes] / np.maximum(n, 1.0), R[par])
        return P, R

    def successors(self, outcomes: np.ndarray) -> np.ndarray:
        """``(n_nodes_, A, len(outcomes))`` state after each action and outcome.

        The successor of a node depends only on its newest ``max_depth - 1`` tokens, so it is
        computed once per node of at most that depth, shortest first: the deepest state of
        ``key + pair`` is that node if it is a state, else the successor of ``key[1:]``. Level
        by level, as array operations: a node's row starts as its suffix's and its children
        that are states overwrite their entries.
        """
        outcomes = np.asarray(outcomes, dtype=np.int64)
        A, K, Y = int(self.n_actions), int(self.max_depth), self.n_outcomes
        index, keys = self.index_, self.keys_
        n = self.n_nodes_
        active = self.active()
        depth = self.depths()
        plain = np.fromiter((not k or k[0] > time_token(0) for k in keys), dtype=bool, count=n)
        # (a step-stamped node's prefix is not a node: only plain nodes' are used)
        suffix = np.fromiter((index.get(k[1:], 0) for k in keys), dtype=np.int64, count=n)
        prefix = np.fromiter((index.get(k[:-1], -1) for k in keys), dtype=np.int64, count=n)
        last = np.fromiter((k[-1] if k else -1 for k in keys), dtype=np.int64, count=n)
        column = np.full(Y, -1, dtype=np.int64)
        column[outcomes] = np.arange(outcomes.size)
        pair = last >= 0
        j = np.where(pair, column[np.where(pair, last % Y, 0)], -1)
        # the children that are states and can be reached by a pair this table has a column for
        child = plain & pair & active & (j >= 0) & (depth >= 1)
        table = np.zeros((n, A, outcomes.size), dtype=np.int64)
        for d in range(K):
            level = np.flatnonzero(plain & (depth == d))
            if level.size == 0:
                break
            if d:
                table[level] = table[suffix[level]]
            kids = np.flatnonzero(child & (depth == d + 1))
            table[prefix[kids], last[kids] // Y, j[kids]] = kids
        stamped = time_token(0)

        def tail(k: tuple) -> int:
            if k and k[0] <= stamped:  # a step-stamped context moves on like its plain one
                k = k[1:]
            # the newest K - 1 tokens (all of a shorter context)
            return index[k[max(len(k) - (K - 1), 0) :]] if K > 1 and k else 0

        tails = np.fromiter((tail(k) for k in keys), dtype=np.int64, count=self.n_nodes_)
        return table[tails]


@dataclass(frozen=True)
class SuffixPlan:
    """Finite-horizon action values on a :class:`SuffixModel`'s nodes.

    Attributes
    ----------
    q : numpy.ndarray
        ``(horizon + 1, n_nodes, A)``: ``q[h, node, a]`` with ``h`` steps left (``q[0] = 0``).
    q_explore : numpy.ndarray
        The same with the exploration bonus (equal to ``q`` without one).
    horizon : int

    """

    q: np.ndarray
    q_explore: np.ndarray
    horizon: int

    def values(self, nodes: np.ndarray, steps_taken: int, explore: bool = False) -> np.ndarray:
        """``(len(nodes), A)`` action values after ``steps_taken`` steps of an episode."""
        h = min(max(self.horizon - int(steps_taken), 0), self.horizon)
        table = self.q_explore if explore else self.q
        return table[h, np.asarray(nodes, dtype=np.int64)]


def plan_values(
    model: SuffixModel, horizon: int, gamma: float = 0.95, bonus: float = 0.0
) -> SuffixPlan:
    """Finite-horizon value iteration with expected backups on the model's nodes.

    ``Q_h(c, a) = sum_y p(y | c, a) [r(c, a, y) + gamma [y not terminal] max_a' Q_{h-1}(c', a')]``
    with ``c'`` the successor node. With ``bonus > 0`` a second table adds
    ``bonus * r_scale / sqrt(N(c, a) + 1)`` to every backup (``r_scale``: the largest reward
    magnitude seen, 1 before any), optimism that steers behaviour towards rarely tried
    context-actions and fades as they are tried.

    Parameters
    ----------
    model : SuffixModel
        A fitted model.
    horizon : int
        Steps per episode.
    gamma : float, default=0.95
        Discount factor, in ``[0, 1]``.
    bonus : float, default=0.0
        Weight of the exploration bonus (non-negative).

    Returns
    -------
    SuffixPlan

    """
    horizon = _positive_int(horizon, "horizon")
    gamma = float(gamma)
    if not 0.0 <= gamma <= 1.0:
        raise ValueError(f"gamma must lie in [0, 1], got {gamma}")
    bonus = float(bonus)
    if not np.isfinite(bonus) or bonus < 0:
        raise ValueError(f"bonus must be a non-negative number, got {bonus}")
    P, R = model.predictions()
    N = model.counts_
    n_obs = int(model.n_observations)
    seen = np.flatnonzero(N[0].sum(axis=0) > 0)  # outcomes never seen anywhere cannot occur
    n_nodes, A = N.shape[0], N.shape[1]
    q = np.zeros((horizon + 1, n_nodes, A))
    if seen.size == 0:
        return SuffixPlan(q, q.copy(), horizon)
    succ = model.successors(seen)
    P = P[:, :, seen]
    P = P / P.sum(axis=2, keepdims=True)
    R = R[:, :, seen]
    go_on = gamma * (seen < n_obs)  # a terminal outcome ends the episode
    scale = float(np.abs(model.reward_sums_ / np.maximum(N, 1.0)).max()) or 1.0
    extra = bonus * scale / np.sqrt(N.sum(axis=2) + 1.0) if bonus > 0 else None
    q_explore = np.zeros_like(q) if extra is not None else q
    stamped = model.timed_nodes(horizon) if model.timed else None
    v = np.zeros(n_nodes)
    v_explore = np.zeros(n_nodes)
    for h in range(1, horizon + 1):
        # h steps left: this is step horizon - h, its successors are at the next step
        nxt = succ if stamped is None else stamped[horizon - h + 1][succ]
        q[h] = np.einsum("nay,nay->na", P, R + go_on * v[nxt])
        v = q[h].max(axis=1)
        if extra is not None:
            q_explore[h] = np.einsum("nay,nay->na", P, R + go_on * v_explore[nxt]) + extra
            v_explore = q_explore[h].max(axis=1)
    return SuffixPlan(q, q_explore, horizon)


@dataclass(frozen=True, eq=False)
class SuffixPolicy(InstalledPolicy):
    """A plan frozen with the contexts it was made on: what acting needs, and nothing else.

    The model goes on counting (new contexts get new nodes) while episodes act on the policy
    installed, so the policy keeps its own copy of the context table: a context is looked up
    exactly as :meth:`SuffixModel.node` looked it up when the plan was made.

    Parameters
    ----------
    contexts : tuple of tuple of int
        The context of every node, in node order (node 0 is the empty context).
    plan : SuffixPlan
        Values of those nodes.
    n_observations, max_depth : int
        Of the model.
    timed : bool
        Whether the model has step-stamped contexts.
    iteration, n_trajectories : int
        Learning iteration and trajectories behind the plan (0 and 0: the blank policy of
        :meth:`blank`, values all zero).
    sticky : bool
        Behaviour breaks exact ties towards the previous action.

    """

    contexts: tuple
    plan: SuffixPlan
    n_observations: int
    max_depth: int
    timed: bool = False
    iteration: int = 0
    n_trajectories: int = 0
    sticky: bool = False

    def __post_init__(self) -> None:
        object.__setattr__(self, "_index", {c: i for i, c in enumerate(self.contexts)})

    @classmethod
    def from_plan(
        cls, model: SuffixModel, plan: SuffixPlan, iteration: int, n_trajectories: int,
        sticky: bool = False,
    ) -> SuffixPolicy:  # fmt: skip
        """The policy of ``plan``, made on ``model`` as it is now (its states only)."""
        keep = np.flatnonzero(model.active())
        if keep.size < model.n_nodes_:
            plan = SuffixPlan(plan.q[:, keep], plan.q_explore[:, keep], plan.horizon)
        keys = model.keys_
        return cls(
            tuple(keys[i] for i in keep), plan, int(model.n_observations),
            int(model.max_depth), bool(model.timed), int(iteration), int(n_trajectories),
            bool(sticky),
        )  # fmt: skip

    @classmethod
    def blank(
        cls, n_actions: int, n_observations: int, max_depth: int, sticky: bool = False
    ) -> SuffixPolicy:
        """The policy before any plan: one empty context, every value zero."""
        q = np.zeros((2, 1, int(n_actions)))
        plan = SuffixPlan(q, q, 1)
        return cls(((),), plan, int(n_observations), int(max_depth), sticky=bool(sticky))

    @property
    def n_actions(self) -> int:
        """Actions of the model."""
        return int(self.plan.q.shape[2])

    def node(self, context: tuple, step: int | None = None) -> int:
        """The deepest known suffix of ``context`` (step-stamped first with ``timed``)."""
        index = self._index
        if self.timed and step is not None:
            i = index.get((time_token(step), *context))
            if i is not None:
                return i
        for k in range(len(context), 0, -1):
            i = index.get(context[len(context) - k :])
            if i is not None:
                return i
        return 0

    # ---- one episode (the InstalledPolicy interface) -----------------------------------------
    def start(self) -> tuple:
        """An episode starts at the start token."""
        return (START,)

    def step(self, state: tuple, action: int, observation: int, terminal: bool):
        """Push the step's action-outcome pair (never fails)."""
        n_o = int(self.n_observations)
        y = int(observation) + (n_o if terminal else 0)
        token = int(action) * 2 * n_o + y
        return (*state, token)[-int(self.max_depth) :], False

    def values(self, state: tuple, steps_taken: int, explore: bool = False) -> np.ndarray:
        """The plan's values at the context's node."""
        node = self.node(state, int(steps_taken))
        return self.plan.values(np.array([node]), steps_taken, explore)[0]

    def features(self, state: tuple) -> np.ndarray:
        """``[node]``: the index of the context's node in :attr:`contexts`."""
        return np.array([float(self.node(state))])


class SuffixStates:
    """Contexts of ``n`` lockstep episodes, and their action values under a policy.

    Implements the episode-state protocol of :func:`gdpsr_agent.loop.run_episodes`.

    Parameters
    ----------
    policy : SuffixPolicy
        The plan to act on (:meth:`SuffixPolicy.blank`: every value zero).
    explore : bool, default=False
        Use the plan's optimistic values.
    sticky : bool, default=False
        Break exact ties towards the episode's previous action (:func:`sticky_ties`).

    """

    def __init__(self, policy: SuffixPolicy, explore: bool = False, sticky: bool = False):
        self.policy = policy
        self.explore = explore
        self.sticky = sticky
        self.contexts: list[tuple] = []
        self.previous = np.zeros(0, dtype=np.int64)

    def start(self, n: int) -> None:
        """Every episode starts at the start token."""
        self.contexts = [self.policy.start()] * int(n)
        self.previous = np.full(int(n), -1, dtype=np.int64)

    def q_values(self, idx: np.ndarray, steps_taken: int) -> np.ndarray:
        """The plan's values at the episodes' nodes."""
        step = int(steps_taken)
        policy = self.policy
        nodes = np.fromiter(
            (policy.node(self.contexts[i], step) for i in idx), dtype=np.int64, count=len(idx)
        )
        q = policy.plan.values(nodes, steps_taken, self.explore)
        if self.sticky:
            sticky_ties(q, self.previous[idx])
        return q

    def advance(self, idx, steps_taken, actions, observations, terminal) -> None:
        """Push each episode's newest action-outcome pair."""
        t = int(steps_taken) - 1
        self.previous[idx] = actions[idx, t]
        for i in idx:
            self.contexts[i], _ = self.policy.step(
                self.contexts[i], actions[i, t], observations[i, t], bool(terminal[i])
            )

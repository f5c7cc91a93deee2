"""A variable-order Markov predictive model of action-outcome histories.

:class:`SuffixModel` predicts the next *outcome* of an action from the recent history: the
outcome is the observation, marked terminal when the step ended the episode (so reaching the
goal is predicted like any observation, not censored). Its states are the nodes of a suffix
tree: every context of at most ``max_depth`` action-outcome pairs seen in the data, the start of
an episode being a token of its own, with predictions smoothed from each context towards its
one-shorter suffix (interpolated Dirichlet smoothing, as in variable-order Markov models and
PPM), so rarely seen long contexts borrow from well-seen short ones. A history's state is its
deepest context in the tree: the state update is deterministic, and the model is a proper
predictive model (non-negative predictions that sum to one at every history).

Planning on it is :mod:`gdpsr_agent.suffix.planner`. Numpy only.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from gdpsr_agent.trajectory import Trajectory

__all__ = ["START", "SuffixModel", "positive_int", "time_token"]

#: Token of the start of an episode (pairs are non-negative integers).
START = -1


def time_token(step: int) -> int:
    """The token of step number ``step`` (0-based) of an episode (below :data:`START`)."""
    return -2 - int(step)


_ROOT_PSEUDOCOUNT = 1e-3


def positive_int(value, name: str) -> int:
    """``value`` as an int; ``ValueError`` naming ``name`` unless it is a positive integer."""
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")
    return int(value)


def _doubled(rows: np.ndarray) -> np.ndarray:
    """``rows`` followed by as many rows of zeros.

    The zeros are ``np.zeros`` pages, mapped lazily: the unused half costs no memory.
    """
    grown = np.zeros((2 * rows.shape[0], *rows.shape[1:]))
    grown[: rows.shape[0]] = rows
    return grown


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
        positive_int(self.n_actions, "n_actions")
        positive_int(self.n_observations, "n_observations")
        positive_int(self.max_depth, "max_depth")
        positive_int(self.min_count, "min_count")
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
                self._counts = _doubled(self._counts)
                self._rewards = _doubled(self._rewards)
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
    def partial_fit(
        self, trajectories: Sequence[Trajectory], weights: Sequence[float] | None = None
    ) -> SuffixModel:
        """Count the outcomes of ``trajectories`` in every suffix of their contexts.

        ``weights`` (one per trajectory, default 1) scale each trajectory's counts: a
        bootstrap replicate counts each trajectory a Poisson(1) number of times.
        """
        if not hasattr(self, "index_"):
            self._initialise()
        if weights is None:
            weights = [1.0] * len(trajectories)
        if len(weights) != len(trajectories):
            raise ValueError(f"{len(weights)} weights for {len(trajectories)} trajectories")
        n_a, n_o = int(self.n_actions), int(self.n_observations)
        for i, tr in enumerate(trajectories):
            if not isinstance(tr, Trajectory):
                raise ValueError(f"item {i} is a {type(tr).__name__}, not a Trajectory")
            if len(tr) and (tr.actions.max() >= n_a or tr.observations.max() >= n_o):
                raise ValueError(f"trajectory {i} has an action or observation out of range")
        for tr, weight in zip(trajectories, weights, strict=True):
            w = float(weight)
            if w <= 0.0:
                continue
            context: tuple = (START,)
            n = len(tr)
            for t in range(n):
                a = int(tr.actions[t])
                y = self.outcome(tr.observations[t], tr.terminal and t == n - 1)
                r = float(tr.rewards[t])
                for k in range(len(context) + 1):
                    node = self._node(context[len(context) - k :])
                    self._counts[node, a, y] += w
                    self._rewards[node, a, y] += w * r
                if self.timed:
                    node = self._node((time_token(t), *context))
                    self._counts[node, a, y] += w
                    self._rewards[node, a, y] += w * r
                context = self.push(context, a, y)
            self.n_trajectories_ += 1
            self.max_length_ = max(self.max_length_, n)
        return self

    def fit(
        self, trajectories: Sequence[Trajectory], weights: Sequence[float] | None = None
    ) -> SuffixModel:
        """Forget everything, then count ``trajectories`` (weighted as in :meth:`partial_fit`)."""
        self._initialise()
        return self.partial_fit(trajectories, weights)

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
        # node indices: int32 halves the largest array of a PSR estimate
        table = np.zeros((n, A, outcomes.size), dtype=np.int32 if n < 2**31 else np.int64)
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

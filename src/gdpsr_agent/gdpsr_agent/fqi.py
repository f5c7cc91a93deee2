"""Fitted Q iteration with an ensemble of extremely randomized trees."""

from __future__ import annotations

from functools import partial

import numpy as np
from sklearn.ensemble import ExtraTreesRegressor

from gdpsr_agent.forest import FlatForest

__all__ = ["FittedQIteration", "q_values_flat", "state_action_inputs"]

_MODES = ("frozen", "refit")


def state_action_inputs(states: np.ndarray, n_actions: int) -> np.ndarray:
    """Rows ``[state, a]`` for every state and every action, state-major.

    Parameters
    ----------
    states : ndarray of shape (N, k)
        The states.
    n_actions : int
        Number of actions; the action column holds ``0.0 .. n_actions - 1``.

    Returns
    -------
    ndarray of shape (N * n_actions, k + 1)
        Row ``i * n_actions + a`` is ``[states[i], a]``.

    """
    n, k = states.shape
    X = np.empty((n, n_actions, k + 1), dtype=np.float64)
    X[:, :, :k] = states[:, None, :]
    X[:, :, k] = np.arange(n_actions, dtype=np.float64)
    return X.reshape(n * n_actions, k + 1)


def q_values_flat(forest: FlatForest, states, n_actions: int) -> np.ndarray:
    """Q-values of every action from a flat forest with inputs ``[state..., action]``.

    Numpy only: this is what a policy subscriber runs. One forest evaluation for all rows.

    Parameters
    ----------
    forest : FlatForest
        Regressor over ``k + 1`` inputs, the last one the action index.
    states : array-like of shape (N, k)
        TPSR states (finite).
    n_actions : int
        Number of actions.

    Returns
    -------
    ndarray of shape (N, n_actions)

    """
    states = _check_states(states, forest.n_features - 1)
    if int(n_actions) < 1:
        raise ValueError(f"n_actions must be >= 1, got {n_actions}")
    n_actions = int(n_actions)
    q = forest.predict(state_action_inputs(states, n_actions))
    return q.reshape(states.shape[0], n_actions)


class FittedQIteration:
    """Fitted Q iteration with Extra-Trees (Ernst, Geurts and Wehenkel, 2005).

    Approximates the optimal action-value function from a fixed set of transitions
    ``(s, a, r, s', terminal)``: ``Q_0 = 0`` and, for ``k = 1, 2, ...``, ``Q_k`` is an
    Extra-Trees regression of the targets ``r + gamma (1 - terminal) max_a' Q_{k-1}(s', a')``
    on the inputs ``[s, a]``, one ensemble for all actions (the action is a numeric input).
    Terminal transitions are not bootstrapped. Iteration stops after ``n_iterations`` or once
    ``max |Q_k - Q_{k-1}|`` over the training inputs falls below ``tol``.

    Two modes:

    - ``"refit"``: new trees every iteration (as MushroomRL's and PSRToolbox's FQI do).
    - ``"frozen"``: trees are grown during the first ``grow_iterations`` iterations; then the
      structure is frozen and only the leaf values are refreshed -- the leaf value is the mean
      target of the training samples in the leaf. The refresh is a fixed averaging operator, so
      the iteration converges (Ernst et al., 2005, section 4.3), and it costs one grouped mean
      per iteration on precomputed leaf indices.

    Every growth uses the same tree seed (drawn once per ``fit`` from ``random_state``), so the
    map from targets to trees is fixed and an unchanged target gives an unchanged Q.

    Parameters
    ----------
    n_actions : int
        Number of discrete actions ``0 .. n_actions - 1``.
    gamma : float, default=0.95
        Discount factor in ``[0, 1]``.
    n_iterations : int, default=100
        Maximum number of Q iterations.
    n_estimators : int, default=25
        Number of trees ``M``.
    min_samples_split : int, default=15
        Ernst's ``n_min``: a node with fewer samples is not split.
    mode : {"frozen", "refit"}, default="frozen"
    grow_iterations : int, default=10
        Iterations that grow new trees in ``"frozen"`` mode.
    tol : float, default=1e-4
        Early stopping threshold on the sup-norm change of Q on the training inputs.
    random_state : int, numpy.random.Generator or None
        Seed of the tree randomisation.

    Attributes
    ----------
    regressor_ : ExtraTreesRegressor
        The final ensemble (leaf values refreshed in ``"frozen"`` mode).
    forest_ : FlatForest
        The same ensemble as flat arrays, predicting exactly what ``regressor_`` predicts.
    n_iter_ : int
        Q iterations run.
    converged_ : bool
        Whether the early-stopping test was met.
    delta_ : float
        ``max |Q_k - Q_{k-1}|`` of the last iteration.
    n_features_in_ : int
        State dimension ``k``.

    References
    ----------
    D. Ernst, P. Geurts and L. Wehenkel, "Tree-Based Batch Mode Reinforcement Learning",
    Journal of Machine Learning Research 6:503-556, 2005.

    """

    def __init__(
        self,
        n_actions: int,
        gamma: float = 0.95,
        n_iterations: int = 100,
        n_estimators: int = 25,
        min_samples_split: int = 15,
        mode: str = "frozen",
        grow_iterations: int = 10,
        tol: float = 1e-4,
        random_state=None,
    ) -> None:
        self.n_actions = n_actions
        self.gamma = gamma
        self.n_iterations = n_iterations
        self.n_estimators = n_estimators
        self.min_samples_split = min_samples_split
        self.mode = mode
        self.grow_iterations = grow_iterations
        self.tol = tol
        self.random_state = random_state

    # ------------------------------------------------------------------ fitting
    def _validate_params(self) -> None:
        if int(self.n_actions) < 1:
            raise ValueError(f"n_actions must be >= 1, got {self.n_actions}")
        if not 0.0 <= float(self.gamma) <= 1.0:
            raise ValueError(f"gamma must lie in [0, 1], got {self.gamma}")
        if int(self.n_iterations) < 1:
            raise ValueError(f"n_iterations must be >= 1, got {self.n_iterations}")
        if int(self.n_estimators) < 1:
            raise ValueError(f"n_estimators must be >= 1, got {self.n_estimators}")
        if int(self.min_samples_split) < 2:
            raise ValueError(f"min_samples_split must be >= 2, got {self.min_samples_split}")
        if self.mode not in _MODES:
            raise ValueError(f"mode must be one of {_MODES}, got {self.mode!r}")
        if int(self.grow_iterations) < 1:
            raise ValueError(f"grow_iterations must be >= 1, got {self.grow_iterations}")
        if not float(self.tol) >= 0.0:
            raise ValueError(f"tol must be >= 0, got {self.tol}")

    def fit(self, states, actions, rewards, next_states, terminals) -> FittedQIteration:
        """Run fitted Q iteration on a batch of transitions.

        Parameters
        ----------
        states : array-like of shape (N, k)
            States ``s`` (finite).
        actions : array-like of shape (N,)
            Integer actions ``a`` in ``[0, n_actions)``.
        rewards : array-like of shape (N,)
            Rewards ``r`` (finite).
        next_states : array-like of shape (N, k)
            States ``s'`` (finite).
        terminals : array-like of shape (N,), bool
            True where the transition ended the episode in a terminal state.

        Returns
        -------
        self

        """
        self._validate_params()
        n_actions = int(self.n_actions)
        states = _check_states(states, None, "states")
        n, k = states.shape
        if n < 1:
            raise ValueError("fit needs at least one transition")
        next_states = _check_states(next_states, k, "next_states")
        if next_states.shape[0] != n:
            raise ValueError(f"next_states has {next_states.shape[0]} rows, states has {n}")
        actions = np.asarray(actions)
        if actions.shape != (n,) or not np.issubdtype(actions.dtype, np.integer):
            raise ValueError(f"actions must be {n} integers, got shape {actions.shape}")
        if np.any(actions < 0) or np.any(actions >= n_actions):
            raise ValueError(f"actions must lie in [0, {n_actions})")
        rewards = np.asarray(rewards, dtype=np.float64)
        if rewards.shape != (n,) or not np.all(np.isfinite(rewards)):
            raise ValueError(f"rewards must be {n} finite numbers")
        terminals = np.asarray(terminals)
        if terminals.shape != (n,) or terminals.dtype != np.bool_:
            raise ValueError(f"terminals must be {n} booleans")

        rng = np.random.default_rng(self.random_state)
        tree_seed = int(rng.integers(2**31 - 1))
        gamma = float(self.gamma)
        X = np.column_stack([states, actions.astype(np.float64)])
        # Only the distinct successors of non-terminal transitions are ever evaluated (terminal
        # ones are not bootstrapped); each is predicted once and its values shared. Many
        # transitions lead to the same state (every trajectory starts at b1, paths repeat), so
        # this is about 40 % fewer rows on GW-25, with identical targets.
        live = np.flatnonzero(~terminals)
        successors, which = np.unique(next_states[live], axis=0, return_inverse=True)
        which = which.reshape(-1)
        X_next = state_action_inputs(successors, n_actions)  # (n_successors * A, k + 1)

        def targets(predict_next) -> np.ndarray:
            # r + gamma max_a' Q(s', a') with Q given by predict_next() on the rows of X_next.
            y = rewards.copy()
            if live.size:
                q_next = predict_next().reshape(-1, n_actions)
                y[live] += gamma * q_next.max(axis=1)[which]
            return y

        def grow(y: np.ndarray) -> ExtraTreesRegressor:
            reg = ExtraTreesRegressor(
                n_estimators=int(self.n_estimators),
                min_samples_split=int(self.min_samples_split),
                max_features=None,
                bootstrap=False,
                random_state=tree_seed,
            )
            return reg.fit(X, y)

        n_grow = int(self.n_iterations) if self.mode == "refit" else int(self.grow_iterations)
        reg = grow(rewards)  # Q_1: the targets of Q_0 = 0 are the rewards
        q_train = reg.predict(X)
        delta = float(np.max(np.abs(q_train))) if n else 0.0
        converged = delta < float(self.tol)
        n_iter = 1
        frozen = None
        while n_iter < int(self.n_iterations) and not converged:
            if n_iter < n_grow:
                reg = grow(targets(partial(reg.predict, X_next)))
                q_new = reg.predict(X)
            else:
                if frozen is None:
                    frozen = _FrozenForest(reg, X, X_next)
                frozen.refresh(targets(frozen.predict_next))
                q_new = frozen.predict_train()
            n_iter += 1
            delta = float(np.max(np.abs(q_new - q_train)))
            q_train = q_new
            converged = delta < float(self.tol)
        if frozen is not None:
            frozen.write_back()

        self.regressor_ = reg
        self.forest_ = FlatForest.from_sklearn(reg)
        self.n_iter_ = n_iter
        self.converged_ = bool(converged)
        self.delta_ = delta
        self.n_features_in_ = k
        return self

    # --------------------------------------------------------------- prediction
    def _check_fitted(self) -> None:
        if not hasattr(self, "forest_"):
            raise ValueError("this FittedQIteration is not fitted yet: call fit first")

    def q_values(self, states) -> np.ndarray:
        """Q-values of every action, shape ``(N, n_actions)``."""
        self._check_fitted()
        return q_values_flat(self.forest_, states, int(self.n_actions))

    def greedy_actions(self, states) -> np.ndarray:
        """``argmax_a Q(s, a)``, ties broken by the lowest action index."""
        return np.argmax(self.q_values(states), axis=1)

    def export(self) -> FlatForest:
        """Return the Q ensemble as a :class:`FlatForest` over inputs ``[state..., action]``."""
        self._check_fitted()
        return self.forest_


class _FrozenForest:
    """Leaf-value refresh of a fixed ensemble, on precomputed leaf indices."""

    def __init__(self, reg: ExtraTreesRegressor, X: np.ndarray, X_next: np.ndarray) -> None:
        self.reg = reg
        trees = [est.tree_ for est in reg.estimators_]
        self.n_trees = len(trees)
        sizes = np.array([t.node_count for t in trees], dtype=np.int64)
        self.offsets = np.concatenate(([0], np.cumsum(sizes)))
        self.value = np.concatenate([t.value[:, 0, 0] for t in trees])
        # Global leaf index of every training input and of every [s', a], per tree.
        self.leaf_train = reg.apply(X) + self.offsets[:-1]  # (n, M)
        self.leaf_next = reg.apply(X_next) + self.offsets[:-1]  # (len(X_next), M)
        self.counts = np.bincount(self.leaf_train.ravel(), minlength=self.value.shape[0])
        self.has_samples = self.counts > 0

    def _mean_over_trees(self, leaves: np.ndarray) -> np.ndarray:
        values = self.value[leaves]
        out = np.zeros(values.shape[0], dtype=np.float64)
        for j in range(self.n_trees):
            out += values[:, j]
        return out / self.n_trees

    def predict_train(self) -> np.ndarray:
        return self._mean_over_trees(self.leaf_train)

    def predict_next(self) -> np.ndarray:
        return self._mean_over_trees(self.leaf_next)

    def refresh(self, y: np.ndarray) -> None:
        """Set every leaf to the mean target of its training samples."""
        weights = np.repeat(y, self.n_trees)  # matches leaf_train.ravel() (sample-major)
        sums = np.bincount(self.leaf_train.ravel(), weights=weights, minlength=self.value.size)
        self.value[self.has_samples] = sums[self.has_samples] / self.counts[self.has_samples]

    def write_back(self) -> None:
        """Copy the refreshed values into the scikit-learn trees."""
        for j, est in enumerate(self.reg.estimators_):
            est.tree_.value[:, 0, 0] = self.value[self.offsets[j] : self.offsets[j + 1]]


def _check_states(states, k: int | None, name: str = "states") -> np.ndarray:
    states = np.asarray(states, dtype=np.float64)
    if states.ndim != 2:
        raise ValueError(f"{name} must be a 2-D array (N, k), got shape {states.shape}")
    if k is not None and states.shape[1] != k:
        raise ValueError(f"{name} must have {k} columns, got {states.shape[1]}")
    if not np.all(np.isfinite(states)):
        raise ValueError(f"{name} must be finite (a TPSR state diverged?)")
    return states

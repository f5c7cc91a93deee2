"""A transformed PSR over the whole history, estimated spectrally from a smoothed suffix model.

The paper's TPSR estimates ``P(test | history)`` from the counts of each history alone, so the
columns of histories seen rarely hold mass only on the action sequences tried after them
(0/0 = 0), and termination censors what follows it: the model is invalid. Here every entry is
an estimate of a conditional probability that exists whatever was tried:

1. **Outcomes, not censoring.** Observations are *outcomes* ``y = o`` or ``y = o + |O|``
   (the step ended the episode), as in the suffix model; the value of a terminal outcome's
   future is zero, so no prefix is censored.
2. **Complete columns.** The one-step predictions ``P(y | h, a)`` of every history come from
   a :class:`~gdpsr_agent.suffix.model.SuffixModel` whose contexts are whole histories
   (``max_depth`` at least the step limit + 1), smoothed towards shorter suffixes where the
   history's own counts are few. A test ``(a1 y1 a2 y2)`` is ``P(y1 | h, a1) P(y2 | h a1 y1,
   a2)``: every action sequence has a prediction at every history, tried or not.
3. **Spectral compression.** The history-by-test matrix of those predictions (rows weighted by
   the square root of the history's count) is compressed by its SVD to rank ``k``; a history's
   state is ``b_h = Uᵀ p(T | h)``, the operators ``B_ay`` are the weighted least-squares maps of
   ``b_h`` to ``P(y | h, a) b_{hay}`` (the successor's state, from the same smoothed model even
   where the data never went), ``b∞`` maps every state to 1 and ``r_a`` to the expected reward.

The result is a valid predictive model up to the rank's approximation (the one-step
predictions of a state sum to about one), filtered by the usual linear update
``b ← B_ay b / b∞ᵀ B_ay b`` from ``b1`` over the whole history.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gdpsr_agent.suffix.model import START, SuffixModel

__all__ = [
    "PredictiveState",
    "frequent_tests",
    "heldout_loglik",
    "outcome_logprobs",
    "outcome_nll",
    "refine",
    "spectral_psr",
]


@dataclass(frozen=True, eq=False)
class PredictiveState:
    """A learned linear PSR over outcomes: initial state, normaliser, operators and rewards.

    Attributes
    ----------
    b1 : numpy.ndarray
        ``(k,)`` state of the empty history.
    b_inf : numpy.ndarray
        ``(k,)``: ``b∞ᵀ b`` is the mass of a state (about 1 for every filtered state).
    B : numpy.ndarray
        ``(A, Y, k, k)`` operator of each action and outcome (``Y = 2 |O|``: outcomes ``o`` and
        ``o + |O|``, the latter ending the episode).
    r : numpy.ndarray
        ``(A, k)``: ``r[a] · b`` is the expected reward of action ``a`` at state ``b``.
    singular_values : numpy.ndarray
        Leading singular values of the weighted prediction matrix.

    """

    b1: np.ndarray
    b_inf: np.ndarray
    B: np.ndarray
    r: np.ndarray
    singular_values: np.ndarray

    @property
    def k(self) -> int:
        """The state's dimension."""
        return int(self.b1.shape[0])

    @property
    def n_actions(self) -> int:
        """Actions."""
        return int(self.B.shape[0])

    @property
    def n_observations(self) -> int:
        """Observations (half the outcomes)."""
        return int(self.B.shape[1]) // 2

    def update(self, state: np.ndarray, action: int, outcome: int) -> tuple[np.ndarray, bool]:
        """The state after ``action`` and ``outcome``; a non-positive normaliser is a fault.

        On a fault the state is kept (the outcome is taken as uninformative).
        """
        new = self.B[int(action), int(outcome)] @ state
        norm = float(self.b_inf @ new)
        if not np.isfinite(norm) or norm <= 1e-12:
            return state, True
        return new / norm, False

    def filter_batch(
        self, actions: np.ndarray, outcomes: np.ndarray, lengths: np.ndarray
    ) -> tuple[np.ndarray, int]:
        """``(N, T + 1, k)`` states before and after every step of padded trajectories."""
        n, t_max = actions.shape
        states = np.empty((n, t_max + 1, self.k))
        states[:, 0] = self.b1
        faults = 0
        for t in range(t_max):
            live = t < lengths
            b = states[:, t]
            a = np.where(live, actions[:, t], 0)
            y = np.where(live, outcomes[:, t], 0)
            new = np.einsum("nij,nj->ni", self.B[a, y], b)
            norm = new @ self.b_inf
            ok = live & np.isfinite(norm) & (norm > 1e-12)
            faults += int((live & ~ok).sum())
            states[:, t + 1] = np.where(ok[:, None], new / np.where(ok, norm, 1.0)[:, None], b)
        return states, faults

    def predict(self, states: np.ndarray) -> np.ndarray:
        """``(N, A, Y)`` raw one-step outcome predictions ``b∞ᵀ B_ay b`` of states ``(N, k)``."""
        weights = np.einsum("i,ayij->ayj", self.b_inf, self.B)
        return np.einsum("ayj,nj->nay", weights, np.atleast_2d(states))


def frequent_tests(
    trajectories: list, n_observations: int, n_tests: int, max_length: int
) -> list[tuple[int, ...]]:
    """The ``n_tests`` most frequent continuations of 2 to ``max_length`` action-outcome pairs.

    Tokens are ``a * 2 |O| + y`` (``y`` the outcome). Counted over every start in every
    trajectory; ties broken by the sequence itself, so the choice is deterministic.
    """
    n_y = 2 * int(n_observations)
    seen: dict[tuple[int, ...], int] = {}
    for tr in trajectories:
        n = len(tr)
        ys = [int(o) for o in tr.observations]
        if tr.terminal and n:
            ys[-1] += int(n_observations)
        tokens = [int(a) * n_y + y for a, y in zip(tr.actions.tolist(), ys, strict=True)]
        for i in range(n):
            for j in range(i + 2, min(n, i + int(max_length)) + 1):
                key = tuple(tokens[i:j])
                seen[key] = seen.get(key, 0) + 1
    ranked = sorted(seen.items(), key=lambda kv: (-kv[1], kv[0]))
    return [key for key, _ in ranked[: int(n_tests)]]


def spectral_psr(
    model: SuffixModel, rank: int, tests: list[tuple[int, ...]] = (), ridge: float = 1e-6
) -> PredictiveState:
    """Estimate a :class:`PredictiveState` of dimension ``rank`` from a counted suffix model.

    Parameters
    ----------
    model : SuffixModel
        Fitted, with contexts as long as whole histories (see the module docstring).
    rank : int
        The state's dimension ``k`` (at most the number of tests and of histories).
    tests : list of tuple of int, default=()
        Longer tests, as token sequences (:func:`frequent_tests`); the one-step tests are
        every (action, outcome) pair.
    ridge : float, default=1e-6
        Relative ridge of the least-squares fits (a multiple of the Gram matrix's trace / k).

    """
    A, Y = int(model.n_actions), model.n_outcomes
    succ = model.successors(np.arange(Y))  # (n_nodes, A, Y) next node (first: its peak is 2×)
    P, R = model.predictions()  # (n_nodes, A, Y)
    counts = model.counts_.sum(axis=(1, 2))
    whole = np.fromiter((bool(k) and k[0] == START for k in model.keys_), bool, model.n_nodes_)
    H = np.flatnonzero(whole & (counts > 0))
    if H.size == 0:
        raise ValueError("no history: fit the suffix model first")
    w = counts[H]
    expected = (P[H] * R[H]).sum(axis=2)  # (nH, A) expected immediate reward
    del R  # the largest arrays of an estimate are per node: each is freed once used
    long_tests = [tuple(int(x) for x in test) for test in tests]
    width = A * Y + len(long_tests)
    # the longer tests in lexicographic order, so that each shares the steps of the prefix it
    # has in common with the one before (frequent continuations are nearly prefix-closed)
    in_order = sorted(range(len(long_tests)), key=lambda j: long_tests[j])

    def features(nodes: np.ndarray) -> np.ndarray:
        """``p(T | h)`` of the nodes: every one-step test, then the longer ones."""
        out = np.empty((nodes.size, width))
        out[:, : A * Y] = P[nodes].reshape(nodes.size, A * Y)
        # path[i] = (probability of the first i + 1 tokens, the node they lead to)
        path: list[tuple[np.ndarray, np.ndarray]] = []
        previous: tuple[int, ...] = ()
        for j in in_order:
            test = long_tests[j]
            shared = 0
            while shared < min(len(test), len(previous), len(path)) and (
                test[shared] == previous[shared]
            ):
                shared += 1
            del path[shared:]
            prob, here = path[-1] if path else (np.ones(nodes.size), nodes)
            for token in test[shared:]:
                a, y = divmod(token, Y)
                prob = prob * P[here, a, y]
                here = succ[here, a, y]
                path.append((prob, here))
            out[:, A * Y + j] = prob
            previous = test
        return out

    F = features(H)
    # Every test on one scale (its root mean prediction): the rare outcomes that matter most
    # for control (the one that ends the episode at the goal) would otherwise be lost in the
    # rank-k approximation of the common ones.
    scale = 1.0 / np.sqrt((F * w[:, None]).sum(axis=0) / w.sum() + 1e-6)
    F *= np.sqrt(w)[:, None] * scale[None, :]
    # the test space's basis from the Gram matrix of the (weighted) histories' predictions
    gram = F.T @ F
    del F
    evals, evecs = np.linalg.eigh(gram)
    order = np.argsort(evals)[::-1]
    k = int(min(rank, width, H.size))
    U = evecs[:, order[:k]]
    sv = np.sqrt(np.clip(evals[order[: min(20, evals.size)]], 0.0, None))

    U = U * scale[:, None]  # a state is Uᵀ D p(T | h), D the tests' scales

    def states(nodes: np.ndarray) -> np.ndarray:
        out = np.empty((nodes.size, k))
        for i in range(0, nodes.size, 4096):  # in chunks: the features are wide
            out[i : i + 4096] = features(nodes[i : i + 4096]) @ U
        return out

    Bh = states(H)
    G = (Bh * w[:, None]).T @ Bh
    G += float(ridge) * np.trace(G) / k * np.eye(k)
    Ginv = np.linalg.inv(G)
    b_inf = Ginv @ (Bh.T @ w)
    # successors' states, once per distinct successor node
    nxt = succ[H]  # (nH, A, Y)
    uniq, inverse = np.unique(nxt, return_inverse=True)
    inverse = inverse.reshape(nxt.shape)
    S = states(uniq)
    B = _operators(Bh, S, inverse, P[H] * w[:, None, None], Ginv)
    r = (Ginv @ (Bh * w[:, None]).T @ expected).T  # (A, k)
    root = np.array([model.index_[(START,)]])
    b1 = states(root)[0]
    return PredictiveState(b1=b1, b_inf=b_inf, B=B, r=r, singular_values=sv)


def _operators(
    Bh: np.ndarray, S: np.ndarray, succ: np.ndarray, coef: np.ndarray, Ginv: np.ndarray
) -> np.ndarray:
    """``B_ay = Σ_h coef[h, a, y] S[succ[h, a, y]] Bh[h]ᵀ G⁻¹``: every operator's regression.

    ``Bh`` ``(nH, k)`` the histories' states, ``S`` the distinct successors' states, ``succ``
    ``(nH, A, Y)`` indices into ``S``, ``coef`` ``(nH, A, Y)`` the weights ``w_h P(y | h, a)``.
    One ``(a, y)`` at a time: the ``(nH, A, Y, k)`` array of every history's weighted
    successor states would take 4 GiB at 10,000 GW-25 trajectories.
    """
    n_a, n_y = succ.shape[1], succ.shape[2]
    k = Bh.shape[1]
    B = np.empty((n_a, n_y, k, k))
    for a in range(n_a):
        for y in range(n_y):
            B[a, y] = (S[succ[:, a, y]] * coef[:, a, y, None]).T @ Bh
    return B @ Ginv


def outcome_logprobs(
    model: PredictiveState,
    actions: np.ndarray,
    outcomes: np.ndarray,
    lengths: np.ndarray,
    smooth: float = 1e-3,
) -> np.ndarray:
    """Log-probability of every step's outcome, predicted before the step, filtered along.

    Each prediction is the model's, clipped at zero, renormalised over the outcomes and mixed
    with ``smooth`` of the uniform distribution, so a wrong zero costs a finite amount. The
    steps come trajectory by trajectory, each in order.
    """
    states, _ = model.filter_batch(actions, outcomes, lengths)
    t_max = actions.shape[1]
    mask = np.arange(t_max)[None, :] < lengths[:, None]
    raw = np.clip(model.predict(states[:, :t_max][mask]), 0.0, None)  # (M, A, Y)
    acts, ys = actions[mask], outcomes[mask]
    rows = np.arange(acts.size)
    p = raw[rows, acts]
    total = p.sum(axis=1)
    ok = np.isfinite(total) & (total > 0)
    n_y = p.shape[1]
    pred = np.where(ok, p[rows, ys] / np.where(ok, total, 1.0), 1.0 / n_y)
    return np.log((1.0 - smooth) * pred + smooth / n_y)


def heldout_loglik(
    model: PredictiveState,
    actions: np.ndarray,
    outcomes: np.ndarray,
    lengths: np.ndarray,
    smooth: float = 1e-3,
) -> float:
    """Mean log-probability of held-out outcomes (:func:`outcome_logprobs`)."""
    return float(np.mean(outcome_logprobs(model, actions, outcomes, lengths, smooth)))


#: Predictions below this get no gradient: their log-loss is capped there and their step cuts the
#: filter's chain rule (through ``1 / p`` the gradient of a whole trajectory would explode).
NLL_FLOOR = 1e-3


def outcome_nll(
    b1: np.ndarray,
    B: np.ndarray,
    b_inf: np.ndarray,
    actions: np.ndarray,
    outcomes: np.ndarray,
    lengths: np.ndarray,
) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
    """Mean negative log-likelihood of the outcomes and its gradients in ``b1``, ``B``, ``b∞``.

    Each step's prediction is ``b∞ᵀ B_ay b`` over the sum of the positive predictions of every
    outcome of the action (a linear PSR can predict negative values; normalising by their
    signed sum would let one outcome's probability exceed one), ``b`` the filtered state.
    The gradient runs back through the filter ``b ← B_ay b / b∞ᵀ B_ay b`` (backpropagation
    through time), cut at predictions below :data:`NLL_FLOOR`.
    """
    n, t_max = actions.shape
    k = B.shape[2]
    W = np.einsum("i,ayij->ayj", b_inf, B)  # (A, Y, k): b∞ᵀ B_ay
    states = np.empty((n, t_max + 1, k))
    states[:, 0] = b1
    prob = np.full((n, t_max), np.inf)  # inf: no gradient through the step
    norm = np.ones((n, t_max))
    positive = np.zeros((n, t_max, B.shape[1]), dtype=bool)
    live_all = np.arange(t_max)[None, :] < lengths[:, None]
    total = 0.0
    for t in range(t_max):
        live = live_all[:, t]
        a, y = np.where(live, actions[:, t], 0), np.where(live, outcomes[:, t], 0)
        b = states[:, t]
        u = np.einsum("nij,nj->ni", B[a, y], b)
        raw = u @ b_inf
        every = np.einsum("nyj,nj->ny", W[a], b)
        positive[:, t] = every > 0
        c = np.maximum((every * positive[:, t]).sum(axis=1), NLL_FLOOR)
        p = np.maximum(raw, NLL_FLOOR)
        prob[:, t] = np.where(raw > NLL_FLOOR, p, np.inf)
        norm[:, t] = c
        total += float(np.sum(np.where(live, np.log(c) - np.log(np.minimum(p, c)), 0.0)))
        ok = live & (raw > 1e-12)  # the filter's own rule: a fault keeps the state
        states[:, t + 1] = np.where(ok[:, None], u / np.where(ok, raw, 1.0)[:, None], b)
    g_B, g_inf = np.zeros_like(B), np.zeros_like(b_inf)
    g_W = np.zeros_like(W)
    g = np.zeros((n, k))  # d loss / d state, carried back
    for t in range(t_max - 1, -1, -1):
        rows = np.flatnonzero(live_all[:, t])
        if rows.size == 0:
            continue
        a, y = actions[rows, t], outcomes[rows, t]
        b, after, g_after = states[rows, t], states[rows, t + 1], g[rows]
        p, c, pos = prob[rows, t], norm[rows, t], positive[rows, t]
        cut = ~np.isfinite(p)
        p = np.where(cut, 1.0, p)
        # loss -log p + log c, and the next state u / p with p = b∞ᵀ u, u = B_ay b
        d_p = np.where(cut, 0.0, -(1.0 + np.einsum("nj,nj->n", g_after, after)) / p)
        d_u = np.where(cut[:, None], 0.0, g_after / p[:, None] + d_p[:, None] * b_inf)
        g_inf += (d_p[:, None] * after * p[:, None]).sum(axis=0)
        np.add.at(g_B, (a, y), d_u[:, :, None] * b[:, None, :])
        g_b = np.einsum("nij,ni->nj", B[a, y], d_u)
        weight = pos / c[:, None]  # d log c / d (b∞ᵀ B_ay' b) for the positive outcomes
        g_b += np.einsum("ny,nyj->nj", weight, W[a])
        np.add.at(g_W, a, weight[:, :, None] * b[:, None, :])
        g[rows] = g_b
    g_B += b_inf[None, None, :, None] * g_W[:, :, None, :]  # W_ay = B_ayᵀ b∞
    g_inf += np.einsum("ayij,ayj->i", B, g_W)
    scale = 1.0 / max(int(live_all.sum()), 1)
    return total * scale, g.sum(axis=0) * scale, g_B * scale, g_inf * scale


def refine(
    model: PredictiveState,
    actions: np.ndarray,
    outcomes: np.ndarray,
    lengths: np.ndarray,
    steps: int,
    rate: float = 1e-4,
) -> PredictiveState:
    """``steps`` Adam steps on :func:`outcome_nll` from ``model`` (Jiang, Kulesza and Singh).

    ``b1``, the operators and ``b∞`` move; the rewards ``r`` stay the spectral estimate's.
    Deterministic. EXPERIMENTS.md (*Refinement by likelihood*) measures it: it overfits.
    """
    params = [model.b1.copy(), model.B.copy(), model.b_inf.copy()]
    first = [np.zeros_like(x) for x in params]
    second = [np.zeros_like(x) for x in params]
    for step in range(1, int(steps) + 1):
        _, *grads = outcome_nll(*params, actions, outcomes, lengths)
        for x, m, v, grad in zip(params, first, second, grads, strict=True):
            m *= 0.9
            m += 0.1 * grad
            v *= 0.999
            v += 0.001 * grad * grad
            x -= rate * (m / (1 - 0.9**step)) / (np.sqrt(v / (1 - 0.999**step)) + 1e-8)
    b1, B, b_inf = params
    return PredictiveState(
        b1=b1, b_inf=b_inf, B=B, r=model.r, singular_values=model.singular_values
    )

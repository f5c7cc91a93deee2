"""Conversions between learned policies and :class:`gdpsr_msgs.msg.PolicySnapshot`.

A snapshot is self-contained: the TPSR model and the Q ensemble as flat arrays, so a
subscriber acts with numpy alone. ``snapshot_to_policy`` validates everything it reads: a
malformed snapshot raises ``ValueError`` and nothing is installed.
"""

from __future__ import annotations

from array import array

import numpy as np

from gdpsr_agent.forest import FlatForest
from gdpsr_agent.session import InstalledPolicy
from gdpsr_agent.tpsr import TPSRModel
from gdpsr_msgs.msg import PolicySnapshot


def policy_to_snapshot(policy: InstalledPolicy, discount: float) -> PolicySnapshot:
    """Return the snapshot message of ``policy`` (header stamp left to the caller)."""
    m, f = policy.model, policy.forest
    msg = PolicySnapshot()
    msg.iteration = int(policy.iteration)
    msg.n_trajectories = int(policy.n_trajectories)
    msg.rank = m.k
    msg.n_actions = m.n_actions
    msg.n_observations = m.n_observations
    msg.b1 = _doubles(m.b1)
    msg.b_inf = _doubles(m.b_inf)
    msg.operators = _doubles(m.B)
    msg.min_normalizer = float(m.min_normalizer)
    msg.n_trees = f.n_trees
    msg.n_features = f.n_features
    msg.tree_offsets = _int64s(f.tree_offsets)
    msg.children_left = _int64s(f.children_left)
    msg.children_right = _int64s(f.children_right)
    msg.feature = _int64s(f.feature)
    msg.threshold = _doubles(f.threshold)
    msg.value = _doubles(f.value)
    msg.discount = float(discount)
    return msg


def _doubles(a: np.ndarray) -> array:
    """A ``float64[]`` field's value: an ``array('d')`` (set and serialised as one buffer).

    Lists (``ndarray.tolist()``) are checked element by element by the message's setter and
    converted one by one when published: ~125 ms to build and serialise the snapshot of a
    600-trajectory forest, paid by the agent with its session locked, against ~35 ms this way.
    """
    return array("d", np.ascontiguousarray(a, dtype=np.float64).ravel().tobytes())


def _int64s(a: np.ndarray) -> array:
    """An ``int64[]`` field's value: an ``array('q')`` (see :func:`_doubles`)."""
    return array("q", np.ascontiguousarray(a, dtype=np.int64).ravel().tobytes())


def snapshot_to_policy(msg: PolicySnapshot) -> InstalledPolicy:
    """Rebuild the policy of a snapshot; raise ``ValueError`` if it is inconsistent."""
    k, n_a, n_o = int(msg.rank), int(msg.n_actions), int(msg.n_observations)
    if k < 1 or n_a < 1 or n_o < 1:
        raise ValueError(f"snapshot has rank {k}, {n_a} actions, {n_o} observations")
    if len(msg.operators) != n_a * n_o * k * k:
        raise ValueError(
            f"snapshot has {len(msg.operators)} operator entries, expected {n_a * n_o * k * k}"
        )
    if int(msg.n_features) != k + 1:
        raise ValueError(f"snapshot forest has {msg.n_features} inputs, expected rank + 1")
    model = TPSRModel(
        b1=np.asarray(msg.b1, dtype=np.float64),
        b_inf=np.asarray(msg.b_inf, dtype=np.float64),
        B=np.asarray(msg.operators, dtype=np.float64).reshape(n_a, n_o, k, k),
        min_normalizer=float(msg.min_normalizer),
    )
    forest = FlatForest(
        n_features=int(msg.n_features),
        n_trees=int(msg.n_trees),
        tree_offsets=np.asarray(msg.tree_offsets, dtype=np.int64),
        children_left=np.asarray(msg.children_left, dtype=np.int64),
        children_right=np.asarray(msg.children_right, dtype=np.int64),
        feature=np.asarray(msg.feature, dtype=np.int64),
        threshold=np.asarray(msg.threshold, dtype=np.float64),
        value=np.asarray(msg.value, dtype=np.float64),
    )
    return InstalledPolicy(model, forest, int(msg.iteration), int(msg.n_trajectories))

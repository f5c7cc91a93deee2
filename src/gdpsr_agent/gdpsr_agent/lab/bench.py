"""Benchmarks of ``scripts/bench``: each a ratio measured in one run on this machine.

Prints every number and writes ``BENCHMARKS.md``. Sections (``--only`` picks some):

- ``fqi``: replanning with frozen-structure FQI vs refitting every tree every iteration, on the
  same GW-25 data and model, with both policies' success; refitting both with our tree builder
  and as MushroomRL's FQI does (scikit-learn's fit / predict: the same trees);
- ``brand``: the online Brand update of the TPSR's SVD vs recomputing the SVD every iteration,
  up to 600 trajectories, with the subspace angle between the two;
- ``ros``: a learning run through the env and agent nodes vs the same run in-process, and
  env <-> agent steps per second over DDS on loopback;
- ``fig2``: the time of Figure 2 (six curves): 10 runs per curve on all cores (the quick
  version itself), extrapolated to 100 runs (``--fig2-from`` reads an existing
  ``scripts/experiment`` output instead of measuring; ``--fig2-full`` reports the wall time of
  a whole measured Figure 2);
- ``memory``: peak memory of a plan against the number of stored trajectories (100 -> 2000);
- ``memory_oneshot``: the same when every trajectory enters the model in one relearn;
- ``peer``: our learner on PSRToolbox's gridworld next to PSRToolbox's own numbers;
- ``profile`` (only with ``--profile``): pyinstrument of one adaptive run.
"""

from __future__ import annotations

import argparse
import hashlib
import itertools
import json
import multiprocessing as mp
import os
import platform
import shutil
import sys
import time
from pathlib import Path

import numpy as np

from gdpsr_agent.tools.launch import ROOT, interrupt_on_sigterm

PEER_MAP = ROOT.parent / "shared" / "peer" / "psrtoolbox-gridworld.map"
#: PSRToolbox's own numbers on its gridworld (../shared/peer/README.md): random exploration
#: then plan, TPSR rank 5, 10 seeds, success of 100 greedy episodes of length 11.
PEER_NUMBERS = {100: (0.094, 0.185, 9.0), 200: (0.124, 0.233, 23.0), 300: (0.209, 0.271, 39.0)}


def say(text: str = "") -> None:
    """Print at once."""
    print(text, flush=True)


# ------------------------------------------------------------------------------------ helpers
def learn(world, mode: str, budget: int, seed: int, **learner):
    """One in-process run (the node's code): learner, points and wall seconds."""
    from gdpsr_agent.fqi import import_trees
    from gdpsr_agent.learner import GoalDirectedLearner
    from gdpsr_agent.loop import run_learning

    pomdp = _world(world)
    lr = GoalDirectedLearner(pomdp.n_actions, pomdp.n_observations, mode=mode, **learner)
    import_trees()  # once per process, not part of the run
    t0 = time.perf_counter()
    points = run_learning(pomdp, lr, budget, budget, seed=seed)
    return lr, points, time.perf_counter() - t0


def _world(world):
    from gdpsr_env.pomdp import POMDP
    from gdpsr_env.worlds import load_world

    return world if isinstance(world, POMDP) else load_world(str(world))


# ---------------------------------------------------------------------------------------- fqi
def _mushroom_refit(data, n_actions: int, fqi, n_iterations: int):
    """Refit every tree every iteration as MushroomRL's FQI does; return the last forest.

    MushroomRL's ``FQI.fit`` loop: the targets are the rewards, then ``r + gamma (1 -
    absorbing) max_a' Q(s', a')`` with ``Q`` the last fitted regressor predicted on every
    successor for every action, and a new scikit-learn ``ExtraTreesRegressor.fit`` on
    ``[s, a]`` each iteration (no early stopping: run for ``n_iterations``). The trees take
    ``fqi``'s settings and tree seed, so they are bit for bit ``fqi``'s own refit's
    (tests/test_fqi.py checks that equality on other data); the bench checks the Q-values.
    """
    from sklearn.ensemble import ExtraTreesRegressor

    from gdpsr_agent.fqi import state_action_inputs

    s, a, r, s2, term = data
    tree_seed = int(np.random.default_rng(fqi.random_state).integers(2**31 - 1))
    inputs, successors = np.column_stack([s, a]), state_action_inputs(s2, n_actions)
    y, reg = r, None
    for _ in range(n_iterations):
        if reg is not None:
            q_next = reg.predict(successors).reshape(-1, n_actions).max(axis=1)
            y = r + fqi.gamma * (~term) * q_next
        reg = ExtraTreesRegressor(
            n_estimators=fqi.n_estimators,
            min_samples_split=fqi.min_samples_split,
            max_features=None,
            bootstrap=False,
            random_state=tree_seed,
        ).fit(inputs, y)
    return reg


def bench_fqi(args) -> dict:
    """Frozen-structure FQI vs refit-every-iteration on the same data, model and seed."""
    from gdpsr_agent.fqi import FittedQIteration, state_action_inputs
    from gdpsr_agent.learner import build_transitions
    from gdpsr_agent.loop import evaluate

    pomdp = _world("gw25")
    say(f"[fqi] collecting {args.fqi_trajectories} goal-directed trajectories on gw25 ...")
    lr, points, _ = learn(pomdp, "adaptive", args.fqi_trajectories, args.seed)
    s, a, r, s2, term, _ = build_transitions(lr.model_, lr.trajectories_)
    keep = np.all(np.isfinite(s), axis=1) & np.all(np.isfinite(s2), axis=1)
    data = (s[keep], a[keep], r[keep], s2[keep], term[keep])
    out = {"trajectories": args.fqi_trajectories, "tuples": int(keep.sum())}
    # The default frozen FQI (10 growing iterations), refitting, frozen with 5 growing
    # iterations (the speed lever left: it bounds the ratio at about iterations / 5), and
    # refitting the way MushroomRL's FQI does it (`mushroom`, see _mushroom_refit).
    variants = {
        "frozen": ("frozen", 10),
        "refit": ("refit", 10),
        "mushroom": ("refit", 10),
        "frozen_grow5": ("frozen", 5),
    }
    # Repeat r of every variant runs back to back (the variants interleaved), so a change of
    # this machine's speed during the section falls on all of them rather than on one.
    runs = {key: {"times": [], "succ": [], "iters": []} for key in variants}
    identical = []
    for rep in range(args.fqi_repeats):
        refit = None
        for key, (mode, grow) in variants.items():
            # A fit is deterministic given its seed: timed `fqi_timings` times, it counts its
            # fastest (the machine's load only ever adds time).
            times = []
            for _ in range(max(1, args.fqi_timings)):
                fqi = FittedQIteration(
                    pomdp.n_actions,
                    n_iterations=100,
                    mode=mode,
                    grow_iterations=grow,
                    random_state=args.seed + rep,
                )
                t0 = time.perf_counter()
                if key == "mushroom":  # as many iterations as our refit ran on this seed
                    reg = _mushroom_refit(data, pomdp.n_actions, fqi, refit.n_iter_)
                else:
                    fqi.fit(*data)
                times.append(time.perf_counter() - t0)
            runs[key]["times"].append(min(times))
            if key == "mushroom":
                # The same trees as our refit, so the same Q bit for bit and the same success.
                X = state_action_inputs(np.vstack([data[0], data[3]]), pomdp.n_actions)
                same = bool(np.array_equal(reg.predict(X), refit.regressor_.predict(X)))
                identical.append(same)
                runs[key]["iters"].append(refit.n_iter_)
                runs[key]["succ"].append(runs["refit"]["succ"][-1] if same else float("nan"))
                continue
            if key == "refit":
                refit = fqi
            runs[key]["iters"].append(fqi.n_iter_)
            runs[key]["succ"].append(
                evaluate(pomdp, lr.model_, fqi.export(), args.fqi_episodes, seed=10_000 + rep)
            )
    out["mushroom_identical"] = bool(all(identical))
    for key, run in runs.items():
        out[key] = {
            "seconds": float(np.median(run["times"])),
            "iterations": int(np.median(run["iters"])),
            "success": float(np.mean(run["succ"])),
        }
        say(
            f"[fqi] {key:12s}: {out[key]['seconds']:.2f} s per plan "
            f"({out[key]['iterations']} iterations), success {out[key]['success']:.3f} "
            f"over {args.fqi_repeats} x {args.fqi_episodes} episodes"
        )
    n_episodes = args.fqi_repeats * args.fqi_episodes
    for suffix, key, base in (
        ("", "frozen", "refit"),
        ("_grow5", "frozen_grow5", "refit"),
        ("_mushroom", "frozen", "mushroom"),
    ):
        a, b = out[key], out[base]
        out["ratio" + suffix] = b["seconds"] / a["seconds"]
        out["success_gap" + suffix] = a["success"] - b["success"]
        se = np.sqrt(sum(v["success"] * (1 - v["success"]) for v in (a, b)) / n_episodes)
        out["success_gap_se" + suffix] = float(se)
        say(
            f"[fqi] {base} / {key} = {out['ratio' + suffix]:.1f}x; success gap "
            f"{out['success_gap' + suffix]:+.3f} (s.e. {se:.3f})"
        )
    return out


# -------------------------------------------------------------------------------------- brand
def _orth(Y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Thin QR ``Y = Q R`` of a tall ``Y`` (CholeskyQR2; Householder if that fails).

    Two Cholesky-QR passes cost two small Gram products and triangular solves instead of a
    Householder QR; they are accurate while ``Y`` is far from rank deficient, and a failed
    Cholesky factorisation falls back to the Householder QR.
    """
    import scipy.linalg as la

    try:
        Q, R = Y, np.eye(Y.shape[1])
        for _ in range(2):
            L = la.cholesky(Q.T @ Q, lower=True, check_finite=False)
            inverse = la.solve_triangular(L, np.eye(L.shape[0]), lower=True, check_finite=False)
            Q = Q @ inverse.T
            R = L.T @ R
    except la.LinAlgError:
        Q, R = la.qr(Y, mode="economic", check_finite=False)
    return Q, R


def _subspace_iterations(svd, P, n: int) -> None:
    """Refine the factors by ``n`` block subspace iterations against ``P`` (Rayleigh-Ritz).

    Each iteration is ``U = orth(P V)``, ``V R = qr(Pᵀ U)``; then the SVD of the small
    ``Rᵀ = Uᵀ P V`` rotates both. The error in the rank-3 subspace shrinks by about
    ``(σ_{r+1}/σ_3)²`` per iteration, ``r`` the working rank.
    """
    import scipy.linalg as la

    V = svd.V
    PT = P.T.tocsc()  # Pᵀ U as a column-major product, like P V
    for _ in range(n):
        U, _ = _orth(P @ V)
        V, R = _orth(PT @ U)
    a, s, bt = la.svd(R.T, check_finite=False)
    svd.U, svd.S, svd.V = U @ a, s, V @ bt.T


#: Timed runs of each Brand-section update and recompute, from the same state (fastest counts).
BRAND_REPEATS = 3


def _brand_stream(
    batches,
    pomdp,
    extra_rank: int,
    recompute_last: int,
    dense_limit: int,
    refine: int = 0,
    brand: bool = True,
    repeats: int = BRAND_REPEATS,
):
    """Feed the batches to an OnlineTPSR, timing its Brand update and a fresh SVD of P_TH.

    ``refine``: after each Brand update, also build P_TH from the statistics and run this many
    subspace iterations against it (timed with the update): an online scheme that is exact
    to a tolerance instead of carrying the truncation error. ``brand=False`` (with
    ``refine``): no Brand update after the first batch, only the iterations, started from
    the previous batch's factors (new histories' rows zero). Each of the last
    ``recompute_last`` batches times its update and the recompute ``repeats`` times.
    """
    import scipy.sparse.linalg as spla

    from gdpsr_agent.brand_svd import limit_blas_threads
    from gdpsr_agent.tpsr import OnlineTPSR

    tpsr = OnlineTPSR(pomdp.n_actions, pomdp.n_observations, extra_rank=extra_rank)
    tpsr._initialise()
    r = tpsr.rank + tpsr.extra_rank
    totals = {"brand": 0.0, "stats": 0.0}
    per_batch = {"brand": [], "svds": [], "svds_model": [], "dense": [], "columns": []}
    ref = {}
    for i, batch in enumerate(batches):
        svd = tpsr.svd_
        timed = i >= len(batches) - recompute_last
        t0 = time.perf_counter()
        with limit_blas_threads(1):
            change = tpsr.statistics_.add(batch)
            t1 = time.perf_counter()
            svd.add_rows(change.n_new_tests)
            svd.add_columns(change.n_new_histories)
            # A timed batch's update runs `repeats` times from the same factors (the update
            # replaces them, it never writes into them) and counts its fastest run: the
            # times are a few ms, and one run's can be off by a third on a shared machine.
            saved = (svd.U, svd.S, svd.V, svd.n_updates)
            times = []
            for _ in range(repeats if timed else 1):
                svd.U, svd.S, svd.V, svd.n_updates = saved
                t2 = time.perf_counter()
                if brand or i == 0:
                    svd.update_columns(change.columns, change.delta())
                if refine:
                    _subspace_iterations(svd, tpsr.statistics_.p_th(), refine)
                times.append(time.perf_counter() - t2)
            tpsr._build_model()
        totals["stats"] += t1 - t0
        totals["brand"] += times[0]
        if timed:
            per_batch["brand"].append(min(times))
            per_batch["columns"].append(change.columns.size)
            P = tpsr.statistics_.p_th().astype(np.float64)
            with limit_blas_threads(1):
                times = []
                for _ in range(repeats):
                    t3 = time.perf_counter()
                    u, s, _ = spla.svds(P, k=min(r, min(P.shape) - 1), random_state=0)
                    times.append(time.perf_counter() - t3)
                per_batch["svds"].append(min(times))
                order = np.argsort(s)[::-1]
                ref["svds"] = (u[:, order], s[order])
                # The model needs only the rank-k triplets (the angle is taken on them), and
                # svds for k of them alone can be faster: the fastest recompute counts.
                times = []
                for _ in range(repeats):
                    t3 = time.perf_counter()
                    spla.svds(P, k=min(tpsr.rank, min(P.shape) - 1), random_state=0)
                    times.append(time.perf_counter() - t3)
                per_batch["svds_model"].append(min(times))
                if P.shape[0] * P.shape[1] <= dense_limit:
                    t4 = time.perf_counter()
                    u_d, s_d, _ = np.linalg.svd(P.toarray(), full_matrices=False)
                    per_batch["dense"].append(time.perf_counter() - t4)
                    ref["dense"] = (u_d, s_d)
    return tpsr, P, totals, per_batch, ref


def _random_batches(pomdp, n: int, seed: int) -> list:
    """``n`` uniformly random trajectories as the Brand section learns them: 100, then 10s."""
    from gdpsr_agent.loop import sample_trajectories
    from gdpsr_agent.policies import UniformRandomPolicy

    trajs = sample_trajectories(pomdp, UniformRandomPolicy(), None, None, n, seed)
    return [trajs[:100]] + [trajs[i : i + 10] for i in range(100, n, 10)]


def _brand_times(per_batch: dict) -> dict:
    """Medians of a stream's timed batches, and Brand's ratio to the fastest recompute."""
    median = {key: float(np.median(v)) if v else None for key, v in per_batch.items()}
    recomputes = (median["svds"], median["svds_model"], median["dense"])
    fastest = min(t for t in recomputes if t is not None)
    return {
        "brand_seconds": median["brand"],
        "svds_seconds": median["svds"],
        "svds_model_seconds": median["svds_model"],
        "dense_seconds": median["dense"],
        "recompute_seconds": fastest,
        "ratio": fastest / median["brand"],
    }


def _angle(A: np.ndarray, B: np.ndarray, k: int) -> float:
    """Largest principal angle (rad) between the spans of the first ``k`` columns of A and B."""
    import scipy.linalg

    return float(np.max(scipy.linalg.subspace_angles(A[:, :k], B[:, :k])))


def _brand_on_learned_data(pomdp, n: int, seed: int) -> dict:
    """Brand's angle at the end of one goal-directed learning run (the learner's own data)."""
    from gdpsr_agent.brand_svd import IncrementalSVD
    from gdpsr_agent.learner import GoalDirectedLearner
    from gdpsr_agent.loop import run_learning

    learner = GoalDirectedLearner(pomdp.n_actions, pomdp.n_observations, epsilon=0.2)
    run_learning(pomdp, learner, n, n, seed=seed)
    tpsr = learner.tpsr_
    k = tpsr.rank
    P = tpsr.statistics_.p_th()
    exact = IncrementalSVD(k + tpsr.extra_rank)  # the fresh SVD svd_update=recompute takes
    exact.add_rows(P.shape[0])
    exact.add_columns(P.shape[1])
    exact.recompute(P)
    u, s = exact.U, exact.S
    return {
        "seed": seed,
        "shape": list(P.shape),
        "angle": _angle(tpsr.svd_.U, u, k),
        "singular_values": [float(v / s[0]) for v in s[: k + 2]],
    }


def bench_brand(args) -> dict:
    """Online Brand update vs a fresh thin SVD of P_TH after every batch."""
    pomdp = _world("gw25")
    n_total = args.brand_trajectories
    batches = _random_batches(pomdp, n_total, args.seed)
    say(f"[brand] {len(batches)} batches up to {n_total} random trajectories on gw25 ...")
    last = max(1, args.brand_last)
    tpsr, P, totals, per_batch, ref = _brand_stream(
        batches, pomdp, 5, last, args.brand_dense_limit
    )
    k = tpsr.rank
    r_work = tpsr.rank + tpsr.extra_rank
    exact_u, exact_s = ref.get("dense", ref["svds"])

    def angle_of(t) -> float:
        return _angle(t.svd_.U, exact_u, k)

    angle = angle_of(tpsr)
    sv_err = float(np.max(np.abs(tpsr.svd_.S[:k] - exact_s[:k]) / exact_s[0]))
    # Why the angle cannot be tiny: Wedin's theorem bounds the sine of the angle between the
    # rank-k subspaces of P_TH and of the factors by the factors' residuals on their own
    # rank-k subspaces over the gap between their k-th and P_TH's (k+1)-th singular value.
    U_k, S_k, V_k = tpsr.svd_.U[:, :k], tpsr.svd_.S[:k], tpsr.svd_.V[:, :k]
    residual = max(
        np.linalg.norm(P @ V_k - U_k * S_k, 2), np.linalg.norm(P.T @ U_k - V_k * S_k, 2)
    )
    gap = float(S_k[-1] - exact_s[k])
    times = _brand_times(per_batch)
    brand, best = times["brand_seconds"], times["recompute_seconds"]
    extra = []
    for er in args.brand_extra:
        t_er, _, tot_er, pb_er, _ = _brand_stream(batches, pomdp, er, last, 0)
        extra.append(
            {
                "extra_rank": er,
                "brand_seconds": float(np.median(pb_er["brand"])),
                "angle": angle_of(t_er),
            }
        )

    def iterated(counts: list[int], brand: bool) -> list[dict]:
        # Subspace iterations on P_TH after each batch, after Brand's update or instead of it.
        rows = []
        for n_it in counts:
            t_it, _, _, pb_it, _ = _brand_stream(
                batches, pomdp, 5, last, 0, refine=n_it, brand=brand
            )
            seconds = float(np.median(pb_it["brand"]))
            rows.append(
                {
                    "iterations": n_it,
                    "seconds": seconds,
                    "ratio": best / seconds,
                    "angle": angle_of(t_it),
                }
            )
        return rows

    refined = iterated(args.brand_refine, brand=True)
    warm = iterated(args.brand_warm, brand=False)
    # The default update against the fastest recompute at more data (svds' cost grows with
    # P_TH's nonzeros, Brand's mostly with the columns a batch changes).
    scale = []
    for n_more in sorted(set(args.brand_scale) - {n_total}):
        more = _random_batches(pomdp, n_more, args.seed)
        t_n, P_n, _, pb_n, ref_n = _brand_stream(more, pomdp, 5, last, 0)
        u_n = ref_n["svds"][0]
        scale.append(
            {
                "trajectories": n_more,
                "shape": list(P_n.shape),
                "nnz": int(P_n.nnz),
                **_brand_times(pb_n),
                "angle": _angle(t_n.svd_.U, u_n, k),
            }
        )
    learned = [
        _brand_on_learned_data(pomdp, n_total, args.seed + i) for i in range(args.brand_learned)
    ]
    out = {
        "trajectories": n_total,
        "shape": list(P.shape),
        "nnz": int(P.nnz),
        "columns": int(np.median(per_batch["columns"])),
        "repeats": BRAND_REPEATS,
        **times,
        "working_rank": r_work,
        "angle": angle,
        "reference": "dense" if "dense" in ref else "svds",
        "singular_value_rel_error": sv_err,
        "singular_values": [float(v / exact_s[0]) for v in exact_s[: k + 2]],
        "gap": gap / float(exact_s[0]),
        "residual": float(residual / exact_s[0]),
        "wedin_bound": float(residual / gap) if gap > 0 else float("inf"),
        "stats_seconds_total": totals["stats"],
        "brand_seconds_total": totals["brand"],
        "last_batches": last,
        "extra": extra,
        "refined": refined,
        "warm": warm,
        "scale": scale,
        "learned": learned,
    }
    say(f"[brand] P_TH {P.shape[0]}x{P.shape[1]} ({P.nnz} nonzeros) at {n_total} trajectories")
    say(
        f"[brand] per batch (median of last {last}, best of {BRAND_REPEATS} each): Brand update "
        f"{brand * 1e3:.2f} ms; "
        f"recompute svds(k={r_work}) {times['svds_seconds'] * 1e3:.1f} ms, svds(k={k}) "
        f"{times['svds_model_seconds'] * 1e3:.1f} ms"
        + (
            f", dense SVD {times['dense_seconds'] * 1e3:.1f} ms"
            if times["dense_seconds"] is not None
            else ""
        )
    )
    say(
        f"[brand] recompute / Brand = {out['ratio']:.1f}x; largest principal angle between "
        f"the rank-{k} left subspaces (vs the {out['reference']} SVD) {angle:.2e} rad; "
        f"singular values rel. error {sv_err:.1e}"
    )
    say(
        f"[brand] sigma_{k}/sigma_1 = {out['singular_values'][k - 1]:.3f}, sigma_{k + 1}/sigma_1 "
        f"= {out['singular_values'][k]:.3f} (gap {out['gap']:.3f}); the factors' residual on "
        f"their rank-{k} subspaces {out['residual']:.1e} sigma_1; Wedin's bound on the angle "
        f"{out['wedin_bound']:.1e} rad"
    )
    for e in extra:
        say(
            f"[brand] extra_rank {e['extra_rank']:3d}: Brand {e['brand_seconds'] * 1e3:.2f} ms "
            f"per batch, angle {e['angle']:.2e} rad"
        )
    for e in refined:
        say(
            f"[brand] Brand + {e['iterations']} subspace iteration(s) on P_TH: "
            f"{e['seconds'] * 1e3:.2f} ms per batch ({e['ratio']:.1f}x), angle "
            f"{e['angle']:.2e} rad"
        )
    for e in warm:
        say(
            f"[brand] {e['iterations']} subspace iteration(s) on P_TH from the previous "
            f"factors, no Brand: {e['seconds'] * 1e3:.2f} ms per batch ({e['ratio']:.1f}x), "
            f"angle {e['angle']:.2e} rad"
        )
    for e in scale:
        say(
            f"[brand] at {e['trajectories']} trajectories (P_TH {e['shape'][0]}x"
            f"{e['shape'][1]}, {e['nnz']} nonzeros): Brand {e['brand_seconds'] * 1e3:.2f} ms, "
            f"svds(k={r_work}) {e['svds_seconds'] * 1e3:.1f} ms, svds(k={k}) "
            f"{e['svds_model_seconds'] * 1e3:.1f} ms: {e['ratio']:.1f}x, angle "
            f"{e['angle']:.2e} rad"
        )
    return out


# ---------------------------------------------------------------------------------------- ros
def bench_ros(args) -> dict:
    """The same learning run through the nodes and in-process; DDS steps per second."""
    from gdpsr_agent.lab import experiment as cli
    from gdpsr_agent.lab import registry as ex

    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    out_dir = Path(args.out_dir) / "ros"
    options = {"learner": {"fqi_iterations": 100}, "n_eval": 100}
    task = ex.RunTask(
        "gw25", "adaptive", 0.2, 0, args.seed, args.ros_budget, args.ros_budget // 2, options
    )
    say(f"[ros] adaptive gw25 run of {args.ros_budget} trajectories in-process ...")
    local = ex.execute_task(task)
    say(f"[ros] in-process: {local.seconds:.1f} s, success {local.points[-1][1]:.2f}")
    # Both sides are timed `ros_repeats` times and count their fastest run (a run's time
    # swings by a third with the load of a shared machine, the DDS round trips most). The
    # nodes seed themselves and learn in lockstep (sync_learning), so every repeat through
    # ROS learns the same trajectories; each is replayed in-process from its own checkpoint.
    repeats = max(1, int(args.ros_repeats))
    ros_runs, replays = [], []
    for rep in range(repeats):
        say(f"[ros] the same run through the env and agent nodes ({rep + 1}/{repeats}) ...")
        ros = cli.ros_run(task, out_dir / f"learn-{rep}")
        startup = getattr(ros, "startup_seconds", 0.0)
        say(
            f"[ros] through ROS: {ros.seconds:.1f} s ({startup:.1f} s of it from launch to "
            "the agent's first action), success "
            f"{ros.points[-1][1] if ros.points else float('nan'):.2f}"
        )
        same = _replay_in_process(task, out_dir / f"learn-{rep}")
        say(
            f"[ros] the ROS run's own trajectories in-process (same batches, same FQI work): "
            f"{same['seconds']:.1f} s, success {same['success']:.2f}"
        )
        ros_runs.append(ros)
        replays.append(same)
    identical = all(r["digest"] == replays[0]["digest"] for r in replays)
    ros = min(ros_runs, key=lambda r: r.seconds)
    startup = getattr(ros, "startup_seconds", 0.0)
    same = min(replays, key=lambda r: r["seconds"])
    rate = _dds_steps(args, out_dir / "steps", record=True)
    plain = _dds_steps(args, out_dir / "steps-off", record=False)
    rate.update({f"{k}_no_recording": v for k, v in plain.items()})
    out = {
        "budget": args.ros_budget,
        "repeats": repeats,
        "repeats_identical": identical,
        "ros_seconds_all": [r.seconds for r in ros_runs],
        "same_data_seconds_all": [r["seconds"] for r in replays],
        "in_process_seconds": local.seconds,
        "ros_seconds": ros.seconds,
        "same_data_seconds": same["seconds"],
        "same_data_success": same["success"],
        "ratio": ros.seconds / same["seconds"],
        "ratio_independent": ros.seconds / local.seconds,
        "startup_seconds": startup,
        "ros_learn_seconds": getattr(ros, "learn_seconds", None),
        "same_data_learn_seconds": same["learn_seconds"],
        "ratio_after_startup": (ros.seconds - startup) / same["seconds"],
        "ros_success": ros.points[-1][1] if ros.points else None,
        "local_success": local.points[-1][1],
        **rate,
    }
    say(
        f"[ros] ROS / same run in-process = {out['ratio']:.2f}x (ROS / the independent "
        f"in-process run {out['ratio_independent']:.2f}x); env<->agent "
        f"{rate['steps_per_second']:.0f} steps/s over DDS recording the bag, "
        f"{rate['steps_per_second_no_recording']:.0f} steps/s without"
    )
    return out


def _replay_in_process(task, run_dir: Path) -> dict:
    """The ROS run's own learning in-process: its trajectories, its batches, its evaluations.

    The nodes draw their random numbers differently from ``run_learning`` (two processes
    cannot share one stream), so an in-process run of the same seed learns from other
    trajectories and does a different amount of FQI work. This replays the agent's recorded
    trajectories (its checkpoint) through a learner with the agent's parameters, in the
    agent's schedule (first batch, then batches of ``batch``, each one learned and planned
    before the next, as ``sync_learning`` does), evaluating at the same budgets on as many
    in-process episodes; it also samples each batch in-process with the learner's behaviour
    policy (and drops it), so acting costs what it costs in-process. Only the DDS
    round trips, the nodes and the recording are left out: what the ratio measures.
    """
    from gdpsr_agent.checkpoint import load_checkpoint
    from gdpsr_agent.learner import GoalDirectedLearner
    from gdpsr_agent.loop import evaluate

    agent, trajectories, info = load_checkpoint(run_dir / "checkpoint")
    params = info["metadata"]["params"]
    pomdp = _world(task.world)
    learner = GoalDirectedLearner(**agent.get_params())
    rng = np.random.default_rng(task.seed)
    first, size = int(params["first_batch"]), int(params["batch"])
    n_eval, every = int(task.options.get("n_eval", 100)), int(task.eval_every)
    bounds = [0, *range(first, len(trajectories), size), len(trajectories)]
    t0 = time.perf_counter()
    success, learn = float("nan"), 0.0
    for start, end in itertools.pairwise(bounds):
        learner.sample(pomdp, end - start, rng)  # in-process acting, for its cost
        t1 = time.perf_counter()
        learner.partial_fit(trajectories[start:end])
        learner.plan()
        learn += time.perf_counter() - t1
        if end % every == 0 or end == len(trajectories):
            success = evaluate(pomdp, learner.model_, learner.q_, n_eval, rng)
    seconds = time.perf_counter() - t0
    digest = hashlib.sha256()
    for t in trajectories:
        digest.update(np.concatenate([t.actions, t.observations]).tobytes())
        digest.update(t.rewards.tobytes())
    return {
        "seconds": seconds,
        "learn_seconds": learn,
        "success": success,
        "digest": digest.hexdigest(),
    }


def _dds_steps(args, run_dir: Path, record: bool) -> dict:
    """Env <-> agent steps per second while the agent acts at random (regular mode).

    ``record``: the agent records its bag (the default whenever ``checkpoint_dir`` is set, as
    here), or ``bag_path:=off``.
    """
    from gdpsr_agent.tools.demo import Watcher, write_params
    from gdpsr_agent.tools.launch import Launch
    from gdpsr_env.ros import interface as itf
    from gdpsr_msgs.msg import EnvStatus

    if (run_dir / "params.yaml").is_file():  # an earlier benchmark's run: start afresh
        shutil.rmtree(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    n = args.steps_trajectories
    ns = argparse.Namespace(
        world="gw25",
        seed=args.seed,
        mode="regular",
        epsilon=0.2,
        budget=n,
        eval_every=n,
        eval_episodes=1,
        fqi_iterations=1,
        sync_learning=False,  # the DDS loop itself: acting never waits for learning,
        first_batch=n,  # and no learning thread competes for the interpreter in the window
        bag_path="" if record else "off",
    )
    params = run_dir / "params.yaml"
    write_params(params, ns, run_dir)
    launch, watcher = Launch(run_dir, params), Watcher()
    seen: list[tuple[float, int, int]] = []
    watcher.node.create_subscription(
        EnvStatus,
        itf.ENV_STATUS_TOPIC,
        lambda m: seen.append(
            (time.perf_counter(), int(m.actions_executed), int(m.episodes_completed))
        ),
        itf.LATCHED_QOS,
    )
    try:
        launch.start("env")
        # The agent starts once this watcher hears the env (its latched status): otherwise a
        # slow discovery between the two (here 0.1 s or 2.5 s, about half and half) can let
        # the agent finish the window before the watcher hears a status.
        t0 = time.perf_counter()
        while not seen and time.perf_counter() - t0 < 60:
            if launch.dead():
                raise RuntimeError(launch.report_death(*launch.dead()[0]))
            time.sleep(0.05)
        launch.start("agent")
        t0 = time.perf_counter()
        while time.perf_counter() - t0 < 600:
            if launch.dead():
                raise RuntimeError(launch.report_death(*launch.dead()[0]))
            s = watcher.latest()
            if s is not None and s.done:
                break
            time.sleep(0.05)
    finally:
        launch.stop_all()
        watcher.close()
    # Acting only: from the 10th completed episode to the last status before the n-th (nothing
    # is learned before the budget: first_batch = n; statuses counting n episodes may come
    # after the plan at the budget, and would put its time in the window).
    window = [x for x in seen if 10 <= x[2] < n]
    if len(window) < 2:
        return {"steps_per_second": float("nan"), "steps_measured": 0}
    (ta, a0, _), (tb, a1, _) = window[0], window[-1]
    return {
        "steps_per_second": (a1 - a0) / (tb - ta),
        "steps_measured": a1 - a0,
        "steps_seconds": tb - ta,
    }


# --------------------------------------------------------------------------------------- fig2
FIG2_CURVES = [("adaptive", 0.2), ("adaptive", 0.5), ("regular", None)]


def _curve_key(world: str, curve: dict) -> str:
    """``"gw25 adaptive eps=0.2"``: a summary.json curve's name in the fig2 section."""
    eps = curve["epsilon"]
    return f"{world} {curve['mode']}" + ("" if eps is None else f" eps={eps:g}")


def bench_fig2(args) -> dict:
    """Seconds per run of every Figure 2 curve; the full figure's time at 100 runs."""
    from gdpsr_agent.lab import registry as ex

    per_run: dict[str, float] = {}
    measured: dict[str, int] = {}
    wall = {}
    jobs = int(args.fig2_jobs)
    for world in ("gw25", "gw47"):
        summary = Path(args.fig2_from or "", f"fig2-{world}", "summary.json")
        if args.fig2_from and summary.is_file():
            data = json.loads(summary.read_text())
            spec = json.loads(summary.with_name("spec.json").read_text())
            wall[world] = float(spec.get("seconds", float("nan")))
            for c in data["curves"]:
                key = _curve_key(world, c)
                per_run[key], measured[key] = c["seconds_per_run"], c["runs"]
            say(f"[fig2] {world}: read {summary}")
            continue
        spec = ex.ExperimentSpec(
            world=world,
            curves=FIG2_CURVES,
            budget=600,
            eval_every=50,
            runs=args.fig2_runs,
            seed=args.seed,
        )
        say(f"[fig2] {world}: measuring {args.fig2_runs} run(s) per curve with {jobs} job(s) ...")
        result = ex.run_experiment(spec, jobs=jobs)
        wall[world] = result.seconds
        for c in result.summary()["curves"]:
            key = _curve_key(world, c)
            per_run[key], measured[key] = c["seconds_per_run"], c["runs"]
    serial_100 = 100 * sum(per_run.values())
    cores = os.cpu_count() or 1
    out = {
        "seconds_per_run": per_run,
        "runs_measured": measured,
        "wall_seconds": wall,
        "jobs": jobs,
        "serial_hours_100": serial_100 / 3600,
        "parallel_hours_100": serial_100 / cores / 3600,
        "serial_minutes_10": 10 * sum(per_run.values()) / 60,
        "parallel_minutes_10": 10 * sum(per_run.values()) / cores / 60,
        "cores": cores,
        # the wall time of the runs measured (or read), both worlds: with 10 runs per curve and
        # as many jobs as cores this is the 10-run quick version itself, not an extrapolation
        "measured_minutes": sum(wall.values()) / 60,
        "measured_runs": min(measured.values(), default=0),
    }
    # GW-47's runs 0-9 find no goal; a run that does takes several times longer. The committed
    # 100-run Figure 2(d) carries its own times: the 100-run figure with GW-47 at that mix.
    committed = ROOT / "docs" / "results" / "fig2d" / "summary.json"
    if committed.is_file():
        curves = json.loads(committed.read_text())["curves"]
        mix = {_curve_key("gw47", c): c["seconds_per_run"] for c in curves}
        if set(mix) <= set(per_run):
            with_mix = {**per_run, **mix}
            out["committed_gw47_seconds_per_run"] = mix
            out["committed_gw47_runs"] = curves[0]["runs"]
            out["parallel_hours_100_committed_mix"] = 100 * sum(with_mix.values()) / cores / 3600
    if args.fig2_full:
        out["full"] = _fig2_full(args.fig2_full)
    for key, v in per_run.items():
        say(f"[fig2] {key:24s} {v:6.1f} s per run ({measured[key]} runs)")
    say(
        f"[fig2] 100 runs x 6 curves: {out['serial_hours_100']:.1f} h on one core, "
        f"{out['parallel_hours_100']:.1f} h on {cores} cores; 10 runs: "
        f"{out['parallel_minutes_10']:.0f} min on {cores} cores; the runs measured took "
        f"{out['measured_minutes']:.1f} min with {jobs} job(s)"
    )
    return out


def _fig2_full(folders: list[Path]) -> dict:
    """The wall time of a whole measured Figure 2: one experiment folder per world.

    Each folder is a ``scripts/experiment`` output of all its world's curves (``fig2c``:
    GW-25, ``fig2d``: GW-47), run in one go: ``spec.json``'s ``seconds`` is its wall time.
    """
    worlds, total, runs = {}, 0.0, set()
    for folder in folders:
        spec = json.loads((folder / "spec.json").read_text())
        summary = json.loads((folder / "summary.json").read_text())
        seconds = float(spec["seconds"])
        worlds[summary["world"]] = {"folder": str(folder), "seconds": seconds}
        total += seconds
        runs.update(int(c["runs"]) for c in summary["curves"])
    if set(worlds) != {"gw25", "gw47"}:
        raise ValueError(f"--fig2-full needs a GW-25 and a GW-47 folder, got {sorted(worlds)}")
    out = {"worlds": worlds, "hours": total / 3600, "runs": sorted(runs)}
    say(
        f"[fig2] measured Figure 2 ({'/'.join(map(str, out['runs']))} runs per curve): "
        + ", ".join(f"{w} {v['seconds'] / 60:.1f} min" for w, v in worlds.items())
        + f" = {out['hours']:.2f} h"
    )
    return out


# ------------------------------------------------------------------------------------- memory
def _memory_child(n: int, seed: int, batched: bool, queue) -> None:
    import resource
    import tracemalloc

    from gdpsr_agent.fqi import import_trees
    from gdpsr_agent.learner import GoalDirectedLearner
    from gdpsr_agent.loop import sample_trajectories
    from gdpsr_agent.policies import UniformRandomPolicy

    pomdp = _world("gw25")
    trajs = sample_trajectories(pomdp, UniformRandomPolicy(), None, None, n, seed)
    import_trees()  # the imports are in the base, not in what learning allocates
    base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    tracemalloc.start()
    t0 = time.perf_counter()
    lr = GoalDirectedLearner(
        pomdp.n_actions, pomdp.n_observations, mode="regular", random_state=seed
    )
    for i in range(0, n, 10):
        lr.partial_fit(trajs[i : i + 10], plan=False)
        if batched:  # relearn online in batches of 10, as the adaptive loop does
            lr.tpsr_.partial_fit(lr._pending)
            lr._pending = []
    lr.plan()  # (the rest of the) relearn, then one plan on all stored trajectories
    seconds = time.perf_counter() - t0
    _, traced = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    queue.put((n, base / 1024, peak / 1024, lr.n_transitions_, seconds, traced / 2**20))


def bench_memory(args) -> dict:
    """Peak memory of learning N trajectories online in batches of 10, then one plan."""
    return _memory_rows(args, args.memory_sizes, True)


def bench_memory_oneshot(args) -> dict:
    """Peak memory when all N trajectories enter the model in one relearn (regular mode)."""
    return _memory_rows(args, args.memory_oneshot_sizes, False)


def _memory_rows(args, sizes, batched: bool) -> dict:
    ctx = mp.get_context("spawn")
    rows = []
    for n in sizes:
        queue = ctx.Queue()
        proc = ctx.Process(target=_memory_child, args=(n, args.seed, batched, queue))
        proc.start()
        row = None
        try:
            row = queue.get(timeout=900)
        finally:  # interrupted (Ctrl-C, SIGTERM) or timed out: the child ends with the bench
            if row is None:
                proc.terminate()
            proc.join()
        rows.append(row)
        say(
            f"[memory{'' if batched else ' one-shot'}] {row[0]:5d} trajectories ({row[3]} FQI "
            f"tuples): peak allocations while learning {row[5]:.1f} MiB (tracemalloc); peak "
            f"RSS {row[2]:.0f} MiB (after imports and sampling {row[1]:.0f} MiB); learn + plan "
            f"{row[4]:.1f} s"
        )
    return {
        "rows": [
            {
                "trajectories": r[0],
                "base_mib": r[1],
                "peak_mib": r[2],
                "tuples": r[3],
                "seconds": r[4],
                "traced_mib": r[5],
            }
            for r in rows
        ]
    }


# --------------------------------------------------------------------------------------- peer
def bench_peer(args) -> dict:
    """Our learner on PSRToolbox's gridworld (read from ../shared/peer), both modes."""
    from gdpsr_agent.lab import registry as ex
    from gdpsr_env.oracle import mdp_success, pomdp_value

    if not PEER_MAP.is_file():
        say(f"[peer] {PEER_MAP} not found: skipped")
        return {}
    world = str(PEER_MAP)
    pomdp = ex.load_problem(world)
    opt = pomdp_value(pomdp)
    oracle = {
        "mdp": float(mdp_success(pomdp).value),
        "pomdp": float(opt),
        "pomdp_exact": bool(opt.exact),
    }
    say(
        f"[peer] {PEER_MAP.name}: {pomdp.n_states} states, MDP {oracle['mdp']:.3f}, POMDP "
        f"{oracle['pomdp']:.3f} ({'exact' if opt.exact else 'bound'})"
    )
    spec = ex.ExperimentSpec(
        world=world,
        curves=[("regular", None), ("adaptive", 0.2)],
        budget=300,
        eval_every=100,
        runs=args.peer_runs,
        seed=args.seed,
    )
    result = ex.run_experiment(spec, jobs=1, oracle=oracle)
    curves = result.summary()["curves"]
    for c in curves:
        cells = ", ".join(
            f"{n}: {m:.3f} ± {s:.3f}"
            for n, m, s in zip(c["trajectories"], c["mean"], c["std"], strict=True)
        )
        say(
            f"[peer] ours {c['mode']:8s} ({c['runs']} runs, {c['seconds_per_run']:.1f} s/run):"
            f" {cells}"
        )
    say(
        "[peer] PSRToolbox random-then-plan: "
        + ", ".join(f"{n}: {m:.3f} ± {s:.3f} ({t:.0f} s)" for n, (m, s, t) in PEER_NUMBERS.items())
    )
    return {"oracle": oracle, "curves": curves, "runs": args.peer_runs}


# ------------------------------------------------------------------------------------ profile
def bench_profile(args) -> dict:
    """Pyinstrument of one adaptive GW-25 run; the learner's own timing split."""
    from pyinstrument import Profiler

    profiler = Profiler(interval=0.005)
    profiler.start()
    lr, _, seconds = learn("gw25", "adaptive", args.profile_budget, args.seed)
    profiler.stop()
    text = profiler.output_text(unicode=False, color=False, show_all=False)
    Path(args.out_dir).mkdir(parents=True, exist_ok=True)
    (Path(args.out_dir) / "profile.txt").write_text(text)
    say(text[:6000])
    return {"seconds": seconds, "timings": lr.total_timings_, "budget": args.profile_budget}


def split_run(args) -> dict:
    """The learner's timing split over one adaptive GW-25 run (cheap profile)."""
    lr, _, seconds = learn("gw25", "adaptive", args.split_budget, args.seed)
    t = dict(lr.total_timings_)
    say(
        f"[split] adaptive gw25 {args.split_budget} trajectories: {seconds:.1f} s = relearn "
        f"{t['relearn']:.1f} + filter {t['filter']:.1f} + FQI {t['fqi']:.1f} + sampling and "
        f"evaluation {seconds - t['relearn'] - t['replan']:.1f}"
    )
    return {"seconds": seconds, **t, "budget": args.split_budget}


# ---------------------------------------------------------------------------------- markdown
def _fmt(v, spec=".2f"):
    return "n/a" if v is None or (isinstance(v, float) and not np.isfinite(v)) else format(v, spec)


def machine_probe(repeats: int = 3) -> float:
    """Seconds of a fixed reference workload: scikit-learn's Extra-Trees on fixed data.

    The kind of work that dominates a learning run (25 trees, n_min 15, all features, on 6600
    rows of [state, action]), independent of this project's code, so that runs of the script
    at different times or on different code can be put side by side: this machine's speed
    varies by a third from one hour to the next. The fastest of ``repeats`` fits.
    """
    from sklearn.ensemble import ExtraTreesRegressor

    rng = np.random.default_rng(0)
    X = np.column_stack([rng.random((6600, 3)), rng.integers(0, 4, 6600)])
    y = np.sin(4 * X[:, 0]) + X[:, 3] * X[:, 1] + 0.1 * rng.standard_normal(6600)
    best = float("inf")
    for _ in range(repeats):
        forest = ExtraTreesRegressor(
            n_estimators=25, min_samples_split=15, max_features=None, random_state=0
        )
        t0 = time.perf_counter()
        forest.fit(X, y)
        best = min(best, time.perf_counter() - t0)
    return best


def _load_text(load: dict | None) -> str:
    """The load averages and the machine's speed around the run (both skew the times)."""
    if not load:
        return ""
    text = (
        f"; 1-minute load average {load['start']:.2f} when the script started, "
        f"{load['end']:.2f} when it ended"
    )
    if "probe_start" in load:
        text += (
            f"; a fixed reference workload (`machine_probe`: 25 scikit-learn Extra-Trees on fixed "
            f"data) took {load['probe_start']:.3f} s at the start and {load['probe_end']:.3f} s "
            "at the end — compare it before comparing times of two runs"
        )
    return text


def _repeats_text(r: dict) -> str:
    """The sentence on how many times each side of the ROS ratio was timed."""
    if r.get("repeats", 1) <= 1:
        return ""
    runs = ", ".join(f"{v:.1f}" for v in r["ros_seconds_all"])
    replays = ", ".join(f"{v:.1f}" for v in r["same_data_seconds_all"])
    same = (
        "all of them learned the same trajectories"
        if r["repeats_identical"]
        else "they did not all learn the same trajectories (each was replayed from its own)"
    )
    return (
        f"Each side is the fastest of {r['repeats']} runs (through ROS {runs} s; in-process "
        f"replays {replays} s; {same}). "
    )


def _added_text(r: dict) -> str:
    """The sentence splitting what the ROS run adds to its in-process replay."""
    added = r["ros_seconds"] - r.get("same_data_seconds", r["ros_seconds"])
    startup = r.get("startup_seconds", 0.0)
    text = f"What the nodes add ({added:.1f} s): {startup:.1f} s of start-up; "
    ros_learn, same_learn = r.get("ros_learn_seconds"), r.get("same_data_learn_seconds")
    if ros_learn is not None and same_learn is not None:
        rest = added - startup - (ros_learn - same_learn)
        text += (
            f"the learner's own relearn and replan took {ros_learn:.1f} s in the agent node "
            f"against {same_learn:.1f} s in-process for the same work (in the node it shares "
            "the interpreter with the acting threads, and the checkpoint saved after every "
            f"plan is written while the next batch is acted); the other {rest:.1f} s are "
        )
    else:
        text += "the rest is "
    return text + (
        "the lockstep DDS round trips of every training and evaluation step (at about the "
        "rate below, plus the decision), which do not shrink when learning gets faster."
    )


def _fastest_under(rows: list[dict]) -> str:
    """How much faster than recomputing the fastest row under the target's 1e-6 rad is."""
    meeting = [e["ratio"] for e in rows if e["angle"] < 1e-6]
    if not meeting:
        return "none of them reaches 1e-6 rad"
    return (
        f"the fastest of them under 1e-6 rad runs at {max(meeting):.1f}× the speed of recomputing"
    )


def _iterations_table(what: str, rows: list[dict]) -> list[str]:
    """Markdown table of the subspace-iteration rows, then a blank line."""
    head = [f"| {what} | ms per batch | recompute / it | angle (rad) |", "|---|---|---|---|"]
    body = [
        f"| {e['iterations']} | {e['seconds'] * 1e3:.2f} | {e['ratio']:.1f}× | {e['angle']:.2e} |"
        for e in rows
    ]
    return [*head, *body, ""]


def _brand_angle_text(b: dict) -> str:
    """The paragraph on why the online factors' angle is what it is."""
    text = (
        "The angle is the truncation error of a rank-limited incremental SVD (each update "
        "drops the part of the residual beyond the working rank; it is not a numerical fault)"
    )
    if "gap" not in b:  # a bench.json from before these figures were kept
        return text + ": it shrinks as more triplets are kept, at a cost:"
    sv = b["singular_values"]
    return text + (
        ", and this matrix magnifies it: the rank-3 subspace is poorly separated from the "
        f"next direction (σ3/σ1 = {sv[2]:.3f}, σ4/σ1 = {sv[3]:.3f}, a gap of {b['gap']:.3f} "
        "σ1). By Wedin's theorem the sine of the angle is at most the factors' residual on "
        f"their own rank-3 subspaces ({b['residual']:.1e} σ1 here) over that gap, "
        f"{b['wedin_bound']:.1e} rad (the measured angle is well inside it); for the bound to "
        f"promise 1e-6 rad that residual would have to be below about {1e-6 * b['gap']:.0e} "
        "σ1. The angle shrinks as more triplets are kept, each of them costing time:"
    )


def _now() -> str:
    return time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())


def write_markdown(path: Path, res: dict, args) -> None:
    """BENCHMARKS.md from the measured numbers."""
    L = [
        "# Benchmarks",
        "",
        f"Produced by `scripts/bench` on {res.get('date') or _now()}"
        f" ({platform.processor() or platform.machine()}, {os.cpu_count()} cores, Python "
        f"{platform.python_version()}{_load_text(res.get('load'))}). Every ratio is measured in "
        "one run of the script on this machine; rerun `scripts/bench` to refresh (`--help` for "
        "scale options).",
        "",
    ]
    L += ["## Summary", "", "| benchmark | target | measured | met |", "|---|---|---|---|"]
    if "fqi" in res:
        f = res["fqi"]
        if "ratio_mushroom" in f:
            ok = f["ratio_mushroom"] >= 10 and f["mushroom_identical"]
            L.append(
                f"| frozen-structure FQI vs refitting every tree every iteration as MushroomRL "
                f"does (GW-25, {f['trajectories']} traj.) | ≥ 10× at equal success | "
                f"{f['ratio_mushroom']:.1f}× (success {f['frozen']['success']:.3f} vs "
                f"{f['mushroom']['success']:.3f}); vs our own refit, the algorithm's share "
                f"alone: {f['ratio']:.1f}× | {'yes' if ok else 'no'} |"
            )
        else:
            L.append(
                f"| frozen-structure FQI vs refit every iteration (GW-25, "
                f"{f['trajectories']} traj.) | ≥ 10× at equal success | "
                f"{f['ratio']:.1f}× (success {f['frozen']['success']:.3f} vs "
                f"{f['refit']['success']:.3f}) | {'yes' if f['ratio'] >= 10 else 'no'} |"
            )
    if "brand" in res:
        b = res["brand"]
        ok = b["ratio"] >= 5 and b["angle"] < 1e-6
        L.append(
            f"| Brand update vs SVD recompute per iteration ({b['trajectories']} traj.) | "
            f"≥ 5×, angle < 1e-6 rad | {b['ratio']:.1f}×, angle {b['angle']:.1e} rad | "
            f"{'yes' if ok else 'no'} |"
        )
    if "ros" in res:
        r = res["ros"]
        L.append(
            f"| learning run through the ROS nodes vs in-process ({r['budget']} traj.) | "
            f"≤ 1.5× | {r['ratio']:.2f}× | {'yes' if r['ratio'] <= 1.5 else 'no'} |"
        )
        rec, off = r["steps_per_second"], r.get("steps_per_second_no_recording", float("nan"))
        L.append(
            f"| env↔agent steps/s over DDS (loopback) | ≥ 1000/s | "
            f"{_fmt(rec, '.0f')}/s recording the bag, {_fmt(off, '.0f')}/s not | "
            f"{'yes' if rec >= 1000 else 'no'} / {'yes' if off >= 1000 else 'no'} |"
        )
    if "fig2" in res:
        g = res["fig2"]
        full = g.get("full")
        if full and full["runs"] == [100]:
            hours, how = full["hours"], "measured: the whole figure, run in one go"
        else:
            hours = g.get("parallel_hours_100_committed_mix", g["parallel_hours_100"])
            basis = "GW-47 at its committed 100 runs' mix"
            how = "extrapolated; " + (basis if "committed_gw47_runs" in g else "runs 0–9")
        L.append(
            f"| Figure 2 at 100 runs (6 curves), {g['cores']} cores | ≤ 1 h | "
            f"{hours:.2f} h ({how}) | {'yes' if hours <= 1 else 'no'} |"
        )
        direct = g.get("measured_runs") == 10 and g.get("jobs") == g["cores"]
        minutes = g["measured_minutes"] if direct else g["parallel_minutes_10"]
        L.append(
            f"| Figure 2 at 10 runs, {g['cores']} cores | ≤ 5 min | "
            f"{minutes:.1f} min ({'measured' if direct else 'extrapolated'}) | "
            f"{'yes' if minutes <= 5 else 'no'} |"
        )
    L.append("")
    if "split" in res or "profile" in res:
        L += ["## Where the time goes", ""]
        if "split" in res:
            s = res["split"]
            other = s["seconds"] - s["relearn"] - s["replan"]
            L += [
                f"One adaptive GW-25 run of {s['budget']} trajectories (the learner's own "
                f"timers): {s['seconds']:.1f} s = FQI {s['fqi']:.1f} s "
                f"({100 * s['fqi'] / s['seconds']:.0f} %), relearn (statistics + Brand + "
                f"model) {s['relearn']:.1f} s ({100 * s['relearn'] / s['seconds']:.0f} %), "
                f"filtering for FQI {s['filter']:.2f} s, sampling and evaluation "
                f"{other:.1f} s ({100 * other / s['seconds']:.0f} %).",
                "",
            ]
        L += [PROFILE_NOTE, ""]
    if "fqi" in res:
        f = res["fqi"]
        L += [
            "## Frozen-structure FQI vs refitting",
            "",
            f"Data: {f['trajectories']} goal-directed GW-25 trajectories ({f['tuples']} FQI "
            "tuples), filtered with that run's final TPSR; both FQIs: 100 iterations at most, "
            "25 trees, n_min 15, tol 1e-4, same seed; frozen grows trees for 10 iterations "
            "then refreshes leaf values. Success: greedy policy, "
            f"{args.fqi_repeats} seeds x {args.fqi_episodes} episodes. Seconds: the median "
            f"over the seeds of the fastest of {max(1, args.fqi_timings)} fits of each seed.",
            "",
            "| FQI | seconds per plan | iterations | success |",
            "|---|---|---|---|",
            f"| frozen | {f['frozen']['seconds']:.2f} | {f['frozen']['iterations']} | "
            f"{f['frozen']['success']:.3f} |",
            f"| refit (ours) | {f['refit']['seconds']:.2f} | {f['refit']['iterations']} | "
            f"{f['refit']['success']:.3f} |",
        ]
        if "mushroom" in f:
            m = f["mushroom"]
            L.append(
                f"| refit as MushroomRL does | {m['seconds']:.2f} | {m['iterations']} | "
                f"{m['success']:.3f} |"
            )
        if "frozen_grow5" in f:
            g5 = f["frozen_grow5"]
            L.append(
                f"| frozen, 5 growing iterations | {g5['seconds']:.2f} | {g5['iterations']} | "
                f"{g5['success']:.3f} |"
            )
        L.append("")
        if "mushroom" in f:
            L += [
                "Refit as MushroomRL does: its `FQI` loop, a new scikit-learn "
                "`ExtraTreesRegressor.fit` on [s, a] every iteration and `predict` on every "
                "successor for every action, with our settings and tree seed, for as many "
                "iterations as our refit ran. Its trees are our refit's bit for bit: the "
                "Q-values on every state and successor are "
                + ("identical" if f["mushroom_identical"] else "NOT identical")
                + " in this run, so its success is our refit's. Frozen vs it: "
                f"{f['ratio_mushroom']:.1f}× — the target's baseline. Part of that is "
                "implementation that our refit shares (each tree built by scikit-learn's "
                "builder directly, Q evaluated once per state distinct in float32): our refit "
                f"is {f['mushroom']['seconds'] / f['refit']['seconds']:.1f}× faster than "
                "MushroomRL's loop for the same trees.",
                "",
            ]
        L += [
            f"Frozen vs our own refit, the algorithm's share alone: {f['ratio']:.1f}×; success "
            f"difference {f['success_gap']:+.3f} (standard "
            f"error {f['success_gap_se']:.3f}). That ratio is bounded by the iteration counts: "
            "frozen still grows 10 forests, refit grows one per iteration it runs, so "
            "the speed-up is at most about iterations/10 plus the cheap leaf refreshes; "
            "it sits near 10× and one run of this script can land on either side of 10×.",
            "",
        ]
        if "frozen_grow5" in f:
            L += [
                f"With 5 growing iterations (`grow_iterations:=5`, not the default): "
                f"{f['ratio_grow5']:.1f}×, success difference to refit "
                f"{f['success_gap_grow5']:+.3f} (standard error "
                f"{f['success_gap_se_grow5']:.3f}) on this one data set. Whole learning runs "
                "with it are compared in EXPERIMENTS.md (*Ablation: growing iterations*); the "
                "default stays 10.",
                "",
            ]
    if "brand" in res:
        b = res["brand"]
        L += [
            "## Online Brand update vs recomputing the SVD",
            "",
            f"P_TH at {b['trajectories']} uniformly random GW-25 trajectories: "
            f"{b['shape'][0]} tests x {b['shape'][1]} histories, {b['nnz']} nonzeros. Per "
            f"batch of 10 trajectories (median over the last {b['last_batches']} batches of the "
            f"fastest of {b.get('repeats', 1)} runs of each update, and of each recompute, "
            "from the same state): "
            f"Brand update {b['brand_seconds'] * 1e3:.2f} ms; recompute with ARPACK "
            f"`svds`: the {b.get('working_rank', 8)} triplets the update keeps "
            f"{b['svds_seconds'] * 1e3:.1f} ms, the 3 the model uses "
            f"{b['svds_model_seconds'] * 1e3:.1f} ms"
            + (
                f", dense LAPACK SVD {b['dense_seconds'] * 1e3:.1f} ms"
                if b["dense_seconds"]
                else ""
            )
            + f". Ratio (fastest recompute / Brand) {b['ratio']:.1f}×. Largest principal "
            f"angle between the rank-3 left singular subspaces of the online factors and of "
            f"the recomputed ({b['reference']}) SVD: {b['angle']:.2e} rad; leading singular "
            f"values agree to {b['singular_value_rel_error']:.1e} (relative). Whole relearn "
            f"over the run: statistics {b['stats_seconds_total']:.2f} s, Brand "
            f"{b['brand_seconds_total']:.2f} s.",
            "",
            _brand_angle_text(b),
            "",
            "| extra triplets kept (working rank = 3 + extra) | Brand ms per batch | "
            "angle (rad) |",
            "|---|---|---|",
            f"| 5 (default) | {b['brand_seconds'] * 1e3:.2f} | {b['angle']:.2e} |",
        ]
        L += [
            f"| {e['extra_rank']} | {e['brand_seconds'] * 1e3:.2f} | {e['angle']:.2e} |"
            for e in b.get("extra", [])
        ]
        L.append("")
        if b.get("refined"):
            L += [
                "An online update can also be made exact to a tolerance: after each Brand "
                "update, build P_TH from the statistics (they are kept anyway) and run a few "
                "block subspace iterations against it from the updated factors (Rayleigh-Ritz; "
                "the error shrinks by about (σ9/σ3)² per iteration at working rank 8); "
                f"{_fastest_under(b['refined'])}:",
                "",
                *_iterations_table("Brand + subspace iterations on P_TH", b["refined"]),
            ]
        if b.get("warm"):
            L += [
                "Dropping Brand altogether, the cheapest exact-to-a-tolerance online scheme "
                "measured here: the same iterations started from the previous batch's factors "
                "alone (new histories' rows zero; Brand only for the first batch). Every batch "
                "still assembles P_TH and multiplies by it and by its transpose in every "
                f"iteration; {_fastest_under(b['warm'])}. For scale: Brand's own truncated "
                f"update above takes {b['brand_seconds'] * 1e3:.2f} ms: its small dense "
                f"factorisations grow with the {b['columns']} columns a batch changes (the "
                "short histories that every trajectory passes through), so a few exact "
                "iterations cost about what it costs:",
                "",
                *_iterations_table(
                    "subspace iterations from the previous factors, no Brand", b["warm"]
                ),
            ]
        if b.get("scale"):
            rows = [b] + b["scale"]
            L += [
                "With more data the update gains on recomputing: svds' cost grows with the "
                "nonzeros of P_TH, Brand's mostly with the columns a batch changes and the "
                "tests it spans (same random-policy data, each row its own run up to that "
                "many trajectories; the angle against svds):",
                "",
                "| trajectories | P_TH | nonzeros | Brand ms per batch | svds, working rank, "
                "ms | svds, rank 3, ms | fastest recompute / Brand | angle (rad) |",
                "|---|---|---|---|---|---|---|---|",
                *(
                    f"| {e['trajectories']} | {e['shape'][0]} x {e['shape'][1]} | {e['nnz']} "
                    f"| {e['brand_seconds'] * 1e3:.2f} | {e['svds_seconds'] * 1e3:.1f} | "
                    f"{e['svds_model_seconds'] * 1e3:.1f} | {e['ratio']:.1f}× | "
                    f"{e['angle']:.2e} |"
                    for e in rows
                ),
                "",
            ]
        learned = b.get("learned") or []
        if learned:
            plural = "s" if len(learned) > 1 else ""
            angles = ", ".join(f"{e['angle']:.1e}" for e in learned)
            sv3 = ", ".join(f"{e['singular_values'][2]:.3f}" for e in learned)
            sv4 = ", ".join(f"{e['singular_values'][3]:.3f}" for e in learned)
            L += [
                "The figures above are on uniformly random data. On a learner's own data, at the "
                f"end of {len(learned)} goal-directed learning run{plural} "
                "(GW-25, ε = 0.2, "
                f"{b['trajectories']} trajectories each, seed{plural} "
                f"{', '.join(str(e['seed']) for e in learned)}), Brand's rank-3 subspace is "
                f"{angles} rad from svds' (σ3/σ1 = {sv3}; σ4/σ1 = {sv4}).",
                "",
            ]
        L += [
            "Whether the truncation error costs the agent anything is measured on whole "
            "learning runs: the learner's `svd_update=recompute` takes the recompute above "
            "(svds of the working rank, `IncrementalSVD.recompute`) after every batch instead "
            "of Brand's update; see EXPERIMENTS.md, *Ablation: Brand's update vs a fresh SVD "
            "per batch*.",
            "",
        ]
    if "ros" in res:
        r = res["ros"]
        L += [
            "## Through the ROS nodes vs in-process",
            "",
            f"Adaptive GW-25, ε = 0.2, {r['budget']} trajectories, 100 FQI iterations, "
            "evaluated at half and at the end: through the env and agent nodes "
            f"{r['ros_seconds']:.1f} s including node start-up and discovery (success "
            f"{_fmt(r['ros_success'])}). The same run in-process — the agent's own "
            "trajectories (from its checkpoint) learned in its batches with its parameters, "
            "so the same FQI work, each batch also sampled in-process for the cost of acting, "
            f"the same evaluations — {_fmt(r.get('same_data_seconds'), '.1f')} s. Ratio "
            f"**{r['ratio']:.2f}×**; without the {r.get('startup_seconds', 0):.1f} s from "
            "launch to the agent's first action (process starts, imports, env↔agent "
            "discovery) "
            f"{r.get('ratio_after_startup', 0):.2f}×. An independent in-process run of the "
            f"same seed took {r['in_process_seconds']:.1f} s (success "
            f"{r['local_success']:.2f}; ratio {_fmt(r.get('ratio_independent'))}×): the nodes "
            "draw their random numbers differently, so it learns from other trajectories "
            "and does a different amount of FQI work; the ratio is taken on the same data. "
            + _repeats_text(r)
            + _added_text(r)
            + " Each node takes its step messages in a thread of its own, outside rclpy's "
            "executor, and packs and unpacks them as CDR bytes (`gdpsr_env.ros.dedicated`, "
            "`gdpsr_env.ros.wire`): what a step costs is the two publishes, the two takes and "
            "wake-ups, the env's simulator step and the agent's decision (filter update, "
            "Q-values of one state, ε-greedy).",
            "",
            f"Env↔agent steps over DDS on loopback while the agent acts at random (regular "
            f"mode, no planning in the window): {r.get('steps_measured', 0)} steps in "
            f"{_fmt(r.get('steps_seconds'), '.1f')} s = "
            f"**{_fmt(r['steps_per_second'], '.0f')} steps/s** with the agent recording its "
            "bag (the default whenever `checkpoint_dir` is set: every trajectory's chunk "
            "flushed, and fsynced in a background thread), and "
            f"{r.get('steps_measured_no_recording', 0)} steps in "
            f"{_fmt(r.get('steps_seconds_no_recording'), '.1f')} s = "
            f"**{_fmt(r.get('steps_per_second_no_recording'), '.0f')} steps/s** with "
            "`bag_path:=off` (one action message and one observation message per step, "
            "request/answer in lockstep).",
            "",
        ]
    if "fig2" in res:
        g = res["fig2"]
        L += [
            "## Figure 2 time",
            "",
            "| curve | seconds per run | runs measured |",
            "|---|---|---|",
        ]
        L += [
            f"| {k} | {v:.1f} | {g['runs_measured'][k]} |" for k, v in g["seconds_per_run"].items()
        ]
        L += [
            "",
            f"Six curves x 100 runs = {g['serial_hours_100']:.1f} core-hours: "
            f"{g['parallel_hours_100']:.1f} h on {g['cores']} cores (runs are independent; "
            f"`scripts/experiment --jobs {g['cores']}` or a Dask cluster with "
            "`--scheduler`). The 10-run version: "
            f"{g['parallel_minutes_10']:.0f} min on {g['cores']} cores by the same sum; the "
            f"runs measured here ({g.get('measured_runs', '?')} per curve, {g['jobs']} job(s) at "
            f"a time) took {_fmt(g.get('measured_minutes'), '.1f')} min of wall time.",
            "",
        ]
        if g.get("full"):
            full = g["full"]
            L += [
                f"The whole Figure 2 at {'/'.join(map(str, full['runs']))} runs per curve, "
                "measured: "
                + ", ".join(
                    f"{w} (`{v['folder']}`) {v['seconds'] / 60:.1f} min"
                    for w, v in full["worlds"].items()
                )
                + f", **{full['hours']:.2f} h** in all, each world's curves run in one "
                "`scripts/experiment` call (its `spec.json` carries the wall time).",
                "",
            ]
        if "parallel_hours_100_committed_mix" in g:
            mix = g["committed_gw47_seconds_per_run"]
            L += [
                "GW-47's seconds per run have a heavy tail: a run whose exploration finds the "
                "goal takes several times longer, and runs 0–9 find none, so the sum above "
                f"understates 100 runs. The committed {g['committed_gw47_runs']}-run Figure 2(d) "
                "(`docs/results/fig2d`, with the times of the run that produced it) took "
                + ", ".join(f"{v:.1f} s ({k})" for k, v in mix.items())
                + " per run; with those for GW-47 and this run's GW-25 times, the full Figure 2 "
                f"at 100 runs is **{g['parallel_hours_100_committed_mix']:.2f} h** on "
                f"{g['cores']} cores.",
                "",
            ]
    for key in ("memory", "memory_oneshot"):
        if key not in res:
            continue
        how = (
            "relearn online in batches of 10 (as the adaptive loop does), then one plan"
            if key == "memory"
            else "all of them enter the model in one relearn, then one plan (what the regular "
            "learner does when it is evaluated only at the end)"
        )
        L += [
            "## Peak memory against trajectories"
            + ("" if key == "memory" else " (one-shot relearn)"),
            "",
            f"Fresh process per size: N uniformly random GW-25 trajectories; {how} (100 FQI "
            "iterations). Peak of the allocations made while learning (tracemalloc, which "
            "numpy reports to) and the process's peak resident set size (of which ~180 MiB "
            "are the interpreter, numpy, scipy and scikit-learn).",
            "",
            "| trajectories | FQI tuples | peak allocations while learning (MiB) | "
            "peak RSS (MiB) | seconds |",
            "|---|---|---|---|---|",
        ]
        L += [
            f"| {r['trajectories']} | {r['tuples']} | {r['traced_mib']:.1f} | "
            f"{r['peak_mib']:.0f} | {r['seconds']:.1f} |"
            for r in res[key]["rows"]
        ]
        L.append("")
    if res.get("peer"):
        p = res["peer"]
        L += [
            "## Our learner on PSRToolbox's gridworld",
            "",
            "World read from `../shared/peer/psrtoolbox-gridworld.map` (not copied into this "
            f"repository): MDP bound {p['oracle']['mdp']:.3f}, POMDP optimum "
            f"{p['oracle']['pomdp']:.3f}. Success = fraction of 100 greedy test episodes of "
            "length 11 reaching G, mean ± std over runs.",
            "",
            "| learner | 100 traj. | 200 traj. | 300 traj. | s per run |",
            "|---|---|---|---|---|",
            "| PSRToolbox, random then plan (rank 5, 10 seeds) | "
            + " | ".join(f"{m:.3f} ± {s:.3f}" for m, s, _ in PEER_NUMBERS.values())
            + " | 39 |",
            "| PSRToolbox, goal-directed | diverged (~1e194), crashed at 150-180 | | | |",
        ]
        for c in p["curves"]:
            vals = dict(zip(c["trajectories"], zip(c["mean"], c["std"], strict=True), strict=True))
            name = (
                "ours, regular (random then plan, rank 3)"
                if c["mode"] == "regular"
                else f"ours, goal-directed ε = {c['epsilon']:g}"
            )
            L.append(
                f"| {name} ({c['runs']} runs) | "
                + " | ".join(
                    f"{vals[n][0]:.3f} ± {vals[n][1]:.3f}" if n in vals else ""
                    for n in (100, 200, 300)
                )
                + f" | {c['seconds_per_run']:.1f} |"
            )
        L.append("")
    path.write_text("\n".join(L) + "\n")


PROFILE_NOTE = (
    "pyinstrument on one adaptive GW-25 run of 600 trajectories (seed 0; `scripts/bench "
    "--profile` runs the same at `--profile-budget`), 33.1 s under the profiler on "
    "2026-12-17: 71 % is scikit-learn's Cython tree builder itself (25 trees per growth, 10 "
    "growths per plan, one plan per batch of 10 trajectories, so 51 plans, each on every "
    "stored trajectory); 11.5 % the new trees' leaf indices on the distinct [state, action] "
    "rows (scikit-learn's `Tree.apply`); 4 % the frozen iterations (two sparse products per "
    "iteration on those indices); the distinct rows and the targets 2.5 %; the online TPSR "
    "update 2.5 %, sampling and evaluation 2.7 %. Before the FQI changes of 2026-12-17 the "
    "same run took 50.1 s under the profiler: cloning and re-validating the 25-tree forest at "
    "every growth was a third of the growth time, the training inputs were predicted "
    "separately from the successors, a new `RandomState(seed)` per tree (~125 µs each, "
    "12,075 trees) was another 5 %, and the estimator's own `fit` around the builder (tags, "
    "parameter and pruning checks) 5 % more: each tree's state now comes from re-seeding one "
    "instance (2 µs), and the tree is built by scikit-learn's builder called directly. Those "
    "are gone and the results are bit-for-bit the same (the committed runs reproduce "
    "exactly); what is left is the tree builder itself and its leaf lookups, so the remaining "
    "levers change the algorithm (growths per plan, trees per forest, plans per run), which "
    "this project has not done to meet a speed target (EXPERIMENTS.md, *Ablation: growing "
    "iterations*)."
)


# --------------------------------------------------------------------------------------- main
#: Every section of the script, in the order a full run measures them.
SECTIONS = {
    "split": split_run,
    "fqi": bench_fqi,
    "brand": bench_brand,
    "ros": bench_ros,
    "fig2": bench_fig2,
    "memory": bench_memory,
    "memory_oneshot": bench_memory_oneshot,
    "peer": bench_peer,
}


def parse_args(argv):
    """Command line of ``scripts/bench``."""
    p = argparse.ArgumentParser(prog="scripts/bench", description=__doc__.split("\n\n")[0])
    p.add_argument("--only", nargs="+", choices=SECTIONS, help="run only these sections")
    p.add_argument("--skip", nargs="+", default=[], choices=SECTIONS)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, default=ROOT / "BENCHMARKS.md", help="markdown output")
    p.add_argument(
        "--out-dir", type=Path, default=ROOT / "runs" / "bench", help="logs and profile"
    )
    p.add_argument("--fqi-trajectories", type=int, default=300)
    p.add_argument("--fqi-repeats", type=int, default=3)
    p.add_argument(
        "--fqi-timings",
        type=int,
        default=2,
        help="fit each FQI variant and seed this many times and count the fastest",
    )
    p.add_argument("--fqi-episodes", type=int, default=500)
    p.add_argument("--brand-trajectories", type=int, default=600)
    p.add_argument(
        "--brand-last",
        type=int,
        default=5,
        help="time the recompute on the last this many batches",
    )
    p.add_argument(
        "--brand-extra",
        type=int,
        nargs="*",
        default=[20, 60],
        help="also measure the Brand update keeping this many extra triplets",
    )
    p.add_argument(
        "--brand-refine",
        type=int,
        nargs="*",
        default=[1, 2, 3],
        help="also measure Brand followed by this many subspace iterations against P_TH",
    )
    p.add_argument(
        "--brand-learned",
        type=int,
        default=3,
        help="also measure Brand's angle at the end of this many goal-directed learning runs "
        "(eps 0.2, --brand-trajectories each, seeds --seed, --seed + 1, ...)",
    )
    p.add_argument(
        "--brand-warm",
        type=int,
        nargs="*",
        default=[2, 3, 4],
        help="also measure this many subspace iterations against P_TH from the previous "
        "factors, without Brand",
    )
    p.add_argument(
        "--brand-scale",
        type=int,
        nargs="*",
        default=[1200, 2000],
        help="also measure the default update against the fastest recompute at these many "
        "trajectories",
    )
    p.add_argument(
        "--brand-dense-limit",
        type=int,
        default=4_000_000,
        help="also time a dense SVD when P_TH has at most this many entries",
    )
    p.add_argument(
        "--ros-repeats",
        type=int,
        default=2,
        help="time the run through ROS and its in-process replay this many times each and "
        "count the fastest of each",
    )
    p.add_argument(
        "--ros-budget",
        type=int,
        default=600,
        help="trajectories of the ROS learning run (evaluated at half and at the end)",
    )
    p.add_argument("--steps-trajectories", type=int, default=300)
    p.add_argument(
        "--fig2-runs",
        type=int,
        default=10,
        help="runs per curve to measure (10: the quick version itself)",
    )
    p.add_argument(
        "--fig2-from",
        type=Path,
        help="read seconds per run from scripts/experiment outputs "
        "DIR/fig2-gw25 and DIR/fig2-gw47 instead of measuring",
    )
    p.add_argument(
        "--fig2-full",
        type=Path,
        nargs=2,
        metavar=("GW25_DIR", "GW47_DIR"),
        help="also report the wall time of a whole measured Figure 2: the scripts/experiment "
        "outputs of all GW-25 curves (fig2c) and all GW-47 curves (fig2d)",
    )
    p.add_argument(
        "--fig2-jobs",
        type=int,
        default=os.cpu_count() or 1,
        help="jobs to measure with (default: all cores), or those --fig2-from's outputs ran with",
    )
    p.add_argument("--memory-sizes", type=int, nargs="+", default=[100, 500, 1000, 2000])
    p.add_argument("--memory-oneshot-sizes", type=int, nargs="+", default=[100, 500, 1000])
    p.add_argument("--peer-runs", type=int, default=5)
    p.add_argument("--split-budget", type=int, default=300)
    p.add_argument("--profile", action="store_true", help="also run pyinstrument")
    p.add_argument("--profile-budget", type=int, default=200)
    return p.parse_args(argv)


def main(argv=None) -> int:
    """Run the benchmarks; print and write BENCHMARKS.md."""
    args = parse_args(argv)
    interrupt_on_sigterm()  # SIGTERM (e.g. from `timeout`) stops the worker processes too
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    os.environ.setdefault("ROS_DOMAIN_ID", str(1 + os.getpid() % 100))  # no cross-talk
    wanted = [s for s in (args.only or SECTIONS) if s not in args.skip]
    previous = {}
    json_path = args.out_dir / "bench.json"
    if args.only and json_path.is_file():  # keep the other sections' last numbers
        previous = json.loads(json_path.read_text())
    res = dict(previous)
    res["date"] = _now()  # the report is dated by when its numbers were measured
    t0 = time.perf_counter()
    load = {"start": os.getloadavg()[0], "probe_start": machine_probe()}
    for name in wanted:
        t = time.perf_counter()
        res[name] = SECTIONS[name](args)
        say(f"   ({name}: {time.perf_counter() - t:.0f} s)\n")
    if args.profile:
        res["profile"] = bench_profile(args)
    res["load"] = {**load, "end": os.getloadavg()[0], "probe_end": machine_probe()}
    args.out_dir.mkdir(parents=True, exist_ok=True)
    json_path.write_text(json.dumps(res, indent=2, default=float) + "\n")
    write_markdown(args.out, res, args)
    say(f"benchmarks done in {time.perf_counter() - t0:.0f} s; wrote {args.out} and {json_path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Section ``brand``: the online Brand update of the TPSR's SVD vs recomputing it.

Recomputing the SVD every iteration, up to 600 trajectories, with the subspace angle between
the two; also more kept triplets, subspace iterations against P_TH after or instead of Brand's
update, more data, and the angle on a learner's own data.
"""

from __future__ import annotations

import numpy as np

from gdpsr_agent.lab.bench.common import get_world, say
from gdpsr_agent.lab.bench.svd_stream import (
    BRAND_REPEATS,
    brand_stream,
    brand_times,
    learned_data_angle,
    random_batches,
    subspace_angle,
)


def bench_brand(args) -> dict:
    """Online Brand update vs a fresh thin SVD of P_TH after every batch."""
    pomdp = get_world("gw25")
    n_total = args.brand_trajectories
    batches = random_batches(pomdp, n_total, args.seed)
    say(f"[brand] {len(batches)} batches up to {n_total} random trajectories on gw25 ...")
    last = max(1, args.brand_last)
    tpsr, P, totals, per_batch, ref = brand_stream(batches, pomdp, 5, last, args.brand_dense_limit)
    k = tpsr.rank
    r_work = tpsr.rank + tpsr.extra_rank
    exact_u, exact_s = ref.get("dense", ref["svds"])

    def angle_of(t) -> float:
        return subspace_angle(t.svd_.U, exact_u, k)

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
    times = brand_times(per_batch)
    brand, best = times["brand_seconds"], times["recompute_seconds"]
    extra = []
    for er in args.brand_extra:
        t_er, _, tot_er, pb_er, _ = brand_stream(batches, pomdp, er, last, 0)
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
            t_it, _, _, pb_it, _ = brand_stream(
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
        more = random_batches(pomdp, n_more, args.seed)
        t_n, P_n, _, pb_n, ref_n = brand_stream(more, pomdp, 5, last, 0)
        u_n = ref_n["svds"][0]
        scale.append(
            {
                "trajectories": n_more,
                "shape": list(P_n.shape),
                "nnz": int(P_n.nnz),
                **brand_times(pb_n),
                "angle": subspace_angle(t_n.svd_.U, u_n, k),
            }
        )
    learned = [
        learned_data_angle(pomdp, n_total, args.seed + i) for i in range(args.brand_learned)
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


def summary_rows(res: dict) -> list[str]:
    """The section's rows of the summary table (none without its numbers)."""
    L: list[str] = []
    if "brand" in res:
        b = res["brand"]
        ok = b["ratio"] >= 5 and b["angle"] < 1e-6
        L.append(
            f"| Brand update vs SVD recompute per iteration ({b['trajectories']} traj.) | "
            f"≥ 5×, angle < 1e-6 rad | {b['ratio']:.1f}×, angle {b['angle']:.1e} rad | "
            f"{'yes' if ok else 'no'} |"
        )
    return L


def report(res: dict, args) -> str:
    """The section's markdown (empty without its numbers)."""
    L: list[str] = []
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
    return "\n".join(L)

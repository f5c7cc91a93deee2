"""How valid a learned TPSR is as a predictive model, measured against the true POMDP.

Fitted Q iteration never sees whether the model's predictions are probabilities: the filter
renormalises every step. These diagnostics do. :func:`diagnose` filters held-out trajectories
with the model and with the exact belief filter of the world and compares, before every
recorded step ``t`` (history ``h_t``, action ``a``):

- ``loglik``: mean ``log p_model(o_t | h_t, a_t)``, the model's prediction clipped at 0,
  renormalised (as :meth:`~gdpsr_agent.tpsr.model.TPSRModel.predict_batch` does) and mixed with
  ``smooth`` of the uniform distribution so that a zero prediction stays finite;
  ``true_loglik`` is the same with the true predictions, the best achievable;
- ``tv``: mean total-variation distance between the model's renormalised and the true
  ``p(. | h_t, a_t)`` at the action taken; ``tv_all``: averaged over every action;
- ``mass_mean`` / ``mass_sd``: mean and spread of the raw ``Σ_o b∞ᵀ B_ao b_t`` over every
  ``(h_t, a)`` (a valid model gives 1 everywhere); ``neg_mass``: the share of negative mass;
- ``faults``: filter faults per step.

:func:`exact_model` (over observations; :func:`exact_psr` over outcomes) writes a POMDP as a
PSR in belief coordinates (``b1`` the start
distribution, ``B_ao[s', s] = T[a, s, s'] Z[a, s', o]``, ``b∞ = 1``): a model with every
measure at its best, which is what the tests check the diagnostics against.
``python -m gdpsr_agent.lab.model_quality --world gw25`` prints the diagnostics of models
learned from uniformly random data of several sizes.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import asdict, dataclass

import numpy as np

from gdpsr_agent.psr.model import PredictiveState
from gdpsr_agent.tpsr.model import TPSRModel
from gdpsr_agent.trajectory import Trajectory, pack

__all__ = [
    "ModelQuality",
    "diagnose",
    "exact_model",
    "exact_psr",
    "observation_model",
    "true_predictions",
]


@dataclass(frozen=True)
class ModelQuality:
    """The validity measures of one model on one set of trajectories (module docstring)."""

    loglik: float
    true_loglik: float
    tv: float
    tv_all: float
    mass_mean: float
    mass_sd: float
    neg_mass: float
    faults: float
    n_steps: int

    def __str__(self) -> str:
        return (
            f"log-lik {self.loglik:.3f} (true {self.true_loglik:.3f})  TV {self.tv:.3f} "
            f"(all actions {self.tv_all:.3f})  mass {self.mass_mean:.3f} ± {self.mass_sd:.3f}  "
            f"negative {self.neg_mass:.3f}  faults/step {self.faults:.3f}"
        )


def exact_psr(pomdp) -> PredictiveState:
    """The POMDP as a PSR over outcomes, in belief coordinates (the truth, for reference).

    ``B[a, o][s', s] = T[a, s, s'] Z[a, s', o]`` for an outcome that goes on (``s'`` not
    terminal) and the same into terminal states for its terminal twin ``o + |O|``; ``b∞ = 1``;
    ``r[a, s]`` the expected reward of ``a`` in ``s``.
    """
    T, Z, R = (np.asarray(x, dtype=float) for x in (pomdp.T, pomdp.Z, pomdp.R))
    terminal = np.asarray(pomdp.terminal, dtype=bool)
    joint = np.einsum("ast,ato->aots", T, Z)  # [a, o][s', s]
    B = np.concatenate(
        [joint * ~terminal[None, None, :, None], joint * terminal[None, None, :, None]], axis=1
    )
    r = np.einsum("ast,ato,asto->as", T, Z, R)
    n_s = T.shape[1]
    return PredictiveState(np.asarray(pomdp.start, float), np.ones(n_s), B, r, np.ones(1))


def observation_model(psr: PredictiveState) -> TPSRModel:
    """A PSR over outcomes as one over observations (each outcome and its terminal twin summed)."""
    n_o = psr.n_observations
    return TPSRModel(b1=psr.b1, b_inf=psr.b_inf, B=psr.B[:, :n_o] + psr.B[:, n_o:])


def exact_model(pomdp) -> TPSRModel:
    """The POMDP itself as a PSR whose state is the belief (exact predictions)."""
    return observation_model(exact_psr(pomdp))


def true_predictions(pomdp, actions, observations, lengths) -> np.ndarray:
    """True ``p(o | h_t, a)`` before every step ``t``, for every action: ``(N, T, A, O)``."""
    T, Z = np.asarray(pomdp.T, dtype=float), np.asarray(pomdp.Z, dtype=float)
    joint = T[:, :, :, None] * Z[:, None, :, :]  # (A, S, S', O): P(s', o | s, a)
    one_step = joint.sum(axis=2)  # (A, S, O)
    n, t_max = actions.shape
    belief = np.tile(np.asarray(pomdp.start, dtype=float), (n, 1))
    out = np.zeros((n, t_max, T.shape[0], Z.shape[2]))
    for t in range(t_max):
        out[:, t] = np.einsum("ns,aso->nao", belief, one_step)
        live = t < lengths
        a = np.where(live, actions[:, t], 0)
        o = np.where(live, observations[:, t], 0)
        new = np.einsum("ns,nsp->np", belief, joint[a, :, :, o])
        norm = new.sum(axis=1, keepdims=True)
        ok = live & (norm[:, 0] > 0)
        belief = np.where(ok[:, None], new / np.where(norm > 0, norm, 1.0), belief)
    return out


def diagnose(
    model: TPSRModel, pomdp, trajectories: list[Trajectory], smooth: float = 1e-3
) -> ModelQuality:
    """The validity measures of ``model`` on held-out ``trajectories`` of ``pomdp``."""
    if not trajectories:
        raise ValueError("diagnose needs at least one trajectory")
    if not 0.0 <= smooth < 1.0:
        raise ValueError(f"smooth must lie in [0, 1), got {smooth}")
    actions, observations, _, lengths, _ = pack(trajectories)
    t_max = int(lengths.max())
    actions, observations = actions[:, :t_max], observations[:, :t_max]
    states, faults = model.filter_batch(actions, observations, lengths)
    truth = true_predictions(pomdp, actions, observations, lengths)
    mask = np.arange(t_max)[None, :] < lengths[:, None]
    weights = np.einsum("i,aoij->aoj", np.asarray(model.b_inf), np.asarray(model.B))
    raw = np.einsum("aoj,ntj->ntao", weights, states[:, :t_max])[mask]  # (M, A, O)
    truth, acts, obs = truth[mask], actions[mask], observations[mask]
    n_obs = raw.shape[2]
    clipped = np.clip(raw, 0.0, None)
    total = clipped.sum(axis=2, keepdims=True)
    ok = np.isfinite(total) & (total > 0)
    pred = np.where(ok, clipped / np.where(ok, total, 1.0), 1.0 / n_obs)
    pred = (1.0 - smooth) * pred + smooth / n_obs
    rows = np.arange(raw.shape[0])
    absolute = np.abs(raw).sum(axis=2)
    mass = raw.sum(axis=2)
    with np.errstate(divide="ignore"):
        loglik = float(np.mean(np.log(pred[rows, acts, obs])))
        true_loglik = float(np.mean(np.log(truth[rows, acts, obs])))
    return ModelQuality(
        loglik=loglik,
        true_loglik=true_loglik,
        tv=float(0.5 * np.abs(pred[rows, acts] - truth[rows, acts]).sum(axis=1).mean()),
        tv_all=float(0.5 * np.abs(pred - truth).sum(axis=2).mean()),
        mass_mean=float(mass.mean()),
        mass_sd=float(mass.std()),
        neg_mass=float(
            (np.clip(-raw, 0.0, None).sum(axis=2) / np.where(absolute > 0, absolute, 1.0)).mean()
        ),
        faults=float(faults) / float(mask.sum()),
        n_steps=int(mask.sum()),
    )


def main(argv: list[str] | None = None) -> int:
    """Print the diagnostics of TPSRs learned from uniformly random data of several sizes."""
    from gdpsr_agent.acting.policies import UniformRandomPolicy
    from gdpsr_agent.tpsr.acting import sample_trajectories
    from gdpsr_agent.tpsr.model import OnlineTPSR
    from gdpsr_env.worlds import load_world

    p = argparse.ArgumentParser(prog="python -m gdpsr_agent.lab.model_quality")
    p.add_argument("--world", default="gw25", help="world name or map/.pomdp path")
    p.add_argument("--sizes", type=int, nargs="+", default=[100, 300, 600, 3000])
    p.add_argument("--rank", type=int, default=3)
    p.add_argument("--max-history", type=int, default=6)
    p.add_argument("--max-test", type=int, default=4)
    p.add_argument("--held-out", type=int, default=500, help="held-out trajectories")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", action="store_true", help="one JSON object per size")
    args = p.parse_args(argv)
    world = load_world(args.world)
    train_ss, test_ss = np.random.SeedSequence(args.seed).spawn(2)
    policy = UniformRandomPolicy()
    held_out = sample_trajectories(world, policy, None, None, args.held_out, test_ss)
    data = sample_trajectories(world, policy, None, None, max(args.sizes), train_ss)
    print(f"{world.name}: exact model  {diagnose(exact_model(world), world, held_out)}")
    for n in sorted(args.sizes):
        tpsr = OnlineTPSR(
            world.n_actions,
            world.n_observations,
            rank=args.rank,
            max_history=args.max_history,
            max_test=args.max_test,
        ).fit(data[:n])
        quality = diagnose(tpsr.model_, world, held_out)
        if args.json:
            import json

            print(json.dumps({"trajectories": n, **asdict(quality)}))
        else:
            print(f"{world.name}: {n:>6} random trajectories  {quality}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""The predictive-state learner: a valid PSR of the whole history, planned in its own space."""

from __future__ import annotations

import numpy as np
import pytest

from gdpsr_agent.acting.episodes import ZeroStates, run_episodes, success_rate
from gdpsr_agent.acting.policies import GreedyPolicy, UniformRandomPolicy
from gdpsr_agent.lab.model_quality import diagnose, exact_psr, observation_model
from gdpsr_agent.loop import run_learning
from gdpsr_agent.psr.learner import PSRLearner, outcomes_of
from gdpsr_agent.psr.model import spectral_psr
from gdpsr_agent.psr.planner import PSRPolicy, PSRStates, plan_alpha
from gdpsr_agent.suffix.model import SuffixModel
from gdpsr_env.worlds import load_world

GW25 = load_world("gw25")


def random_data(world, n, seed):
    return run_episodes(world, UniformRandomPolicy(), ZeroStates(world.n_actions), n, seed)


@pytest.mark.slow
def test_the_psr_of_600_random_trajectories_is_a_valid_model():
    """The issue's validity target, on held-out data: TV <= 0.15, mean |mass - 1| <= 0.1."""
    train, test = random_data(GW25, 600, 0), random_data(GW25, 300, 1)
    counts = SuffixModel(4, 16, max_depth=16, smoothing=4.0).fit(train)
    psr = spectral_psr(counts, 20)
    quality = diagnose(observation_model(psr), GW25, test)
    assert quality.tv <= 0.15, quality
    actions, observations, lengths, last = outcomes_of(test)
    states, _ = psr.filter_batch(actions, observations + 16 * last, lengths)
    mask = np.arange(states.shape[1])[None, :] < lengths[:, None]
    mass = psr.predict(states[mask]).sum(axis=2)  # (steps, A): every action's outcome mass
    assert np.mean(np.abs(mass - 1.0)) <= 0.1
    # the paper's TPSR on the same data is far from it (EXPERIMENTS.md: TV 0.483, mass 0.12)


@pytest.mark.slow
def test_point_based_value_iteration_on_the_true_model_is_near_the_optimum():
    """The planner, checked on the exact model: GW-25's POMDP optimum is 0.768."""
    psr = exact_psr(GW25)
    actions, observations, lengths, last = outcomes_of(random_data(GW25, 200, 0))
    states, _ = psr.filter_batch(actions, observations + 16 * last, lengths)
    points = states[np.arange(states.shape[1])[None, :] <= lengths[:, None]]
    points = points[np.random.default_rng(0).choice(len(points), 200, replace=False)]
    plan = plan_alpha(psr, points, GW25.max_steps, gamma=0.95)
    episodes = run_episodes(GW25, GreedyPolicy(), PSRStates(PSRPolicy(psr, plan)), 400, 5)
    assert success_rate(episodes) >= 0.68
    assert np.all(plan.alphas[0] == 0)
    with pytest.raises(ValueError, match="points must have shape"):
        plan_alpha(psr, np.zeros((3, 2)), 11)


def test_the_operators_are_the_dense_regression():
    # computed one (a, y) at a time to bound memory: the same sum as the dense einsum
    from gdpsr_agent.psr.model import _operators

    rng = np.random.default_rng(3)
    n_h, n_a, n_y, k, n_s = 50, 3, 4, 5, 20
    Bh, S = rng.normal(size=(n_h, k)), rng.normal(size=(n_s, k))
    succ = rng.integers(0, n_s, size=(n_h, n_a, n_y))
    coef = rng.random((n_h, n_a, n_y))
    Ginv = np.linalg.inv(Bh.T @ Bh + np.eye(k))
    dense = np.einsum("hayi,hj->ayij", coef[..., None] * S[succ], Bh) @ Ginv
    np.testing.assert_allclose(_operators(Bh, S, succ, coef, Ginv), dense, rtol=1e-10,
                               atol=1e-12)  # fmt: skip


def test_the_likelihood_gradient_is_the_numerical_one():
    from gdpsr_agent.psr.model import outcome_nll

    rng = np.random.default_rng(5)
    n_a, n_y, k = 2, 3, 4
    params = [rng.random(k), rng.random((n_a, n_y, k, k)) * 0.3, rng.random(k)]
    actions, outcomes = rng.integers(0, n_a, (5, 6)), rng.integers(0, n_y, (5, 6))
    lengths = np.array([6, 1, 3, 6, 4])
    _, *grads = outcome_nll(*params, actions, outcomes, lengths)
    for x, grad in zip(params, grads, strict=True):
        numeric = np.zeros_like(x)
        for i in np.ndindex(x.shape):
            old = x[i]
            x[i] = old + 1e-6
            up = outcome_nll(*params, actions, outcomes, lengths)[0]
            x[i] = old - 1e-6
            down = outcome_nll(*params, actions, outcomes, lengths)[0]
            x[i] = old
            numeric[i] = (up - down) / 2e-6
        np.testing.assert_allclose(grad, numeric, atol=1e-7)
    # a linear model can predict negative values: the loss stays a log-loss (at least 0)
    signed = [rng.normal(size=k), rng.normal(size=(n_a, n_y, k, k)), rng.normal(size=k)]
    assert outcome_nll(*signed, actions, outcomes, lengths)[0] >= 0


def test_refinement_lowers_the_training_loss_and_is_planned_on():
    from gdpsr_agent.psr.model import outcome_nll, refine

    data = random_data(GW25, 60, 8)
    actions, observations, lengths, last = outcomes_of(data)
    outcomes = observations + 16 * last
    spectral = spectral_psr(SuffixModel(4, 16, max_depth=16).fit(data), 8)
    refined = refine(spectral, actions, outcomes, lengths, steps=10)
    before = outcome_nll(spectral.b1, spectral.B, spectral.b_inf, actions, outcomes, lengths)
    after = outcome_nll(refined.b1, refined.B, refined.b_inf, actions, outcomes, lengths)
    assert after[0] < before[0]
    assert np.array_equal(refined.r, spectral.r)
    learner = PSRLearner(4, 16, rank=8, points=30, refine_steps=3).partial_fit(data)
    plain = PSRLearner(4, 16, rank=8, points=30).partial_fit(data)
    assert not np.allclose(learner.model_.B, plain.model_.B)
    np.testing.assert_allclose(learner.model_.r, plain.model_.r)


def test_the_filter_keeps_the_state_on_a_fault():
    psr = exact_psr(GW25)
    b = psr.b1.copy()
    impossible = psr.B[0, 0] @ b
    assert psr.b_inf @ impossible == 0  # an outcome that cannot happen from the start
    new, fault = psr.update(b, 0, 0)
    assert fault and np.array_equal(new, b)


def test_psr_learner_learns_the_same_run_from_the_same_seed():
    a = PSRLearner(4, 16, rank=8, points=50)
    b = PSRLearner(4, 16, rank=8, points=50)
    pa = run_learning("gw25", a, 60, 60, first_batch=20, batch=20, seed=4)
    pb = run_learning("gw25", b, 60, 60, first_batch=20, batch=20, seed=4)
    assert pa == pb and a.n_plans_ == 3
    fields = a.status_fields()
    assert fields["learner"] == "psr" and fields["rank"] == 8
    assert len(fields["singular_values"]) > 0
    q = a.installed_policy().values(a.model_.b1, 0)
    assert q.shape == (4,) and np.all(np.isfinite(q))


def test_psr_learner_params_are_checked():
    with pytest.raises(ValueError, match="rank"):
        PSRLearner(4, 16, rank=-1).partial_fit([])
    with pytest.raises(ValueError, match="points"):
        PSRLearner(4, 16, points=0).partial_fit([])


def test_a_psr_policy_travels_in_a_snapshot():
    from gdpsr_agent.ros.snapshot import policy_to_snapshot, snapshot_to_policy

    learner = PSRLearner(4, 16, rank=6, points=40)
    run_learning("gw25", learner, 40, 40, first_batch=20, batch=20, seed=0)
    policy = learner.installed_policy()
    msg = policy_to_snapshot(policy, 0.95)
    back = snapshot_to_policy(msg)
    assert isinstance(back, PSRPolicy) and msg.learner == "psr"
    state, back_state = policy.start(), back.start()
    for step, (action, obs) in enumerate(((0, 3), (1, 5), (2, 5))):
        assert np.array_equal(policy.values(state, step), back.values(back_state, step))
        state, _ = policy.step(state, action, obs, False)
        back_state, _ = back.step(back_state, action, obs, False)
    msg.alpha_vectors = msg.alpha_vectors[:-1]
    with pytest.raises(ValueError, match="alpha_vectors"):
        snapshot_to_policy(msg)


class _EastThenTurn:
    """Lockstep states of a scripted explorer: east along the corridor, then N or S at random."""

    def start(self, n):
        pass

    def q_values(self, idx, steps_taken):
        q = np.zeros((idx.size, 4))
        if steps_taken < 7:
            q[:, 1] = 1.0  # E
        else:
            q[:, [0, 2]] = 1.0  # N and S tie: the greedy rule picks one at random
        return q

    def advance(self, idx, steps_taken, actions, observations, terminal):
        pass


def test_long_tests_carry_the_t_mazes_cue_through_the_corridor():
    """A state of the whole history remembers what one-step tests forget (the cue)."""
    from gdpsr_agent.psr.model import frequent_tests

    world = load_world("tmaze:5")
    data = run_episodes(world, GreedyPolicy(), _EastThenTurn(), 200, 0)
    n_o = world.n_observations
    counts = SuffixModel(4, n_o, max_depth=16, smoothing=4.0).fit(data)
    cues = [world.observation_names.index(name) for name in ("cue-N", "cue-S")]
    corridor = world.observation_names.index("corridor")
    junction = world.observation_names.index("junction")
    north = world.action_names.index("N")

    def goal_if_north(psr, cue):
        """P(the episode ends at the next step | cue, corridor, junction, turn N)."""
        b, _ = psr.update(psr.b1, 1, cue)  # the first step shows the cue
        for _ in range(5):
            b, _ = psr.update(b, 1, corridor)  # along the corridor
        b, _ = psr.update(b, 1, junction)
        p = np.clip(psr.predict(b)[0, north], 0, None)
        return p[n_o:].sum() / p.sum()

    def cue_gap(psr):
        return goal_if_north(psr, cues[0]) - goal_if_north(psr, cues[1])

    long = spectral_psr(counts, 20, frequent_tests(data, n_o, 200, 10))
    assert cue_gap(long) > 0.8  # N is right after cue-N and wrong after cue-S
    short = SuffixModel(4, n_o, max_depth=3, smoothing=4.0).fit(data)  # a window forgets
    assert abs(cue_gap(spectral_psr(short, 20))) < 0.2


def test_the_behaviour_follows_the_guide_and_the_greedy_policy_the_psr():
    learner = PSRLearner(4, 16, rank=6, points=40, explore="suffix")
    run_learning("gw25", learner, 60, 60, first_batch=20, batch=20, seed=1)
    policy = learner.installed_policy()
    state = policy.start()
    for action, obs in ((1, 3), (1, 5)):
        state, _ = policy.step(state, action, obs, False)
    assert np.array_equal(policy.values(state, 2), policy.psr.values(state[0], 2))
    assert np.array_equal(policy.values(state, 2, explore=True),
                          policy.guide.values(state[1], 2, explore=True))  # fmt: skip
    assert np.array_equal(policy.features(state), state[0])
    own = PSRLearner(4, 16, rank=6, points=40)  # explore="psr", the default
    run_learning("gw25", own, 60, 60, first_batch=20, batch=20, seed=1)
    assert isinstance(own.installed_policy(), PSRPolicy)
    # the snapshot of a guided policy is its greedy part
    from gdpsr_agent.ros.snapshot import policy_to_snapshot, snapshot_to_policy

    back = snapshot_to_policy(policy_to_snapshot(policy, 0.95))
    assert np.array_equal(back.values(state[0], 2), policy.values(state, 2))


def test_the_guide_replans_at_every_batch_as_the_suffix_learner_does():
    from gdpsr_agent.suffix.learner import SuffixLearner

    data = random_data(GW25, 130, 6)
    guided = PSRLearner(4, 16, rank=6, points=30, refit_growth=0.5, explore="suffix")
    guided.partial_fit(data[:100]).partial_fit(data[100:])
    assert guided.estimated_at_ == 100  # too little new data for a new PSR estimate
    window = SuffixLearner(4, 16).partial_fit(data)
    guide = guided.installed_policy().guide
    assert guide.contexts == window.installed_policy().contexts
    assert np.array_equal(guide.plan.q, window.plan_.q)
    # the behaviour acts on contexts counted after the last estimate (their plan exists)
    assert len(guided.sample(GW25, 30, np.random.default_rng(0))) == 30


def test_the_novelty_behaviour_is_the_psrs_where_the_data_was_and_the_guides_beyond(tmp_path):
    from gdpsr_agent.psr.planner import GatedStates
    from gdpsr_agent.storage.checkpoint import load_checkpoint, save_checkpoint
    from gdpsr_agent.trajectory import pack

    data = random_data(GW25, 60, 4)
    learner = PSRLearner(4, 16, rank=6, points=40, explore="novelty", sticky=False)
    policy = learner.partial_fit(data).installed_policy()
    # along a trajectory of the data the behaviour acts on the PSR's own values
    held = data[0]
    state = policy.start()
    for t in range(len(held)):
        assert state[2] is not None
        explored = policy.values(state, t, explore=True)
        assert np.array_equal(explored, policy.psr.values(state[0], t))
        state, _ = policy.step(state, held.actions[t], held.observations[t], False)
    # from the first step the data never took, on the guide's (and greedily the PSR's)
    index, state, path = learner.counts_.index_, policy.start(), (-1,)
    steps = [(held.actions[0], held.observations[0]), (held.actions[1], held.observations[1])]
    steps.append(
        next(
            (a, o)
            for a in range(4)
            for o in range(16)
            if (*path, *(x * 32 + y for x, y in steps), a * 32 + o) not in index
        )
    )
    steps.append((held.actions[2], held.observations[2]))  # fmt: skip
    for t, (a, o) in enumerate(steps):
        state, _ = policy.step(state, a, o, False)
        assert (state[2] is None) == (t >= 2)
    assert np.array_equal(policy.values(state, 4, explore=True),
                          policy.guide.values(state[1], 4, explore=True))  # fmt: skip
    assert np.array_equal(policy.values(state, 4), policy.psr.values(state[0], 4))
    # the lab's lockstep episodes act on the same values as the node's one-episode policy
    fresh = learner.sample(GW25, 8, np.random.default_rng(1))
    lockstep = learner.episode_states(explore=True)
    assert isinstance(lockstep, GatedStates)
    acts, obs, _, lengths, _ = pack(fresh)
    lockstep.start(len(fresh))
    singles = [policy.start() for _ in fresh]
    beyond = 0
    for t in range(int(lengths.max())):
        idx = np.flatnonzero(lengths > t)
        q = lockstep.q_values(idx, t)
        for row, i in enumerate(idx):
            assert np.allclose(q[row], policy.values(singles[i], t, explore=True))
            beyond += singles[i][2] is None
            singles[i], _ = policy.step(singles[i], acts[i, t], obs[i, t], False)
        lockstep.advance(idx, t + 1, acts, obs, np.zeros(len(fresh), dtype=bool))
    assert beyond > 0  # the check covered both sides of the gate
    # the policy is frozen: histories counted later are still beyond it
    more = learner.partial_fit(fresh).installed_policy()
    assert more.known_below > policy.known_below
    new = next(tuple(k) for k in index if index[k] >= policy.known_below and k[0] == -1)
    assert policy._held(new) is None and more._held(new) == new
    # a checkpoint's learner gates on the same histories
    save_checkpoint(tmp_path / "n", learner, learner.trajectories_)
    loaded, _, _ = load_checkpoint(tmp_path / "n")
    again = loaded.installed_policy()
    assert again.known_below == more.known_below
    assert again.known.index_ == more.known.index_


def test_a_weight_counts_a_trajectory_that_many_times():
    data = random_data(GW25, 12, 3)
    once = SuffixModel(4, 16, max_depth=5).fit(data + data[:4] + data[:4])
    weighted = SuffixModel(4, 16, max_depth=5).fit(data, [3.0] * 4 + [1.0] * 8)
    assert once.keys_ == weighted.keys_
    assert np.array_equal(once.counts_, weighted.counts_)
    assert np.array_equal(once.reward_sums_, weighted.reward_sums_)
    skipped = SuffixModel(4, 16, max_depth=5).fit(data, [0.0] * 12)
    assert skipped.counts_.sum() == 0 and skipped.n_trajectories_ == 0
    with pytest.raises(ValueError, match="weights"):
        SuffixModel(4, 16).fit(data, [1.0])


def bootstrap_learner(seed: int) -> PSRLearner:
    return PSRLearner(4, 16, rank=6, points=20, explore="bootstrap", replicates=2,
                      refit_growth=0.0, random_state=seed)  # fmt: skip


@pytest.mark.slow
def test_the_bootstrap_behaviour_plans_on_a_replicate_in_turn(tmp_path):
    from gdpsr_agent.psr.planner import GuidedPSRPolicy
    from gdpsr_agent.storage.checkpoint import load_checkpoint, save_checkpoint

    learner = bootstrap_learner(2)
    run_learning("gw25", learner, 40, 40, first_batch=20, batch=20, seed=2)
    policy = learner.installed_policy()
    assert isinstance(policy, GuidedPSRPolicy) and isinstance(policy.guide, PSRPolicy)
    state = policy.start()
    for action, obs in ((1, 3), (1, 5)):
        state, _ = policy.step(state, action, obs, False)
    # greedy: the PSR of all the data; behaviour: the replicate's plan
    assert np.array_equal(policy.values(state, 2), learner.plan_.values(state[0][None], 2)[0])
    assert np.array_equal(policy.values(state, 2, explore=True),
                          learner.guide_.values(state[1], 2))  # fmt: skip
    # every replicate counts each trajectory a whole number of times, not all of them once
    totals = [r.counts_.sum() for r in learner.replicas_]
    assert len(set(totals)) > 1 and learner.counts_.counts_.sum() not in totals
    # each plan's guide is the next replicate's: one that holds no reward plans nothing
    for _ in range(len(learner.replicas_)):
        turn = learner.replicas_[learner.n_estimates_ % len(learner.replicas_)]
        learner.partial_fit(learner.sample(GW25, 5, np.random.default_rng(learner.n_plans_)))
        guide = learner.installed_policy().guide
        assert np.all(guide.plan.alphas == 0) == (turn.reward_sums_.sum() == 0)
    # the same seed counts the same replicates, another seed others
    data = list(learner.trajectories_)
    again = bootstrap_learner(2).partial_fit(data)
    assert all(np.array_equal(a.counts_, b.counts_)
               for a, b in zip(learner.replicas_, again.replicas_, strict=True))  # fmt: skip
    other = bootstrap_learner(3).partial_fit(data)
    assert [r.counts_.sum() for r in other.replicas_] != [r.counts_.sum() for r in again.replicas_]
    # a checkpoint recounts them and re-solves the last turn's plan
    save_checkpoint(tmp_path / "b", learner, data)
    loaded, _, _ = load_checkpoint(tmp_path / "b")
    for mine, theirs in zip(learner.replicas_, loaded.replicas_, strict=True):
        assert np.array_equal(mine.counts_, theirs.counts_)
    a, b = learner.installed_policy(), loaded.installed_policy()
    sa, sb = a.start(), b.start()
    assert np.array_equal(a.values(sa, 0, explore=True), b.values(sb, 0, explore=True))


def test_the_psr_is_estimated_again_once_the_data_has_grown_enough(tmp_path):
    from gdpsr_agent.storage.checkpoint import load_checkpoint, save_checkpoint

    data = random_data(GW25, 200, 5)
    learner = PSRLearner(4, 16, rank=6, points=30, refit_growth=0.5).partial_fit(data[:100])
    model = learner.model_
    learner.partial_fit(data[100:140])  # 140 < 1.5 x 100: counted, not estimated
    assert learner.model_ is model and learner.estimated_at_ == 100
    assert learner.counts_.n_trajectories_ == 140 and learner.n_plans_ == 2
    # a checkpoint between estimates restores the model in use, then counts the rest
    save_checkpoint(tmp_path / "p", learner, list(learner.trajectories_))
    loaded, _, _ = load_checkpoint(tmp_path / "p")
    assert loaded.estimated_at_ == 100 and loaded.counts_.n_trajectories_ == 140
    for a, b in ((loaded.model_.B, model.B), (loaded.plan_.alphas, learner.plan_.alphas)):
        assert np.array_equal(a, b)
    for lr in (learner, loaded):
        lr.partial_fit(data[140:150])  # 150 >= 1.5 x 100: estimated again, the same way
        assert lr.estimated_at_ == 150 and lr.n_estimates_ == 2
    assert np.array_equal(loaded.model_.B, learner.model_.B)
    every = PSRLearner(4, 16, rank=6, points=30, refit_growth=0.0).partial_fit(data[:100])
    every.partial_fit(data[100:140])
    assert every.estimated_at_ == 140


@pytest.mark.slow
def test_the_gap_study_plans_each_learners_data_three_ways(capsys):
    from gdpsr_agent.lab.psr_gap import gap_run, main

    rows = gap_run("gw25", 0, 40, 60, at=(20, 40))
    assert [(r["data"], r["trajectories"]) for r in rows] == [
        ("psr", 20), ("psr", 40), ("suffix", 20), ("suffix", 40)
    ]  # fmt: skip
    keys = ("psr", "suffix", "deep", "gated", "exact")
    for row in rows:
        assert row["goals"] <= row["trajectories"] and all(0 <= row[k] <= 1 for k in keys)
        # the true model planned on the data's own points is near the optimum (0.768)
        assert row["exact"] >= 0.5
    assert gap_run("gw25", 0, 40, 60, at=(20, 40)) == rows  # seeded: the same run again
    assert gap_run("gw25", 0, 40, 60)[0]["trajectories"] == 40  # default: at the budget
    assert main(["--runs", "2", "--budget", "20", "--episodes", "10", "--at", "10", "20"]) == 0
    out = capsys.readouterr().out
    assert "| psr: mean | 10 |" in out and "| suffix: mean | 20 |" in out
    assert "suffix data, 20: suffix" in out
    # more PSR parameters reach every PSR learner of the study; a bad one is refused
    with pytest.raises(ValueError, match="rank"):  # it reaches the learners, who validate it
        gap_run("gw25", 0, 20, 20, psr_options={"rank": -1})
    for bad in ("{x", '{"nope": 1}', '{"epsilon": 0.3}', "[1]"):
        with pytest.raises(SystemExit) as info:
            main(["--psr", bad])
        assert info.value.code == 2 and "--psr" in capsys.readouterr().err


def test_the_gap_studys_policies_act_on_the_same_episodes():
    """Each policy of a data set gets a new generator of one seed, so the same episodes."""
    from gdpsr_agent.lab.psr_gap import gap_run
    from gdpsr_agent.lab.registry import run_seed
    from gdpsr_agent.loop import run_learning
    from gdpsr_agent.suffix.learner import SuffixLearner
    from gdpsr_env.worlds import load_world

    world = load_world("gw25")
    row = gap_run("gw25", 1, 30, 40)[1]  # the suffix learner's data
    learner = SuffixLearner(world.n_actions, world.n_observations, epsilon=0.1)
    run_learning(world, learner, 30, 30, first_batch=10, batch=10, seed=run_seed(0, 1))
    data = learner.trajectories_[: learner.n_learned_]
    again = SuffixLearner(world.n_actions, world.n_observations).partial_fit(data)
    # the suffix policy was evaluated after the PSR's: on the same episodes all the same
    assert row["suffix"] == again.success_rate(world, 40, np.random.default_rng([0, 1, 1, 30]))


@pytest.mark.slow
def test_the_likelihood_study_scores_every_held_out_step_once_per_model(capsys):
    from gdpsr_agent.lab.psr_likelihood import likelihood_run, main

    out = likelihood_run("gw25", 0, 40, ranks=(5, 10))
    models = ("psr5", "psr10", "counts", "window")
    steps = {m: sum(out.get(f"{m} {w}", (0.0, 0))[1] for w in ("held", "beyond")) for m in models}
    assert len(set(steps.values())) == 1 and steps["counts"] > 0  # the same steps for each
    # every held-out episode starts at the start token, which the fitted data holds
    assert out["counts held"][1] >= 8 and out["counts beyond"][1] > 0
    for total, n in out.values():
        assert np.isfinite(total) and np.log(1e-3 / 32) * n <= total <= 0.0
    assert likelihood_run("gw25", 0, 40, ranks=(5, 10)) == out  # seeded: the same run again
    assert main(["--runs", "1", "--budget", "20", "--ranks", "5"]) == 0
    table = capsys.readouterr().out
    assert "| psr5 |" in table and "| window |" in table

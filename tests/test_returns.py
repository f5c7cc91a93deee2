"""Worlds without a goal: returns, the one definition of success, the classic benchmarks."""

from __future__ import annotations

import csv
import math

import numpy as np
import pytest

from gdpsr_agent.acting.session import AgentSession
from gdpsr_agent.lab.registry import ExperimentSpec, RunResult
from gdpsr_agent.lab.results import (
    RETURN_CSV_FIELDS,
    markdown_paired,
    markdown_returns,
    paired_differences,
    read_csv,
    summarise,
    write_results,
)
from gdpsr_agent.lab.run import run_experiment
from gdpsr_agent.learners import learner_class
from gdpsr_agent.loop import run_learning
from gdpsr_agent.tpsr.acting import TPSRPolicy
from gdpsr_agent.tpsr.forest import FlatForest
from gdpsr_agent.tpsr.model import TPSRModel
from gdpsr_env.oracle import pomdp_value, random_value
from gdpsr_env.pomdp_file import PomdpParseError, parse_pomdp
from gdpsr_env.scoring import discounted_return, mean_interval, return_stats, succeeded
from gdpsr_env.simulator import Simulator
from gdpsr_env.worlds import BENCHMARKS, WORLDS_DIR, builtin_worlds, load_world

TIGER_GAMMA_SUM = (1 - 0.95**100) / 0.05  # always listening: -1 per step for 100 steps


# ------------------------------------------------------------------------------------ scoring
def test_success_is_a_terminal_entered_with_a_positive_reward():
    assert succeeded(True, 1.0)
    assert not succeeded(True, 0.0) and not succeeded(True, -1.0)  # a pit is no success
    assert not succeeded(False, 10.0)  # a reward without the end of the episode


def test_returns_and_their_intervals():
    assert discounted_return([1.0, 1.0, 1.0], 0.5) == 1.75
    assert discounted_return([], 0.9) == 0.0
    mean, lo, hi = mean_interval([1.0, 3.0])
    assert mean == 2.0 and math.isclose(hi - mean, 1.959963984540054 * math.sqrt(2) / math.sqrt(2))
    assert mean_interval([5.0]) == (5.0, -math.inf, math.inf)
    assert all(math.isnan(v) for v in mean_interval([]))
    stats = return_stats([[1.0, 0.0, 2.0], [0.0, 0.0, 0.0]], 0.5)
    assert (stats.n, stats.mean, stats.discounted) == (2, 1.5, 0.75)
    assert stats.ci_low < 1.5 < stats.ci_high
    with pytest.raises(ValueError, match="discount"):
        return_stats([[1.0]], 1.5)


# ------------------------------------------------------------------------ the .pomdp extension
LINE = """discount: 0.9
values: reward
states: a b goal
actions: go
observations: o
start: a
#! terminal: goal
T: go : a : b 1
T: go : b : goal 1
T: go : goal : goal 1
O: * : * : o 1
R: go : b : goal : * 5
"""


def test_terminal_directive_makes_a_goal_world():
    p = parse_pomdp(LINE, max_steps=10)
    assert p.terminal.tolist() == [False, False, True]
    sim = Simulator(p, seed=0)
    sim.reset()
    assert sim.step(0)[2:] == (False, False)
    _, reward, terminal, _ = sim.step(0)
    assert terminal and reward == 5.0
    # Other readers see a comment: without the directive no state is terminal.
    plain = parse_pomdp(LINE.replace("#! terminal: goal", "# terminal: goal"), max_steps=10)
    assert not plain.terminal.any()


@pytest.mark.parametrize(
    ("line", "where", "match"),
    [
        ("#! terminal: nowhere", ":7:14", "unknown state 'nowhere'"),
        ("#! terminal: 7", ":7:14", "state index 7 out of range"),
        ("#! termnal: goal", ":7:4", "unknown directive"),
        ("  #! terminal:", ":7:6", "needs a list of states"),
    ],
)
def test_bad_terminal_directives_name_line_and_column(line, where, match):
    with pytest.raises(PomdpParseError, match=match) as info:
        parse_pomdp(LINE.replace("#! terminal: goal", line), source="w.pomdp")
    assert str(info.value).startswith("w.pomdp" + where), str(info.value)


def test_costs_are_negated_rewards():
    text = (WORLDS_DIR / "tiger.pomdp").read_text()
    costs = text.replace("values: reward", "values: cost")
    for reward, cost in ((" -1\n", " +1\n"), (" -100\n", " +100\n"), (" 10\n", " -10\n")):
        costs = costs.replace(reward, cost)
    assert costs != text
    np.testing.assert_array_equal(parse_pomdp(costs).R, parse_pomdp(text).R)


# --------------------------------------------------------------------------- the benchmarks
def test_benchmarks_are_builtin_reward_worlds_with_their_origin():
    assert set(BENCHMARKS) <= set(builtin_worlds())
    sizes = {
        "tiger": (2, 3, 2),
        "4x3": (11, 4, 6),
        "cheese": (11, 4, 7),
        "network": (7, 4, 2),
        "shuttle": (8, 3, 5),
        "hallway": (60, 5, 21),
        "hallway2": (92, 5, 17),
    }
    for name in BENCHMARKS:
        p = load_world(name)
        assert (p.n_states, p.n_actions, p.n_observations) == sizes[name], name
        assert not p.terminal.any() and p.max_steps == 100 and p.discount == 0.95
        assert p.R.min() < 0 or p.R.max() > 0
        header = (WORLDS_DIR / f"{name}.pomdp").read_text().splitlines()[0]
        assert header.startswith("# ") and "(" in header, f"{name}: its origin comes first"


def test_every_benchmark_has_a_return_preset():
    from gdpsr_agent.lab.registry import get_preset, presets

    returns = {name for name in presets() if name.startswith("return-")}
    assert returns == {f"return-{name}" for name in BENCHMARKS}
    for name in BENCHMARKS:
        spec = get_preset(f"return-{name}")
        assert spec.world == name and [c[0] for c in spec.curves] == ["suffix"]


def test_network_is_littmans_monitoring_problem():
    p = load_world("network")
    assert p.state_names == ("s000", "s020", "s040", "s060", "s080", "s100", "crash")
    assert p.action_names == ("unrestrict", "steady", "restrict", "reboot")
    assert p.observation_names == ("up", "down")
    np.testing.assert_array_equal(p.start, np.eye(7)[0])
    np.testing.assert_allclose(p.T.sum(axis=2), 1.0, atol=1e-9)
    reboot, crash, up, down = 3, 6, 0, 1
    assert (p.T[reboot, :, 0] == 1.0).all(), "reboot restarts the network at s000"
    assert (p.T[:reboot, crash, crash] == 1.0).all(), "a crash lasts until a reboot"
    assert (p.Z[:, :3, up] == 1.0).all() and (p.Z[:, crash, down] == 1.0).all()
    np.testing.assert_allclose(p.Z[0, 3:6, down], [0.1, 0.3, 0.5])
    # Reward by the state acted in: the load's, -20 when crashed; a reboot costs 40.
    load = [-20.0, 0.0, 20.0, 40.000004, 60.0, 80.0, -20.0]
    np.testing.assert_allclose(p.expected_reward[:reboot], [load] * 3)
    assert (p.expected_reward[reboot] == -40.0).all()


@pytest.mark.parametrize(("name", "value"), [("tiger", 107.077), ("cheese", 18.449)])
def test_the_oracle_solves_small_benchmarks_exactly(name, value):
    opt = pomdp_value(load_world(name))
    assert opt.exact and opt.gap == 0.0 and opt.upper == opt.value
    assert opt.value == pytest.approx(value, abs=1e-3)
    assert random_value(load_world(name)) < opt.value


def test_a_point_based_bound_comes_with_its_gap():
    opt = pomdp_value(load_world("4x3"), 30, max_beliefs=500, n_points=100)
    assert not opt.exact and opt.method == "pbvi"
    assert opt.upper > opt.value and opt.gap == opt.upper - opt.value


# ------------------------------------------------------------------------------ the learners
def test_the_loop_reports_returns_of_its_evaluation_episodes():
    world = load_world("tiger")
    learner = learner_class("suffix")(n_actions=3, n_observations=2, epsilon=0.1)
    returns: list = []
    points = run_learning(world, learner, 100, 50, first_batch=10, seed=0, n_eval=50,
                          returns=returns)  # fmt: skip
    assert [n for n, _ in points] == [50, 100] and all(s == 0.0 for _, s in points)
    assert len(returns) == 2 and all(r.n == 50 and r.discount == 0.95 for r in returns)
    # The default learner learns to listen before opening: far above random (-3033).
    assert returns[-1].ci_low > random_value(world) + 1000, returns[-1]
    again: list = []
    run_learning(world, learner_class("suffix")(n_actions=3, n_observations=2, epsilon=0.1),
                 100, 50, first_batch=10, seed=0, n_eval=50, returns=again)  # fmt: skip
    assert again == returns, "the same seed, the same returns"


def test_in_a_gridworld_the_return_is_the_success():
    world = load_world("gw25")  # reward 1 on entering the goal, nothing else
    learner = learner_class("suffix")(n_actions=4, n_observations=16, epsilon=0.1)
    returns: list = []
    points = run_learning(world, learner, 40, 20, first_batch=10, seed=1, returns=returns)
    assert [r.mean for r in returns] == pytest.approx([s for _, s in points])


# ------------------------------------------------------------------------------------- lab
@pytest.fixture(scope="module")
def tiger_result():
    spec = ExperimentSpec(world="tiger", curves=[("suffix", 0.1)], budget=40, eval_every=20,
                          runs=2, seed=0, options={"n_eval": 20})  # fmt: skip
    return run_experiment(spec, jobs=1)


def test_results_of_a_reward_world_carry_returns(tiger_result, tmp_path):
    assert tiger_result.oracle["random"] == random_value(load_world("tiger"))
    [curve] = tiger_result.summary()["curves"]
    assert curve["mean"] == [0.0, 0.0]  # no terminal state: no success
    per_run = np.array([[ret[0] for ret in r.returns] for r in tiger_result.runs])
    np.testing.assert_allclose(curve["return_mean"], per_run.mean(axis=0))
    np.testing.assert_allclose(curve["return_std"], per_run.std(axis=0))
    half = 1.959963984540054 * per_run.std(axis=0, ddof=1) / np.sqrt(2)
    np.testing.assert_allclose(curve["return_ci95"], half)
    paths = write_results(tiger_result, tmp_path)
    with open(paths["csv"], newline="") as f:
        rows = list(csv.DictReader(f))
    assert tuple(rows[0])[-len(RETURN_CSV_FIELDS) :] == RETURN_CSV_FIELDS
    for row in rows:
        assert float(row["return_ci_low"]) <= float(row["return"]) <= float(row["return_ci_high"])
    back = summarise(read_csv(paths["csv"]), tiger_result.spec.curves)
    np.testing.assert_allclose(back[0].returns["return_mean"], curve["return_mean"], rtol=1e-5)
    table = markdown_returns(tiger_result.summary(), tiger_result.oracle)
    assert "POMDP optimum | | 107.08" in table and "uniform random" in table


def test_curves_of_a_reward_world_are_paired_by_return():
    # success is 0 in every run of a world without a goal: its pairs compare returns
    def run(method, i, returns):
        points = [(100, 0.0), (200, 0.0)]
        rets = [(m, m - 1, m + 1, m / 10, 0.0, 0.0) for m in returns]
        return RunResult("tiger", method, 0.1, i, 0, points, [0.0, 0.0], 1.0, returns=rets)

    runs = [run("a", 0, [10.0, 30.0]), run("a", 1, [20.0, 50.0]),
            run("b", 0, [0.0, 10.0]), run("b", 1, [0.0, 20.0])]  # fmt: skip
    [(_, m1, se1, k1), (_, m2, _, _)] = paired_differences(
        runs, ("a", 0.1), ("b", 0.1), [100, 200], "return"
    )
    assert (k1, m1, m2) == (2, 15.0, 25.0) and se1 == pytest.approx(5.0)
    assert paired_differences(runs, ("a", 0.1), ("b", 0.1), [100])[0][1] == 0.0  # success
    table = markdown_paired(runs, [("b", 0.1), ("a", 0.1)], [100, 200], "return")
    assert table.splitlines()[2:] == ["| 100 | +15.00 ± 5.00 |", "| 200 | +25.00 ± 5.00 |"]
    with pytest.raises(ValueError, match="value"):
        paired_differences(runs, ("a", 0.1), ("b", 0.1), [100], "regret")


def test_a_paired_table_has_a_row_only_where_the_curves_were_evaluated():
    from gdpsr_agent.lab.results import paired_counts

    def curves(*counts):
        return [{"trajectories": list(c)} for c in counts]

    # evaluated every 300: rows 300 and 600, not an empty row at every 100
    assert paired_counts(curves([300, 600], [300, 600])) == [300, 600]
    assert paired_counts(curves(range(10, 210, 10))) == [100, 200]
    assert paired_counts(curves([100, 110], [100, 110])) == [100]
    assert paired_counts(curves([50, 150], [50])) == [50, 150]  # none on the hundreds


def test_committed_results_without_returns_still_load(tmp_path):
    path = tmp_path / "results.csv"
    path.write_text(
        "world,mode,epsilon,run,seed,trajectories,success,wall_seconds\n"
        "gw25,suffix,0.1,0,0,50,0.5,1.0\n"
    )
    [run] = read_csv(path)
    assert run.returns is None and run.points == [(50, 0.5)]
    [curve] = summarise([run])
    assert "return_mean" not in curve.as_dict()


# ---------------------------------------------------------------------------------- session
def always_listen() -> TPSRPolicy:
    """A tiger policy whose Q prefers action 0 (listen) in every state."""
    k, n_actions, n_obs = 2, 3, 2
    B = np.tile(np.eye(k) / n_obs, (n_actions, n_obs, 1, 1))
    model = TPSRModel(b1=np.ones(k) / k, b_inf=np.ones(k), B=B)
    forest = FlatForest(
        n_features=k + 1,
        n_trees=1,
        tree_offsets=np.array([0, 3]),
        children_left=np.array([1, -1, -1]),
        children_right=np.array([2, -1, -1]),
        feature=np.array([k, -1, -1]),
        threshold=np.array([0.5, -2.0, -2.0]),
        value=np.array([0.0, 1.0, 0.0]),
    )
    return TPSRPolicy(model, forest, 1, 10)


def test_session_evaluations_report_returns():
    world = load_world("tiger")
    s = AgentSession(3, 2, world.max_steps, eval_every=10, eval_episodes=3, discount=0.95)
    s.learned(always_listen())
    sim = Simulator(world, seed=0)
    d = s.begin_episode(1)
    sim.reset()
    while not s.evaluation_returns:
        o, r, term, trunc = sim.step(d.action)
        res = s.observe(d.episode_id, d.step, d.action, o, r, term, trunc)
        if res.next is not None and res.next.episode_id != d.episode_id:
            sim.reset()
        d = res.next
    [(n, success)] = s.evaluations
    [stats] = s.evaluation_returns
    assert (n, success, stats.n) == (10, 0.0, 3)
    assert stats.mean == stats.ci_low == stats.ci_high == -100.0
    assert stats.discounted == pytest.approx(-TIGER_GAMMA_SUM)


def test_every_lab_method_reports_the_returns_of_its_evaluations():
    from gdpsr_agent.lab.registry import RunTask
    from gdpsr_agent.lab.run import execute_task

    for method in ("psr", "rival-last-obs", "ns-lambda-0.9"):
        task = RunTask("tiger", method, 0.2, 0, 0, 40, 20, {"n_eval": 10, "first_batch": 20})
        result = execute_task(task)
        assert [n for n, _ in result.points] == [20, 40], method
        assert result.returns is not None and len(result.returns) == 2, method
        assert all(math.isfinite(v) for r in result.returns for v in r), method

"""Faults over DDS on loopback, each node its own process: kills, restarts, damaged files."""

from __future__ import annotations

import signal
from functools import partial

import numpy as np
import pytest
from rosutil import FAST_AGENT as FAST
from rosutil import RosClient, statuses, wait_for

pytestmark = [pytest.mark.ros, pytest.mark.slow]


def observations(client):
    from gdpsr_env.ros import interface as itf
    from gdpsr_msgs.msg import Observation

    return client.collect(Observation, itf.OBSERVATION_TOPIC, itf.STEP_QOS)


def watching(client):
    """Wait until the test's observation subscriber is matched with the env's publisher."""
    import time

    from gdpsr_env.ros import interface as itf

    topic = client.node.resolve_topic_name(itf.OBSERVATION_TOPIC)
    wait_for(lambda: client.node.count_publishers(topic) > 0, 30, "the env's observations")
    time.sleep(0.5)  # discovery completes on both sides


def settled(box, quiet=1.0, timeout=20.0):
    """The messages of ``box`` once no new one came for ``quiet`` seconds (a lagging
    subscriber catches up with what was sent before a node died)."""
    import time

    deadline = time.monotonic() + timeout
    n, since = len(box), time.monotonic()
    while time.monotonic() < deadline:
        time.sleep(0.05)
        if len(box) != n:
            n, since = len(box), time.monotonic()
        elif time.monotonic() - since >= quiet:
            break
    return list(box)


def in_order(small, big):
    """Whether ``small`` is a subsequence of ``big`` (a test subscriber may miss messages at
    the loop's full rate -- its reader history is finite -- so what it saw is checked as a
    subsequence, and the counts come from the env's own status)."""
    rest = iter(big)
    return all(any(x == y for y in rest) for x in small)


def latest(box, predicate, timeout, what):
    return wait_for(lambda: next((m for m in reversed(box) if predicate(m)), None), timeout, what)


def drop_mid_episode(env, box, seen, what, attempts=10):
    """Freeze ``env`` mid-episode until the agent drops the partial episode; its status then.

    A kill at a random moment can land between episodes (the agent relearning, or resetting),
    where there is nothing to drop. So the env is frozen (SIGSTOP) just after the test has seen
    it publish an observation that does not end its episode: the agent's next step then times
    out and it drops the episode. If nothing is dropped within a few step timeouts the freeze
    still came between episodes: the env runs on (SIGCONT) to the next such observation.
    """

    def under_way(since: int) -> bool:
        """A new observation since ``since`` was seen, and it does not end its episode."""
        last = seen[-1] if len(seen) > since else None
        return last is not None and not (last.terminal or last.truncated)

    for _ in range(attempts):
        since = len(seen)
        wait_for(partial(under_way, since), 60, f"an episode under way: {what}")
        env.send_signal(signal.SIGSTOP)
        try:
            return latest(box, lambda s: s.n_dropped_episodes >= 1, 8, what)
        except AssertionError:
            env.send_signal(signal.SIGCONT)
    raise AssertionError(f"no episode dropped after {attempts} freezes: {what}")


def completed_episodes(msgs):
    """Observation sequences of the episodes that ended (terminal or truncated), in order."""
    out, current = [], {}
    for m in msgs:
        seq = current.setdefault(m.episode_id, [])
        if m.step != len(seq) + 1:  # an episode id met again (a restarted env): start over
            seq.clear()
            if m.step != 1:
                continue
        seq.append(int(m.observation))
        if m.terminal or m.truncated:
            out.append(list(current.pop(m.episode_id)))
    return out


def rosbags_observations(bag):
    """Per trajectory, the observations read from the bag with rosbags (not the writer's
    library): a trajectory starts at step 1 of the observation topic."""
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.EMPTY)
    out = []
    with Reader(bag) as reader:
        for c in reader.connections:
            store.register(get_types_from_msg(c.msgdef.data, c.msgtype))
        conns = [c for c in reader.connections if c.topic.endswith("/observation")]
        for conn, _t, raw in reader.messages(connections=conns):
            msg = store.deserialize_cdr(raw, conn.msgtype)
            if msg.step == 1:
                out.append([])
            out[-1].append(int(msg.observation))
    return out


def bag_observations(contents):
    return [list(map(int, t.observations)) for t in contents.trajectories]


def replayed_observations(seed, resets, trajectories):
    """The observations a fresh GW-25 env with ``seed`` gives for the trajectories' actions.

    As the env node runs its simulator: one reset at start-up, ``resets`` more (its Reset
    calls), then each trajectory's actions, with a reset where an episode ends.
    """
    from gdpsr_env.simulator import Simulator
    from gdpsr_env.worlds import load_world

    sim = Simulator(load_world("gw25", max_steps=11), seed=seed)
    for _ in range(1 + resets):
        sim.reset()
    out = []
    for tr in trajectories:
        out.append([int(sim.step(int(a))[0]) for a in tr.actions])
        sim.reset()
    return out


def test_env_killed_mid_episode_partial_dropped_resumes_counts_match(nodes, ros_context, tmp_path):
    from gdpsr_agent.storage.bag import read_bag
    from gdpsr_env.ros import interface as itf
    from gdpsr_msgs.msg import EnvStatus

    run = tmp_path / "run"
    client = RosClient(ros_context)
    box, seen = statuses(client), observations(client)
    env_status = client.collect(EnvStatus, itf.ENV_STATUS_TOPIC, itf.LATCHED_QOS)
    env = nodes.start("gdpsr_env", "env_node", "--ros-args", "-p", "seed:=5")
    watching(client)
    agent = nodes.start(
        "gdpsr_agent",
        "agent_node",
        "--ros-args",
        *FAST,
        "-p",
        "max_trajectories:=80",
        "-p",
        "step_timeout:=1.0",
        "-p",
        f"checkpoint_dir:={run}",
    )
    try:
        latest(box, lambda s: s.n_trajectories >= 5, 60, f"agent acting\n{nodes.log_of(agent)}")
        s = drop_mid_episode(
            env, box, seen, f"the partial episode dropped ({nodes.log_of(agent)})"
        )
        nodes.stop(env, signal.SIGKILL)
        before = settled(seen)
        n_at_kill = s.n_trajectories
        # The first env cannot publish its last count (SIGKILL): the agent's count at the drop
        # is the first env's completed episodes; the second env's own count must complete it.
        first_count = n_at_kill
        env2 = nodes.start("gdpsr_env", "env_node", "--ros-args", "-p", "seed:=6")
        done = latest(box, lambda s: s.done, 90, f"the budget\n{nodes.log_of(agent)}")
        assert done.n_trajectories == 80 and done.n_dropped_episodes == 1
        assert 5 <= n_at_kill < 80
        # Each env counts its own completed episodes: together they are the trajectories.
        first = completed_episodes(before)
        second = latest(
            env_status,  # (the first env's counts stay below: it had first_count, then died)
            lambda s: s.episodes_completed == 80 - first_count,
            10,
            f"the restarted env's count to complete the budget ({first_count} before)",
        )
        assert second.episodes_completed + first_count == 80, "completed episodes = trajectories"
        assert nodes.stop(agent) == 0
        contents = read_bag(run / "bag")
        recorded = bag_observations(contents)
        assert len(recorded) == 80
        assert in_order(first, recorded[:first_count]) and len(first) > 0
        # After the restart, every recorded observation is the second env's: its simulator
        # (seed 6), replayed on the recorded actions, gives exactly them. (The test's own
        # subscriber cannot check these: the agent may discover the new env, and finish the
        # budget, before the test's subscriber has matched its publisher.)
        resets = nodes.log_of(env2).count("abandoned")  # Reset calls, before any trajectory
        assert (
            replayed_observations(6, resets, contents.trajectories[first_count:])
            == recorded[first_count:]
        )
        assert rosbags_observations(run / "bag") == recorded
        assert contents.unfinished == [] and contents.info["world"] == "gw25"
        assert "episode dropped" in nodes.log_of(agent)
        assert nodes.stop(env2) == 0
    finally:
        client.close()


def test_agent_killed_and_restarted_from_its_files_loses_no_trajectory(
    nodes, ros_context, tmp_path
):
    from gdpsr_agent.storage.bag import read_bag
    from gdpsr_agent.storage.checkpoint import load_checkpoint

    run = tmp_path / "run"
    args = ["--ros-args", *FAST, "-p", "max_trajectories:=120", "-p", f"checkpoint_dir:={run}"]
    from gdpsr_env.ros import interface as itf
    from gdpsr_msgs.msg import EnvStatus

    client = RosClient(ros_context)
    box, seen = statuses(client), observations(client)
    env_status = client.collect(EnvStatus, itf.ENV_STATUS_TOPIC, itf.LATCHED_QOS)
    env = nodes.start("gdpsr_env", "env_node", "--ros-args", "-p", "seed:=5")
    watching(client)
    agent = nodes.start("gdpsr_agent", "agent_node", *args)
    try:
        latest(
            box,
            lambda s: s.iteration >= 1 and s.n_trajectories >= 25,
            90,
            f"a checkpoint and more\n{nodes.log_of(agent)}",
        )
        # (the checkpoint is written after the iteration's status is published)
        wait_for(
            lambda: all((run / f"checkpoint.{x}").is_file() for x in ("npz", "json")),
            30,
            "the first checkpoint",
        )
        nodes.stop(agent, signal.SIGKILL)
        seen_at_kill = completed_episodes(settled(seen))
        completed = settled(env_status)[-1].episodes_completed  # the env's own count
        bag = read_bag(run / "bag")  # what a crash leaves is readable
        _learner, ckpt, _info = load_checkpoint(run / "checkpoint")
        n_bag = len(bag.trajectories)
        assert bag.unfinished and 20 <= len(ckpt) <= n_bag
        # At most the trajectory in progress is lost.
        assert completed - 1 <= n_bag <= completed
        assert in_order(seen_at_kill[:-1], bag_observations(bag)) and len(seen_at_kill) > 1
        for a, b in zip(bag.trajectories, ckpt, strict=False):
            assert np.array_equal(a.observations, b.observations)

        # Restarted with the same files: resumes, completes the crashed file, continues.
        box2 = statuses(client)
        agent2 = nodes.start("gdpsr_agent", "agent_node", *args, "-p", "resume:=true")
        done = latest(box2, lambda s: s.done, 90, f"resumed budget\n{nodes.log_of(agent2)}")
        assert done.n_trajectories == 120
        assert nodes.stop(agent2) == 0
        log = nodes.log_of(agent2)
        assert f"bag {run / 'bag'}: completed the file(s) a crashed run left" in log
        final = read_bag(run / "bag")
        _learner, ckpt2, _info = load_checkpoint(run / "checkpoint")
        assert len(final.trajectories) == len(ckpt2) == 120
        assert final.unfinished == [] and len(final.files) == 2
        assert bag_observations(final)[:n_bag] == bag_observations(bag)
        for a, b in zip(final.trajectories, ckpt2, strict=True):
            assert np.array_equal(a.observations, b.observations) and a.terminal == b.terminal
        assert rosbags_observations(run / "bag") == bag_observations(final)
        assert nodes.stop(env) == 0
    finally:
        client.close()


@pytest.mark.parametrize("damage", ["checkpoint", "bag"])
def test_damaged_checkpoint_or_bag_is_refused_and_nothing_is_written(nodes, tmp_path, damage):
    from gdpsr_agent.storage.bag_writer import BagWriter, trajectory_messages
    from gdpsr_agent.storage.checkpoint import save_checkpoint
    from gdpsr_agent.tpsr.learner import GoalDirectedLearner
    from gdpsr_env.worlds import load_world

    run = tmp_path / "run"
    world = load_world("gw25")
    learner = GoalDirectedLearner(4, 16, fqi_iterations=3, grow_iterations=2, random_state=0)
    trajectories = learner.sample(world, 25, np.random.default_rng(0))
    learner.partial_fit(trajectories[:20])
    save_checkpoint(run / "checkpoint", learner, trajectories)
    with BagWriter(run / "bag", {"n_actions": 4, "n_observations": 16}) as w:
        for i, t in enumerate(trajectories):
            w.write_trajectory(trajectory_messages(t, i + 1, 10**9 * (i + 1)))
    if damage == "checkpoint":
        npz = run / "checkpoint.npz"
        npz.write_bytes(npz.read_bytes()[: npz.stat().st_size // 2])
        reason = "does not match its recorded hash"
    else:
        mcap = run / "bag" / "bag_0.mcap"
        mcap.write_bytes(mcap.read_bytes()[: mcap.stat().st_size // 2])
        reason = "is truncated"
    before = {p: p.read_bytes() for p in run.rglob("*") if p.is_file()}
    agent = nodes.start(
        "gdpsr_agent",
        "agent_node",
        "--ros-args",
        *FAST,
        "-p",
        f"checkpoint_dir:={run}",
        "-p",
        "resume:=true",
    )
    code = agent.wait(30)
    log = nodes.log_of(agent)
    assert code == 2 and reason in log, log
    after = {p: p.read_bytes() for p in run.rglob("*") if p.is_file()}
    assert after == before, "a refused resume writes nothing"

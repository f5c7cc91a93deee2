"""The client side of the env contract, shared by the agent and the policy runner nodes.

:class:`EpisodeNode` connects to an environment (``env/describe``, ``env/reset`` when the env
is mid-episode), runs episodes through an :class:`~gdpsr_agent.acting.session.AgentSession` — one
``Action`` per awaited ``Observation`` —, publishes a :class:`FilterState` per step, rejects and
counts observations that are out of turn or malformed, and when an observation does not come
within ``step_timeout`` it drops the partial episode and waits for the environment to answer
``env/describe`` again (e.g. after a restart). Subclasses create the session and react to
completed trajectories and evaluations.

The watchdog runs on the steady clock, so a node on ``use_sim_time:=true`` connects and acts
before (and without) ``/clock``; every wait that can last (for the environment, for DDS to
match the step topics, for an observation, for ``/clock``, and a subclass's own, see
:meth:`EpisodeNode.idle_reason`) is logged with its reason once it lasts
:data:`~gdpsr_env.ros.clock.STALL_AFTER` seconds (:class:`~gdpsr_env.ros.clock.Waits`).

Foreign publishers. ``env/describe`` gives the env's id, which the env puts in the
``header.frame_id`` of each of its observations; an observation with any other id (a second
simulator, a bag replay, junk on the topic) is counted as ``foreign_publisher`` and touches
nothing. The node's own id goes in its actions and its describe/reset requests: an env serves
one agent at a time, and an agent told that its env serves another one waits (logged).
The observation reader keeps every sample (KEEP_ALL, see ``interface.STEP_READER_QOS``), so a
flood cannot push the env's observation out of its history before it is taken.

Lifecycle (:mod:`gdpsr_env.ros.lifecycle`). Unconfigured, the node does not ask for the
environment; configured, it connects and makes its session; only while active does it start
episodes (:attr:`~gdpsr_agent.acting.session.AgentSession.paused` otherwise: the episode in
progress completes). Cleanup forgets the session, the connection and a halt. Subclasses call
:meth:`~gdpsr_env.ros.lifecycle.ManagedNode.start_lifecycle` at the end of their ``__init__``.
"""

from __future__ import annotations

import secrets
import threading
import time
from typing import Any

from rclpy.callback_groups import MutuallyExclusiveCallbackGroup

from gdpsr_agent.acting.session import AgentSession, Decision, Observed
from gdpsr_env.ros import interface as itf
from gdpsr_env.ros import wire
from gdpsr_env.ros.clock import CLOCK_TOPIC, STALL_AFTER, Waits, steady_timer
from gdpsr_env.ros.dedicated import DedicatedSubscription
from gdpsr_env.ros.lifecycle import ManagedNode
from gdpsr_env.ros.throttle import Throttle
from gdpsr_msgs.msg import Action, FilterState, Observation
from gdpsr_msgs.srv import DescribeEnv, Reset

#: Seconds between two "no answer from the environment" warnings.
WAIT_LOG_PERIOD = 5.0
#: Seconds to wait for an answer of env/describe or env/reset before asking again (a server
#: killed with SIGKILL can still look ready for a while: the request would wait forever).
CALL_TIMEOUT = 2.0
#: Seconds between two env/describe calls while the env serves another agent.
BUSY_RETRY = 1.0


class EpisodeNode(ManagedNode):
    """Base node: drives episodes in an env node through an :class:`AgentSession`.

    The ``control`` callback group (the watchdog timer, service responses) is mutually
    exclusive; observations arrive in their own thread (:class:`DedicatedSubscription`), and
    ``self._lock`` guards the session against it and the other groups' callbacks.
    """

    def __init__(self, name: str) -> None:
        super().__init__(name)
        self._lock = threading.RLock()
        self._control_group = MutuallyExclusiveCallbackGroup()
        self.session: AgentSession | None = None
        self.halted = ""  # non-empty: a fatal reason; the node stays up but does not act
        self.env_world = ""
        self.env_fingerprint = ""  # the world's fingerprint from env/describe ("" unknown)
        self._describe_future = None
        self._reset_future = None
        self._connected = False
        self._next_episode = 1
        self._sent_at = 0.0
        self._called_at = 0.0
        self.waits = Waits.for_node(self)
        self.agent_id = f"agent-{secrets.token_hex(6)}"  # this node's id, see the docstring
        self.env_id: str | None = None  # the env's, from env/describe
        self._retry_at = 0.0
        self._warn = Throttle(5.0)  # rejected observations: one line per kind per 5 s

        self._action_pub = self.create_publisher(
            Action, itf.ACTION_TOPIC, itf.STEP_QOS, event_callbacks=itf.PUBLISHER_EVENTS
        )
        self._state_pub = self.create_publisher(
            FilterState,
            itf.FILTER_STATE_TOPIC,
            itf.TELEMETRY_QOS,
            event_callbacks=itf.PUBLISHER_EVENTS,
        )
        # Observations are taken in a thread of their own (the lockstep's hot path; see
        # gdpsr_env.ros.dedicated), under self._lock like every callback that touches the session.
        self._observations = DedicatedSubscription(
            self,
            Observation,
            itf.OBSERVATION_TOPIC,
            itf.STEP_READER_QOS,
            self._on_observation,
            event_callbacks=itf.SUBSCRIPTION_EVENTS,
            raw=True,  # CDR bytes, unpacked by gdpsr_env.ros.wire (no message objects per step)
            name="gdpsr-observations",
        )
        self._describe = self.create_client(
            DescribeEnv, itf.DESCRIBE_SERVICE, callback_group=self._control_group
        )
        self._reset = self.create_client(
            Reset, itf.RESET_SERVICE, callback_group=self._control_group
        )
        steady_timer(self, 0.2, self._watchdog, callback_group=self._control_group)
        # Nothing is awaited before a session exists (made once env/describe answers, in the
        # executor), so observations may be taken from now on.
        self._observations.start()

    def close(self) -> None:
        """Stop the observation thread (shutdown transition, exit)."""
        self._observations.close()

    def destroy_node(self) -> None:
        """Stop the observation thread, then destroy the node."""
        self._observations.close()
        super().destroy_node()

    # ---- lifecycle -----------------------------------------------------------------------------
    def activate_node(self) -> None:
        """Act: start an episode now if connected (the state is already active)."""
        with self._lock:
            if self.session is not None:
                self.session.paused = False
            self.kick()

    def deactivate_node(self) -> None:
        """Start no episode; the one in progress completes."""
        with self._lock:
            s = self.session
            if s is None:
                return
            s.paused = True
            if s.episode is not None:
                self.get_logger().info(
                    f"deactivated: episode {s.episode.episode_id} completes, no new one starts"
                )

    def cleanup_node(self) -> None:
        """Forget the session, the connection and a halt; the next configure connects anew."""
        for client, future in (
            (self._describe, self._describe_future),
            (self._reset, self._reset_future),
        ):
            if future is not None:
                client.remove_pending_request(future)
        with self._lock:
            self._describe_future = self._reset_future = None
            self.session = None
            self._connected = False
            self.env_id = None
            self.env_world = self.env_fingerprint = ""
            self.halted = ""
            self._retry_at = 0.0

    # ---- hooks for subclasses ----------------------------------------------------------------
    def step_timeout(self) -> float:
        """Seconds to wait for an observation (a subclass reads its parameter)."""
        return 5.0

    def make_session(self, description: DescribeEnv.Response) -> AgentSession:
        """Create the session once the environment is known."""
        raise NotImplementedError

    def on_session(self) -> None:
        """Called (under the lock) right after the session is created."""

    def on_result(self, result: Observed, data: bytes, stamp_ns: int) -> None:
        """Called (under the lock) after an accepted observation.

        ``data``: the ``Observation`` as taken (CDR bytes, see :mod:`gdpsr_env.ros.wire`);
        ``stamp_ns``: when it was taken (node clock, nanoseconds).
        """

    def on_sent(self, decision: Decision, data: bytes, stamp_ns: int) -> None:
        """Called (under the lock) after an ``Action`` was published (its CDR bytes and stamp)."""

    def on_rejected(self, kind: str) -> None:
        """Called (under the lock) after a rejected observation."""

    def on_idle(self) -> None:
        """Called (under the lock) when the session has no episode to start."""

    def on_dropped(self) -> None:
        """Called (under the lock) after an episode was dropped on a timeout."""

    def idle_reason(self) -> str | None:
        """Why the session starts no episode though connected (under the lock), or None.

        None also when idling is the point (the budget is done); a subclass names its own
        waits (a policy to come, learning to finish).
        """
        return None

    # ---- waits ---------------------------------------------------------------------------------
    def _note_waits(self, now: float) -> None:
        """Tell :attr:`waits` what the node waits for now (called by the watchdog)."""
        w = self.waits
        if self.get_parameter("use_sim_time").value and self.get_clock().now().nanoseconds == 0:
            w.waiting(
                "clock",
                f"use_sim_time is true and nothing has published {CLOCK_TOPIC} yet: ROS time "
                "stands at 0 (acting goes on; start the env with publish_clock:=true, or a "
                "simulator)",
            )
        else:
            w.done("clock")
        with self._lock:
            s = self.session
            level = "info"
            state = self.lifecycle_state
            if self.halted or state == "finalized":
                reason = None
            elif state == "unconfigured":
                reason = f"to be configured (lifecycle: {self._change_state_name()})"
            elif s is None or not self._connected:
                describe = self.resolve_service_name(itf.DESCRIBE_SERVICE)
                if self._describe_future is not None or self._reset_future is not None:
                    reason = f"for an answer of {describe} or env/reset"
                elif not self._describe.service_is_ready():
                    reason = f"for {describe} (is the env node running?)"
                else:
                    reason = f"to connect through {describe}"
            elif s.awaiting is not None:
                late = now - self._sent_at
                d = s.awaiting
                reason = (
                    f"for the observation of episode {d.episode_id} step {d.step} "
                    f"(dropped after step_timeout {self.step_timeout():g} s)"
                    if late >= STALL_AFTER
                    else None
                )
                level = "warning"
            elif s.episode is None and state != "active":
                reason = f"to be activated (lifecycle {state}: {self._change_state_name()})"
            elif s.episode is None:
                reason = self._match_reason() or self.idle_reason()
            else:
                reason = None
        if reason is None:
            w.done("acting")
        else:
            w.waiting("acting", reason, level)

    def _change_state_name(self) -> str:
        return f"{self.get_fully_qualified_name()}/change_state"

    def _match_reason(self) -> str | None:
        """Why the step topics cannot carry an episode yet (DDS matching), or None."""
        if self._action_pub.get_subscription_count() == 0:
            return f"for a subscriber of {self._action_pub.topic_name} (the env's; DDS discovery)"
        observation = self.resolve_topic_name(itf.OBSERVATION_TOPIC)
        if self.count_publishers(observation) == 0:
            return f"for a publisher of {observation} (the env's; DDS discovery)"
        return None

    # ---- connection --------------------------------------------------------------------------
    def _watchdog(self) -> None:
        now = time.monotonic()
        self._note_waits(now)
        if self.lifecycle_state not in ("inactive", "active"):
            return  # unconfigured: the environment is not asked for
        with self._lock:
            if self.halted:
                return
            if self._connected and self.session is not None:
                s = self.session
                if s.awaiting is not None and now - self._sent_at > self.step_timeout():
                    s.drop_episode()
                    self._connected = False
                    self.get_logger().warning(
                        f"no observation for {self.step_timeout()} s: episode dropped "
                        f"({s.dropped} so far); waiting for the environment"
                    )
                    self.on_dropped()
                elif s.episode is None:
                    self.kick()
                return
        if self._describe_future is not None or self._reset_future is not None:
            if now - self._called_at > CALL_TIMEOUT:
                self._abandon_calls()
            return
        if now < self._retry_at:
            return
        if not self._describe.service_is_ready():
            return  # said by _note_waits once it lasts
        self._called_at = now
        self._describe_future = self._describe.call_async(
            DescribeEnv.Request(agent_id=self.agent_id)
        )
        self._describe_future.add_done_callback(self._on_described)

    def _abandon_calls(self) -> None:
        """Forget unanswered env/describe or env/reset calls; the watchdog asks again."""
        for client, future in (
            (self._describe, self._describe_future),
            (self._reset, self._reset_future),
        ):
            if future is not None:
                client.remove_pending_request(future)
        self._describe_future = self._reset_future = None
        self.get_logger().warning(
            f"no answer from the environment in {CALL_TIMEOUT} s; asking again",
            throttle_duration_sec=WAIT_LOG_PERIOD,
        )

    def _on_described(self, future: Any) -> None:
        if future is not self._describe_future:
            return  # abandoned
        self._describe_future = None
        try:
            d: DescribeEnv.Response = future.result()
        except Exception as exc:  # the service went away mid-call: the watchdog retries
            self.get_logger().warning(f"{itf.DESCRIBE_SERVICE} failed: {exc}")
            return
        if d is None:
            return
        if d.agent_id and d.agent_id != self.agent_id:
            self._retry_at = time.monotonic() + BUSY_RETRY
            self.get_logger().warning(
                f"the environment serves another agent ({d.agent_id!r}; this one is "
                f"{self.agent_id!r}): waiting until it stops (one agent per env)",
                throttle_duration_sec=WAIT_LOG_PERIOD,
            )
            return
        with self._lock:
            self.env_id = d.env_id
            # The world's fingerprint (a DescribeEnv field since gdpsr_msgs added it: empty
            # from an env built before, and then nothing is checked against it).
            fingerprint = str(getattr(d, "world_fingerprint", "") or "")
            if self.session is None:
                self.env_world, self.env_fingerprint = d.world, fingerprint
                self.get_logger().info(
                    f"world {d.world!r}: {d.n_actions} actions, {d.n_observations} "
                    f"observations, max_steps {d.max_steps}"
                )
                self.session = self.make_session(d)
                self.session.paused = self.lifecycle_state != "active"
                self.on_session()
                if self.halted:
                    return
            elif (d.n_actions, d.n_observations) != (
                self.session.n_actions,
                self.session.n_observations,
            ):
                self.halted = (
                    f"the environment changed size ({d.n_actions} actions, "
                    f"{d.n_observations} observations): not resuming"
                )
                self.get_logger().error(self.halted)
                return
            elif fingerprint and self.env_fingerprint and fingerprint != self.env_fingerprint:
                # Same sizes, another world (an env restarted on another map): its trajectories
                # must not join this session's under the old world's name.
                self.halted = (
                    f"the environment serves another world ({d.world!r}, "
                    f"{fingerprint[:19]}; this session's is {self.env_world!r}, "
                    f"{self.env_fingerprint[:19]}): not resuming"
                )
                self.get_logger().error(self.halted)
                return
            self.env_world = d.world
            if d.next_step != 1:  # joined mid-episode: start a fresh one
                self._called_at = time.monotonic()
                self._reset_future = self._reset.call_async(Reset.Request(agent_id=self.agent_id))
                self._reset_future.add_done_callback(self._on_reset)
                return
            self._connect(int(d.episode_id))

    def _on_reset(self, future: Any) -> None:
        if future is not self._reset_future:
            return  # abandoned
        self._reset_future = None
        try:
            r: Reset.Response = future.result()
        except Exception as exc:
            self.get_logger().warning(f"{itf.RESET_SERVICE} failed: {exc}")
            return
        if r is None:
            return
        if not r.success:  # e.g. another agent took the env meanwhile: ask again later
            self._retry_at = time.monotonic() + BUSY_RETRY
            self.get_logger().warning(
                f"{itf.RESET_SERVICE} refused: {r.message}", throttle_duration_sec=WAIT_LOG_PERIOD
            )
            return
        with self._lock:
            self._connect(int(r.episode_id))

    def _connect(self, episode_id: int) -> None:
        self._connected = True
        self._next_episode = episode_id
        if self.lifecycle_state == "active":
            self.get_logger().info(f"acting in {self.env_world!r} from episode {episode_id}")
        else:
            self.get_logger().info(
                f"connected to {self.env_world!r} at episode {episode_id}; acting once active"
            )
        self.kick()

    # ---- acting ------------------------------------------------------------------------------
    def kick(self) -> None:
        """Start an episode if connected and idle (call under the lock)."""
        s = self.session
        if s is None or not self._connected or s.episode is not None or self.halted:
            return
        if self.lifecycle_state != "active":
            return  # inactive: activate_node kicks
        # Both directions must be matched, or the first action or its answer could be lost
        # (reliable but volatile); the watchdog retries every 0.2 s.
        if self._match_reason() is not None:
            return
        decision = s.begin_episode(self._next_episode)
        if decision is None:
            self.on_idle()
        else:
            self._send(decision)

    def _send(self, d: Decision) -> None:
        now = self.get_clock().now()
        data = wire.encode_action(d.episode_id, d.step, d.action, now.nanoseconds, self.agent_id)
        self._sent_at = time.monotonic()
        self._action_pub.publish(data)
        self.on_sent(d, data, now.nanoseconds)
        if self._state_pub.get_subscription_count() == 0:
            return  # nobody listens: building it as an rclpy message cost ~1/3 of a step
        self._state_pub.publish(
            wire.encode_filter_state(
                d.episode_id, d.step, d.state, d.q_values, d.action, d.greedy, d.iteration,
                now.nanoseconds,
            )
        )  # fmt: skip

    def _on_observation(self, data: bytes) -> None:
        stamp_ns = self.get_clock().now().nanoseconds  # when it was taken (the bag's log time)
        with self._lock:
            s = self.session
            if s is None or self.halted:
                return  # not acting: nothing is awaited
            try:
                msg = wire.decode_observation(data)
            except ValueError as exc:
                s.rejected["malformed"] += 1
                if self._warn.due("malformed"):
                    self.get_logger().warning(
                        f"rejected observation (malformed): {exc} "
                        f"[{s.rejected['malformed']} so far]"
                    )
                self.on_rejected("malformed")
                return
            if msg.frame_id != self.env_id:
                s.rejected["foreign_publisher"] += 1
                if self._warn.due("foreign_publisher"):
                    self.get_logger().warning(
                        f"rejected observation (foreign_publisher): from {msg.frame_id!r}, not "
                        f"the env's {self.env_id!r} [{s.rejected['foreign_publisher']} so far]"
                    )
                self.on_rejected("foreign_publisher")
                return
            if not self._connected:
                return  # the env's, but nothing is awaited (re-syncing)
            result = s.observe(
                int(msg.episode_id),
                int(msg.step),
                int(msg.action),
                int(msg.observation),
                float(msg.reward),
                bool(msg.terminal),
                bool(msg.truncated),
            )
            if result.rejected:
                if self._warn.due(result.rejected):
                    self.get_logger().warning(
                        f"rejected observation ({result.rejected}): episode {msg.episode_id} "
                        f"step {msg.step} [{s.rejected[result.rejected]} so far]"
                    )
                self.on_rejected(result.rejected)
                return
            if (
                result.completed is not None
                or result.evaluated is not None
                or result.next is None
                or result.next.episode_id != msg.episode_id
            ):
                self._next_episode = int(msg.episode_id) + 1
            self.on_result(result, data, stamp_ns)
            if result.next is not None:
                self._send(result.next)
            elif s.episode is None:
                self.on_idle()

"""A foreign publisher: junk on the lockstep topics, at full speed (tests, ``scripts/bench``).

Usage: ``python -m gdpsr_agent.ros.junk_peer N [--seed S]``. Waits until the env's action
reader and the agent's observation reader are matched, then publishes N junk ``Observation``s on
``observation`` and N junk ``Action``s on ``action`` (interleaved, as fast as it can): random
episode ids and steps (some the current ones), NaN/inf/huge rewards, out-of-range codes, and
sender ids (``header.frame_id``) that are random, empty, or look like a gdpsr node's. Its
writers keep every sample (reliable, keep-all) so that none is lost on this side. Prints one
JSON line ``{"observations": n, "actions": n, "full_waits": n, "seconds": t, "start": t0}``
(``start``: wall-clock time, seconds since the epoch, of the first junk message) and exits
(``full_waits``: publishes retried because the writer's history was full, i.e. the readers
lagged: the rate is the most DDS and the nodes take).
"""

from __future__ import annotations

import argparse
import json
import math
import random
import time

import rclpy
from rclpy.duration import Duration
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from gdpsr_env.ros import wire
from gdpsr_msgs.msg import Action, Observation

#: Writers that keep every sample: what the readers do not take yet is resent, not dropped.
JUNK_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_ALL,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)


def main() -> None:
    """Entry point (see the module docstring)."""
    parser = argparse.ArgumentParser(prog="python -m gdpsr_agent.ros.junk_peer")
    parser.add_argument("n", type=int)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    rng = random.Random(args.seed)
    rclpy.init()
    node = rclpy.create_node("junk_peer")
    obs_pub = node.create_publisher(Observation, "observation", JUNK_QOS)
    act_pub = node.create_publisher(Action, "action", JUNK_QOS)
    deadline = time.monotonic() + 60
    while obs_pub.get_subscription_count() < 1 or act_pub.get_subscription_count() < 1:
        assert time.monotonic() < deadline, "no reader matched"
        time.sleep(0.05)
    time.sleep(1.0)  # the readers' side of discovery catches up (else early samples are lost)
    ids = ["", "env-000000000000", "agent-000000000000", "gdpsr_env", "map"]
    rewards = [math.nan, math.inf, -math.inf, 1e308, 0.0, 1.0]
    sent_obs = sent_act = waits = 0

    def publish(pub, data: bytes) -> None:
        nonlocal waits
        while True:
            try:
                pub.publish(data)
                return
            except Exception:  # noqa: BLE001 - the writer's history is full: the readers lag
                waits += 1
                time.sleep(0.001)

    t0, start = time.monotonic(), time.time()
    for i in range(args.n):
        fid = ids[i % len(ids)] if i % 3 else f"junk-{rng.getrandbits(32):08x}"
        episode, step = rng.randrange(0, 50), rng.randrange(0, 12)
        publish(obs_pub, wire.encode_observation(
            episode, step, rng.randrange(-5, 10), rng.randrange(-5, 2**31 - 1),
            rewards[i % len(rewards)], bool(i & 1), bool(i & 2), time.time_ns(), fid,
        ))  # fmt: skip
        sent_obs += 1
        publish(act_pub, wire.encode_action(episode, step, rng.randrange(-5, 10), time.time_ns(),
                                            fid))  # fmt: skip
        sent_act += 1
    seconds = time.monotonic() - t0
    # Reliable writers resend what a reader has not acknowledged; stay until the readers have.
    for pub in (obs_pub, act_pub):
        pub.wait_for_all_acked(Duration(seconds=60))
    print(json.dumps({"observations": sent_obs, "actions": sent_act, "full_waits": waits,
                      "seconds": seconds, "start": start}), flush=True)  # fmt: skip
    node.destroy_node()
    rclpy.try_shutdown()


if __name__ == "__main__":
    main()

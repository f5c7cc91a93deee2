"""Names and QoS of the gdpsr interface contract (docs/design.md, "Interface"), used by every node.

Names are relative, so a namespace (``--ros-args -r __ns:=/robot1``) moves everything.
"""

from __future__ import annotations

from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
    qos_profile_sensor_data,
)

ACTION_TOPIC = "action"
OBSERVATION_TOPIC = "observation"
POLICY_TOPIC = "policy"
LEARNING_STATUS_TOPIC = "learning_status"
FILTER_STATE_TOPIC = "filter_state"
ENV_STATUS_TOPIC = "env/status"
DESCRIBE_SERVICE = "env/describe"
RESET_SERVICE = "env/reset"
SAVE_SERVICE = "agent/save"
LOAD_SERVICE = "agent/load"

#: The action/observation exchange: nothing may be lost, a short backlog is kept.
STEP_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=100,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)

#: The readers of the exchange (the env's actions, the agent's observations): every sample is
#: kept until taken (bounded by the middleware's resource limits, beyond which a reliable
#: writer waits and resends), so a flood from a foreign publisher delays the peer's message but
#: cannot push it out of a keep-last history. History is not part of QoS matching: any
#: STEP_QOS writer matches.
STEP_READER_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_ALL,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)

#: Latched state (policy, status): the last value reaches late subscribers.
LATCHED_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)

#: Per-step telemetry: like sensor data, the newest matters and losses are fine.
TELEMETRY_QOS = qos_profile_sensor_data

#: Event callbacks of every publisher and subscription of the nodes: rclpy's default
#: incompatible-QoS and incompatible-type handlers are not registered. Each adds a waitable
#: that every executor wake-up visits, which slows the env<->agent step measurably. A peer
#: whose QoS or type does not match still gets rclpy's (or rclcpp's) warning on its own
#: side, and `scripts/topic` keeps them.
PUBLISHER_EVENTS = PublisherEventCallbacks(use_default_callbacks=False)
SUBSCRIPTION_EVENTS = SubscriptionEventCallbacks(use_default_callbacks=False)

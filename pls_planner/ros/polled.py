"""Subscriptions the executor never wakes up for: the node takes their messages when a cycle needs them.

rclpy's executor costs a few hundred microseconds of Python per message it hands to a callback
(it rebuilds its wait set, takes the message, runs the callback as a task). At the UR driver's
500 Hz, for our arm and for the other one, that alone is about 40 % of a core. A joint-state
subscription here is an ordinary rclpy subscription (remapping, QoS and the graph see it as
usual) in a callback group the executor never waits on; its messages queue in DDS (KEEP_LAST
``depth``) and :meth:`PolledSubscription.take` drains them, serialized, before each cycle. Each
comes with when it arrived: the middleware's reception time, moved onto the node's clock by its
age.
"""

from __future__ import annotations

import time
from typing import Any

from rclpy.callback_groups import CallbackGroup
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

__all__ = ["PolledGroup", "PolledSubscription", "STATE_QUEUE_DEPTH", "polled_qos"]

STATE_QUEUE_DEPTH = 128  # states queued between two takes: 0.25 s at 500 Hz (a cycle is 0.1 s)


def polled_qos(depth: int = STATE_QUEUE_DEPTH) -> QoSProfile:
    """Best effort (as sensor data; a reliable publisher matches too), the latest ``depth`` kept."""
    return QoSProfile(reliability=ReliabilityPolicy.BEST_EFFORT, durability=DurabilityPolicy.VOLATILE,
                      history=HistoryPolicy.KEEP_LAST, depth=depth)


class PolledGroup(CallbackGroup):
    """A callback group whose entities the executor never waits on nor runs."""

    def can_execute(self, entity: Any) -> bool:
        return False

    def beginning_execution(self, entity: Any) -> bool:
        return False

    def ending_execution(self, entity: Any) -> None:
        return None


class PolledSubscription:
    """A raw subscription of ``node`` to ``topic`` whose messages are taken by :meth:`take`."""

    def __init__(self, node: Any, msg_type: Any, topic: str, group: PolledGroup, depth: int = STATE_QUEUE_DEPTH):
        self.node = node
        self.sub = node.create_subscription(msg_type, topic, _never, polled_qos(depth), callback_group=group, raw=True)
        self.msg_type = msg_type
        self.taken = 0

    def take(self, now_s: float, limit: int = 10 * STATE_QUEUE_DEPTH) -> list[tuple[bytes, float]]:
        """Every queued message (at most ``limit``), oldest first, as (serialized bytes, when it
        arrived on the node's clock, ``now_s`` being the node's time now)."""
        out: list[tuple[bytes, float]] = []
        handle = self.sub.handle
        wall_ns = time.time_ns()
        with handle:
            for _ in range(limit):
                got = handle.take_message(self.msg_type, True)
                if got is None:
                    break
                raw, info = got
                recv_ns = int(info.get("received_timestamp", 0) or 0) if isinstance(info, dict) else 0
                age_s = (wall_ns - recv_ns) * 1e-9 if recv_ns > 0 else 0.0
                out.append((raw, now_s - max(age_s, 0.0)))
        self.taken += len(out)
        return out


def _never(_msg: Any) -> None:  # the executor never calls it (PolledGroup)
    return None


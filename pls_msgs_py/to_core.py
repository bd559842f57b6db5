"""Messages -> the replanning core's inputs: the node (and the simulations and tests that feed
the core messages) convert here, so the core only sees numpy arrays and core types.

- :class:`StateFeed` (and :func:`deliver_joint_state`): a sensor_msgs/JointState of either arm,
  as an object or serialized -> a state sample of the core, or, when it is refused, the core's
  record of an input fault (and the typed error);
- :func:`goal_request`: a goal message -> :class:`pls_planner.replan.goals.GoalRequest`.
"""

from __future__ import annotations

import weakref
from typing import Any, Callable

from pls_planner.errors import PlsError
from pls_planner.replan.goals import GoalKind, GoalRequest

from .convert import joint_goal_to_q, pose_to_matrix
from .decoder import JointStateDecoder
from .errors import MessageError

__all__ = ["StateFeed", "deliver_joint_state", "goal_request"]


class StateFeed:
    """Joint-state messages of either arm into ``core`` (a
    :class:`~pls_planner.replan.cycle.PlannerCore`): a message object, or its serialized bytes
    from a raw subscription, decoded at a bounded cost (:class:`~.decoder.JointStateDecoder`, one
    per arm, its name lookup cached); ``deserialize``: bytes -> message, for bytes that are not
    plain CDR. A refused message is recorded as the arm's input fault and raises its typed error."""

    def __init__(self, core: Any, deserialize: Callable[[bytes], Any] | None = None):
        self.core = core
        self.deserialize = deserialize
        self._decoders: dict[Any, JointStateDecoder] = {}
        self.received: dict[Any, int] = {}  # messages delivered per arm (good or refused)

    def decoder(self, arm: Any) -> JointStateDecoder:
        dec = self._decoders.get(arm)
        if dec is None or dec.tf_prefix != self.core.input_prefix(arm):
            names, prefix, what = self.core.input_joints(arm)
            dec = self._decoders[arm] = JointStateDecoder(names, prefix, what)
        return dec

    def skip(self, arm: Any, n: int = 1) -> None:
        """``n`` messages of ``arm`` were received and left undecoded (older than what the core keeps)."""
        self.received[arm] = self.received.get(arm, 0) + n

    def deliver(self, arm: Any, msg: Any, recv_s: float | None = None, receipt: Any = None) -> None:
        """``msg`` of ``arm`` received at ``recv_s`` (node clock; None: the core reads its clock
        now, after noting the clock's epoch), or at ``receipt`` (the epoch noted before its time
        was read)."""
        receipt = receipt or self.core.receipt(recv_s)
        self.received[arm] = self.received.get(arm, 0) + 1
        dec = self.decoder(arm)
        try:
            if isinstance(msg, (bytes, bytearray, memoryview)):
                s = dec.decode_cdr(msg)
                if s is None:  # not plain CDR: deserialized the slow way
                    if self.deserialize is None:
                        raise MessageError(f"{dec.what}: serialized message in an unsupported encoding")
                    s = dec.decode(self.deserialize(msg))
            else:
                s = dec.decode(msg)
        except PlsError as exc:
            self.core.on_bad_input(arm, str(exc), receipt.t_s)
            raise
        self.core.on_state(arm, s.q, receipt=receipt, stamp_s=s.stamp_s, v=s.v)


_FEEDS: "weakref.WeakKeyDictionary[Any, StateFeed]" = weakref.WeakKeyDictionary()


def deliver_joint_state(core: Any, arm: Any, msg: Any, recv_s: float | None = None) -> None:
    """:meth:`StateFeed.deliver` through one feed per core (its decoders cached)."""
    feed = _FEEDS.get(core)
    if feed is None:
        feed = _FEEDS[core] = StateFeed(core)
    feed.deliver(arm, msg, recv_s)


def goal_request(kind: str, msg: Any, robot: Any) -> GoalRequest:
    """A goal message -> a goal request for ``robot`` (its ``joint_names``, ``base_frame`` and
    ``tf_prefix``): ``kind`` 'joints' (sensor_msgs/JointState, the robot's joints in any order,
    other joints ignored) or 'pose' (geometry_msgs/PoseStamped of the tool, with its frame; the
    core accepts the frames of :class:`pls_planner.replan.goals.GoalFrames`). A message that
    cannot be converted becomes a request carrying the reason (the cycle rejects it and reports
    why)."""
    k = GoalKind(kind)
    frame = str(msg.header.frame_id) if k == GoalKind.POSE else ""
    st = msg.header.stamp
    stamp_ns = max(0, int(st.sec) * 1_000_000_000 + int(st.nanosec))
    try:
        if k == GoalKind.JOINTS:
            return GoalRequest(k, q=joint_goal_to_q(msg, robot.joint_names), stamp_ns=stamp_ns)
        return GoalRequest(k, pose=pose_to_matrix(msg.pose), frame=frame, stamp_ns=stamp_ns)
    except PlsError as exc:
        return GoalRequest(k, frame=frame, error=str(exc), stamp_ns=stamp_ns)

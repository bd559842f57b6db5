"""The goal unit, without ROS: a goal request (a joint configuration, or a tool pose in one of
the goal frames, converted from its message by the node) -> a decision (a validated goal
configuration, or a rejection with its reason) -> the goal the cycle pursues
(:class:`~.state.GoalState`), and the goal's end (reached, given up late, canceled): plain
functions of the cycle's state.

A goal is rejected when a joint is missing, a value is not finite, a joint lies outside its
limits, the pose is in a frame other than those of :class:`GoalFrames`, IK finds no solution, or the goal
collides with the static scene or the robot itself. A goal that only collides with the other arm
at its present state is accepted (the other arm moves), with a note.

The frames a goal pose may be given in (no TF: the transforms are fixed):

- ``base_link`` (with the robot's tf_prefix): the frame the planner works in;
- ``base`` (with the tf_prefix): UR's base frame, the one the teach pendant shows, rotated pi
  about z from ``base_link`` (ur_description's ``base_link-base_fixed_joint``);
- one extra frame (e.g. ``world``) with a fixed transform: the pose of ``base_link`` in that
  frame, as a static transform publisher from that frame to ``base_link`` would state it.

Any other frame, an empty one included, is rejected with a :class:`~pls_planner.errors.FrameError`
naming the accepted frames.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum
from typing import Any, Sequence

import numpy as np

from ..collision import CollisionWorld
from ..config import IkConfig
from ..errors import FrameError, PlsError
from ..ik import solve_ik
from ..robot import Robot, pose_to_se3
from .commands import CycleIO, hold
from .goal_status import ABORTED, CANCELED, EXECUTING, SUCCEEDED
from .report import Level
from .state import CycleState

__all__ = ["GoalKind", "GoalRequest", "GoalDecision", "GoalFrames", "BASE_TO_BASE_LINK", "joint_goal",
           "pose_goal", "validate_goal_q", "apply_goal", "take_goals", "give_up_late_goal", "goal_reached", "cancel"]

# pose of UR's `base` in `base_link`: a rotation by pi about z
BASE_TO_BASE_LINK = np.diag([-1.0, -1.0, 1.0, 1.0])


class GoalFrames:
    """``tf_prefix``: the robot's; ``extra_frame``/``extra_pose``: the name of one more frame
    and the pose [x, y, z, qx, qy, qz, qw] of ``base_link`` in it ('' / empty: none)."""

    def __init__(self, tf_prefix: str = "", extra_frame: str = "", extra_pose: Sequence[float] = ()):
        self.base_link = f"{tf_prefix}base_link"
        self._to_base_link: dict[str, np.ndarray] = {self.base_link: np.eye(4), f"{tf_prefix}base": BASE_TO_BASE_LINK}
        if not tf_prefix:
            self._to_base_link["base_link"] = np.eye(4)
        name = extra_frame.strip().lstrip("/")
        if name:
            if name in self._to_base_link:
                raise FrameError(f"extra goal frame {name!r} is one of the built-in frames {self.accepted}")
            if len(extra_pose) != 7:
                raise FrameError(f"extra goal frame {name!r}: its pose needs 7 values [x, y, z, qx, qy, qz, qw], "
                                 f"got {len(extra_pose)}")
            base_in_extra = pose_to_se3(tuple(float(v) for v in extra_pose)).homogeneous
            self._to_base_link[name] = np.linalg.inv(base_in_extra)

    @property
    def accepted(self) -> list[str]:
        return sorted(self._to_base_link)

    def to_base_link(self, frame_id: str) -> np.ndarray:
        """(4, 4) transform taking poses in ``frame_id`` to ``base_link``."""
        frame = str(frame_id).lstrip("/")
        m = self._to_base_link.get(frame)
        if m is None:
            raise FrameError(f"goal pose is in frame {frame!r}; accepted frames: {self.accepted} "
                             "(no TF lookup is done; node.goal_frame.extra_name adds one fixed frame)")
        return m

    def pose_in_base_link(self, frame_id: str, pose: np.ndarray) -> np.ndarray:
        return self.to_base_link(frame_id) @ pose



class GoalKind(StrEnum):
    """``joints``: a joint configuration (``~/goal_joints``); ``pose``: a tool pose (``~/goal_pose``)."""

    JOINTS = "joints"
    POSE = "pose"


@dataclass(frozen=True)
class GoalRequest:
    """A goal as the node converted it: ``q`` (6,) [rad] for a joints goal, ``pose`` (4, 4) of
    the tool in ``frame`` for a pose goal; ``error``: why its message could not be converted (the
    goal is then rejected with that reason); ``stamp_ns``: its message's header stamp [ns] (0:
    none; the goal is then known by its receive time)."""

    kind: GoalKind
    q: np.ndarray | None = None
    pose: np.ndarray | None = None
    frame: str = ""
    error: str = ""
    stamp_ns: int = 0


@dataclass(frozen=True)
class GoalDecision:
    """``accepted``: the goal ``q`` (6,) [rad] is valid; else ``reason`` says why not. ``note``:
    a remark on an accepted goal (blocked by the other arm for now, IK solution picked)."""

    accepted: bool
    q: np.ndarray | None
    reason: str = ""
    source: str = "joints"
    note: str = ""


def validate_goal_q(robot: Robot, static_world: CollisionWorld, q: Any, source: str = "joints",
                    world: CollisionWorld | None = None) -> GoalDecision:
    """Check a goal configuration: shape, finite, limits, static scene and self collisions;
    ``world`` (with the other arm): a collision there only adds a note."""
    try:
        qq = robot.check_q(q, "goal")
    except PlsError as exc:
        return GoalDecision(False, None, str(exc), source)
    if not static_world.is_valid(qq):
        pairs = static_world.colliding_pairs(qq)
        what = ", ".join(f"{a}-{b}" for a, b in pairs[:3]) or "self collision within padding"
        return GoalDecision(False, None, f"goal is in collision ({what})", source)
    note = ""
    if world is not None and not world.is_valid(qq):
        note = "goal currently blocked by the other arm"
    return GoalDecision(True, qq, "", source, note)


def joint_goal(req: GoalRequest, robot: Robot, static_world: CollisionWorld,
               world: CollisionWorld | None = None) -> GoalDecision:
    """A joints goal request (converted from sensor_msgs/JointState)."""
    if req.error:
        return GoalDecision(False, None, req.error, "joints")
    return validate_goal_q(robot, static_world, req.q, "joints", world)


def pose_goal(req: GoalRequest, robot: Robot, static_world: CollisionWorld, current: np.ndarray | None, ik_cfg: IkConfig,
              tool_frame: str = "tool0", world: CollisionWorld | None = None, seed: int = 0,
              frames: GoalFrames | None = None) -> GoalDecision:
    """A pose goal request of ``tool_frame`` in one of ``frames`` (default: the robot's
    ``base_link`` and ``base``; converted from geometry_msgs/PoseStamped) -> the collision-free
    IK solution nearest ``current``."""
    frames = frames or GoalFrames(robot.tf_prefix)
    try:
        to_base_link = frames.to_base_link(req.frame)
    except PlsError as exc:
        return GoalDecision(False, None, str(exc), "pose")
    if req.error:
        return GoalDecision(False, None, req.error, "pose")
    target = to_base_link @ req.pose
    if current is None:
        return GoalDecision(False, None, "no joint state received yet: a pose goal needs the current state", "pose")
    try:
        res = solve_ik(robot, target, current, ik_cfg, world=static_world, seed=seed, frame=tool_frame)
    except (PlsError, ValueError) as exc:
        return GoalDecision(False, None, f"IK failed: {exc}", "pose")
    if not res.solved:
        return GoalDecision(False, None, f"no valid IK solution ({res.status.value}): {res.reason}", "pose")
    d = validate_goal_q(robot, static_world, res.best, "pose", world)
    if d.accepted:
        return GoalDecision(True, d.q, "", "pose", "; ".join(x for x in (f"IK: {len(res.solutions)} solution(s), nearest taken", d.note) if x))
    return d



# -- the goal unit's steps over the cycle's state ----------------------------------------------------
def apply_goal(st: CycleState, d: GoalDecision, stamp_ns: int = 0, received_s: float | None = None) -> bool:
    """Take a goal decision: an accepted goal preempts the current one (CANCELED), a rejected
    one is recorded (with its message's stamp ``stamp_ns``, else the time it was received,
    ``received_s``, else now). True when the goal changed."""
    seq = st.goal_state.seq + 1
    t_s = st.clock()
    stamp_ns = int(stamp_ns) or int(round((t_s if received_s is None else received_s) * 1e9))
    if d.accepted:
        prev = st.goals.set_active(CANCELED, f"preempted by goal {seq}")
        if prev is not None:
            st.log.info(f"goal {prev.seq} ({prev.hex}) canceled: preempted by goal {seq}")
        st.goals.add(seq, t_s, True, stamp_ns=stamp_ns)
        st.not_following = st.not_following_since = None
        st.allow_direct = True  # a new goal: the next PLS step may plan straight to it
        st.wait_budget_s = 0.0
    else:
        st.goals.add(seq, t_s, False, f"rejected: {d.reason}", stamp_ns=stamp_ns)
    gs = st.goal_state
    gs.seq += 1
    if d.accepted:
        gs.q, gs.source, gs.reached = d.q.copy(), d.source, False
        gs.status = (Level.OK, f"goal {gs.seq} accepted ({d.source})" + (f": {d.note}" if d.note else ""))
        return True
    gs.status = (Level.ERROR, f"goal {gs.seq} rejected: {d.reason}")
    return False


def take_goals(st: CycleState, io: CycleIO, own: tuple[np.ndarray, np.ndarray] | None, now: float) -> bool:
    """Decide the pending goal requests; True when one was accepted (it preempts)."""
    s, out = st.settings, io.out
    preempt = False
    pending = st.inbox.take()
    if len(pending) > 1:  # goals in a burst: only the latest is validated (bounded work per cycle)
        first = st.goal_state.seq + 1
        out.events.append(st.goal_state.supersede(len(pending) - 1))
        st.stats["superseded_goals"] += len(pending) - 1
        for k, (req, t_recv) in enumerate(pending[:-1]):  # each listed, so that its client finds it
            st.goals.add(first + k, t_recv, False, f"superseded by goal {st.goal_state.seq + 1} before validation",
                         stamp_ns=req.stamp_ns, status=CANCELED)
        pending = pending[-1:]
    for req, t_recv in pending:
        if req.kind == GoalKind.JOINTS:
            d = joint_goal(req, st.robot, st.static_world, st.world)
        else:
            d = pose_goal(req, st.robot, st.static_world, own[0] if own else None, st.cfg.ik, st.cfg.robot.tool_frame,
                          st.world, seed=s.seed, frames=st.frames)
        if st.goal_state.same_again(d):  # the current goal re-sent: no preemption, the segment goes on
            out.events.append(st.goal_state.status[1])
            continue
        apply_goal(st, d, req.stamp_ns, t_recv)
        status = st.goal_state.status[1]
        out.events.append(status)
        if d.accepted:  # separate call sites: rclpy loggers keep one severity per site
            st.log.info(status)
        else:
            st.log.warning(status)
            st.stats["rejected_goals"] += 1
            io.notes.append((Level.ERROR, status))
            if s.on_rejected_goal == "hold" and st.goal is not None:
                st.goal_state.drop()  # hold: the previous goal is dropped too
                st.goals.set_active(CANCELED, f"dropped: goal {st.goal_state.seq} was rejected "
                                              "(node.on_rejected_goal: hold)")
                if own is not None and st.running(now):
                    hold(st, io, own[0], "goal rejected (node.on_rejected_goal: hold)")
        preempt |= d.accepted
    return preempt


def give_up_late_goal(st: CycleState, io: CycleIO, own: tuple[np.ndarray, np.ndarray] | None, now: float) -> None:
    """A goal not reached ``goal_timeout_s`` after it was accepted is given up: ABORTED, the
    arm held, the goal dropped."""
    s = st.settings
    rec = st.goals.active()
    if s.goal_timeout_s <= 0 or rec is None or st.goal is None or now - rec.accepted_s <= s.goal_timeout_s:
        return
    why = f"goal {rec.seq} given up: not reached in {s.goal_timeout_s:.1f} s (node.goal_timeout_s)"
    st.goals.set_active(ABORTED, why)
    st.log.error(why)
    st.goal_state.drop()
    st.not_following = None
    st.goal_state.status = (Level.ERROR, why)
    io.notes.append((Level.ERROR, why))
    if own is not None:
        hold(st, io, own[0], why)


def goal_reached(st: CycleState, io: CycleIO) -> None:
    """The arm rests at the goal: SUCCEEDED (once), no segment runs."""
    if not st.goal_state.reached:
        io.out.events.append("goal reached")
        st.log.info("goal reached")
        st.goals.set_active(EXECUTING)  # (a goal reached without moving passes through it)
        st.goals.set_active(SUCCEEDED, "goal reached")
    st.goal_state.reached = True
    st.segment = None
    io.out.level, io.out.message = Level.OK, "goal reached"


def cancel(st: CycleState, io: CycleIO) -> tuple[bool, str]:
    """Cancel the goal: hold the arm at its measured state, drop the goal, its status CANCELED.
    Returns (whether a goal was active, what was done)."""
    latest = st.own.latest()
    held = ""
    if latest is not None:
        hold(st, io, latest[1], "goal canceled")
        held = ", arm held"
    rec = st.goals.set_active(CANCELED, "canceled on request")
    st.goal_state.drop()
    st.not_following = None
    if rec is None:
        return False, "no active goal" + held
    st.goal_state.status = (Level.OK, f"goal {rec.seq} canceled")
    st.log.info(f"goal {rec.seq} ({rec.hex}) canceled on request{held}")
    return True, f"goal {rec.seq} ({rec.hex}) canceled{held}"

"""How commands leave the cycle: one way, through the cycle's ``send``, as they are issued; and
the publish gate, the last checks before a segment goes to the controller.

:class:`CycleIO` is what one cycle writes: its report (:class:`~.report.CycleOutput`), its
``send`` and the notes its diagnostic must carry. :func:`hold` stops the arm; :func:`publish`
passes a planned segment through the gate and makes it the running one. A segment is published
only when it is finite, within the joint and velocity limits, and starts at the arm's present
measured state, and that state is fresh and good (:func:`unsafe_reason`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from ..trajectory import Trajectory
from .goal_status import EXECUTING
from .inputs import Arm
from .motion_check import hold_trajectory
from .report import CycleOutput, Level, markers
from .prediction import ArmStateEstimator
from .segments import ActiveSegment, Command, CommandKind, Segment, SegmentKind
from .state import CycleState

__all__ = ["CycleIO", "Send", "emit", "hold", "publish", "unsafe_reason", "start_deviation", "StartState", "start_state"]

Send = Callable[[Command], None]


@dataclass
class CycleIO:
    """One cycle's output: ``out`` its report, ``send`` gets each command as it is issued,
    ``notes`` are (level, text) the cycle's diagnostic must carry whatever its own message."""

    out: CycleOutput = field(default_factory=CycleOutput)
    send: Send | None = None
    notes: list[tuple[Level, str]] = field(default_factory=list)


def emit(st: CycleState, io: CycleIO, cmd: Command) -> bool:
    """Send ``cmd``; a segment planned before a jump of the clock is not (False)."""
    if cmd.kind == CommandKind.TRAJECTORY and st.jumps.stale:
        st.stats["dropped_across_jump"] += 1
        return False
    io.out.commands.append(cmd)
    if io.send is not None:
        io.send(cmd)  # published now, not at the end of the cycle
    return True


def hold(st: CycleState, io: CycleIO, q: np.ndarray, reason: str) -> None:
    """Hold the arm at its freshest measured state (``q`` when there is none)."""
    st.pull_states()
    latest = st.own.latest()  # the freshest state, not the cycle's snapshot
    if latest is not None:
        q = latest[1]
    emit(st, io, Command(CommandKind.HOLD, q.copy(), None, reason))
    st.segment = ActiveSegment(hold_trajectory(q), st.clock(), q.copy(), SegmentKind.HOLD)
    st.stats["holds"] += 1
    io.out.events.append(f"hold: {reason}")


def publish(st: CycleState, io: CycleIO, q_start: np.ndarray, p: Segment, hold_if_refused: bool = True) -> bool:
    """The publish gate, then ``p`` is sent and becomes the running segment (True). A segment
    the gate refuses is not sent; the arm is held (``hold_if_refused``) or goes on as it moves."""
    out, s, now = io.out, st.settings, st.clock()
    if st.jumps.stale:  # planned on a timeline the clock has left
        st.stats["dropped_across_jump"] += 1
        out.events.append(f"{p.kind} segment dropped: planned before the clock jumped")
        return False
    why = unsafe_reason(p.traj, q_start, lower=st.robot.lower, upper=st.robot.upper,
                        velocity_limits=st.robot.velocity_limits, own=st.own, now_s=now,
                        state_timeout_s=s.joint_state_timeout_s, start_tolerance_rad=s.start_tolerance_rad,
                        bad_input_recent=st.recent_fault(Arm.OWN, now) is not None)
    if why:  # never published: hold where the arm is (or let it go on), plan again next cycle
        st.stats["unsafe_segments"] += 1
        st.log.warning(f"{p.kind} segment not published: {why}")
        out.warn(f"{p.kind} segment not published: {why}")
        latest = st.own.latest()
        if latest is not None and hold_if_refused:
            hold(st, io, latest[1], why)
        return False
    cmd = Command(CommandKind.TRAJECTORY, q_start.copy(), p.traj)
    out.commands.append(cmd)
    if io.send is not None:
        io.send(cmd)  # published now, not at the end of the cycle
    st.segment = ActiveSegment(p.traj, st.clock(), np.asarray(p.target, dtype=float).copy(), p.kind, p.path)
    st.wait_budget_s = 0.0
    st.following.start()
    st.goals.set_active(EXECUTING)
    st.stats["segments"] += 1
    at_rest = float(np.max(np.abs(p.traj.velocities[0]))) < 1e-6
    if at_rest and p.kind not in (SegmentKind.RETREAT, SegmentKind.ESCAPE) and (
            not st.rest_states or np.max(np.abs(st.rest_states[-1] - q_start)) > 1e-3):
        st.rest_states.append(q_start.copy())
    out.markers = markers(st.robot, st.cfg.robot.tool_frame, p.step, p.traj, st.goal)
    out.level = Level.WARN if out.level == Level.WARN else Level.OK
    out.add_message(f"new {p.kind} segment: {p.traj.duration_s:.2f} s, planned in {p.plan.time_s * 1e3:.1f} ms")
    out.values.update({"segment_duration_s": p.traj.duration_s, "segment_check_states": p.check.states,
                       "target_kind": p.kind})
    return True


# -- the gate -------------------------------------------------------------------------------------
def start_deviation(own: ArmStateEstimator, q: np.ndarray, now_s: float, moving: bool = False) -> float:
    """How far [rad] the arm is from ``q``: the latest measured state, and that state moved on
    at its measured velocity since (a state up to joint_state_timeout_s old may lag an arm
    still moving, e.g. into a hold); the larger of the two. ``moving``: ``q`` is where a moving
    arm is now (a segment planned ahead): the moved-on state only."""
    latest = own.latest()
    if latest is None:
        return math.inf
    q_est = latest[1] + own.velocity() * max(0.0, now_s - own.last_receipt_s)
    if moving:
        return float(np.max(np.abs(q_est - q)))
    return max(float(np.max(np.abs(latest[1] - q))), float(np.max(np.abs(q_est - q))))


def unsafe_reason(traj: Trajectory, q_start: np.ndarray, *, lower: np.ndarray, upper: np.ndarray,
                  velocity_limits: np.ndarray, own: ArmStateEstimator, now_s: float, state_timeout_s: float,
                  bad_input_recent: bool, start_tolerance_rad: float) -> str:
    """Why ``traj`` must not be published now ('' when it may): non-finite values, outside the
    joint limits ``lower``/``upper`` (6,) [rad] or the velocity limits (6,) [rad/s], not
    starting at ``q_start`` and the present measured state (within ``start_tolerance_rad``), or
    that state older than ``state_timeout_s`` or a bad state recent (``bad_input_recent``)."""
    pos, vel = np.asarray(traj.positions, dtype=float), np.asarray(traj.velocities, dtype=float)
    if not (np.all(np.isfinite(pos)) and np.all(np.isfinite(vel)) and np.all(np.isfinite(traj.times_s))):
        return "segment holds non-finite values"
    if np.any(pos < lower - 1e-9) or np.any(pos > upper + 1e-9):
        return "segment leaves the joint limits"
    if np.any(np.abs(vel) > velocity_limits * (1 + 1e-6)):
        return "segment exceeds the velocity limits"
    latest = own.latest()
    if latest is None or now_s - own.last_receipt_s > state_timeout_s:
        return "joint states went stale while planning"
    if bad_input_recent:
        return "bad joint states arrived while planning"
    dev = start_deviation(own, pos[0], now_s, moving=bool(np.any(np.abs(vel[0]) > 1e-6)))
    if dev > start_tolerance_rad or float(np.max(np.abs(pos[0] - q_start))) > 1e-9:
        return f"segment does not start at the measured state ({dev:.3f} rad off)"
    return ""


@dataclass(frozen=True)
class StartState:
    """Where a segment after a hold starts: ``q`` (None: not yet); ``deviation_rad`` from the
    hold; ``hold_why``: the arm did not settle in time, hold it at its measured state."""

    q: np.ndarray | None
    deviation_rad: float
    hold_why: str = ""


def start_state(own: ArmStateEstimator, q_hold: np.ndarray, held_since_s: float, now_s: float,
                tolerance_rad: float, settle_timeout_s: float) -> StartState:
    """A segment after a hold starts at rest at the hold ``q_hold`` once the arm is within
    ``tolerance_rad`` of it. Before that a segment from the hold would be refused (it must start
    at the measured state), and a new hold would only move the target: wait, unless the arm has
    not got there ``settle_timeout_s`` after the hold (held since ``held_since_s``)."""
    dev = start_deviation(own, q_hold, now_s)
    if dev <= tolerance_rad:
        return StartState(q_hold, dev)
    held_s = now_s - held_since_s
    if held_s > settle_timeout_s:
        return StartState(None, dev, f"the arm did not settle into the hold in {held_s:.2f} s ({dev:.3f} rad off): "
                                     "holding at the measured state")
    return StartState(None, dev)

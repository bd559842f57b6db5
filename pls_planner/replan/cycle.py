"""The replanning cycle of the node, without ROS (paper IV-B, two-arm experiment).

:class:`PlannerCore` is the cycle's front: the node (and the simulations) give it inputs
converted from messages (:mod:`pls_msgs_py.to_core`) and call :meth:`PlannerCore.cycle` on its
timer; the cycle sends its commands (a hold, a new segment) through the ``send`` argument as it
issues them and returns what to report (:mod:`.report`). Its state is one object,
:class:`~.state.CycleState` (``core.state``); the cycle's steps are plain functions of it:
:mod:`.cycle_steps` (the order below), :mod:`.goals` (request -> decision -> goal state),
:mod:`.segment_plan` (start, target, prediction, budget -> a checked segment or a failure) and
:mod:`.commands` (how commands leave).

One cycle:

1. take the pending goals (a new goal preempts the old one; a rejected goal is reported and the
   old goal kept);
2. without fresh states of both arms: hold if a segment runs, plan nothing (:mod:`.inputs`);
3. re-check the running segment from now to its end against the other arm's latest state and
   its extrapolation (:mod:`.motion_check`); on a predicted collision hold and replan;
4. when no segment runs (finished, held, new goal): stop if the goal is reached, else plan one
   step from the state the arm rests at -- one PLS step (a subgoal, or the goal when its t95
   fits) or, in fallback mode, range-shaped RRTConnect straight to the goal -- time-parameterize
   it, check it over time the same way, and publish it through the gate (:mod:`.commands`); up to
   ``max_plan_attempts`` tries, which share ``plan_budget_s`` of RRTConnect time
   (:mod:`.segment_plan`); when none is clear, retreat or escape (:mod:`.recovery`).

Segments start and end at rest; the arm is held before a preempting plan, so every plan starts
from rest at the current state.
"""

from __future__ import annotations

import logging
import time
from typing import Any, Callable, Sequence

import numpy as np

from ..config import PlsConfig
from ..errors import PlsError
from ..robot import Robot
from ..scene import AttachedObject
from ..scene import Obstacle
from .commands import CycleIO, Send, hold
from .following import FollowingMonitor
from .goals import GoalDecision, GoalFrames, GoalRequest, apply_goal, cancel, validate_goal_q
from .inputs import Arm, InputFault
from .cycle_steps import abort_goal, run_cycle
from .report import CycleOutput, Level, MarkerData, cycle_values, worse
from .segments import ActiveSegment, Command, CommandKind, SegmentKind
from .settings import NodeSettings
from .state import CycleState, make_planner
from .timeline import Receipt, TimeJump, Timeline

__all__ = ["PlannerCore", "CycleOutput", "Command", "CommandKind", "ActiveSegment", "SegmentKind", "MarkerData",
           "InputFault", "Arm", "Level", "OK", "WARN", "ERROR", "STALE", "worse"]

OK, WARN, ERROR, STALE = Level.OK, Level.WARN, Level.ERROR, Level.STALE
log = logging.getLogger(__name__)


class PlannerCore:
    """See the module docstring. ``model``: a loaded SubgoalModel (or anything with its
    encode/sample/t95), None for RRTConnect fallback; ``clock``: seconds on the clock of the
    state messages' receipt times (the node's clock)."""

    def __init__(self, robot: Robot, cfg: PlsConfig, settings: NodeSettings, obstacles: tuple[Obstacle, ...] = (),
                 model: Any = None, clock: Callable[[], float] = time.monotonic, logger: Any = None):
        self.state = CycleState.build(robot, cfg, settings, obstacles, model, clock, logger or log,
                                      GoalFrames(robot.tf_prefix, settings.goal_frame_extra_name,
                                                 settings.goal_frame_extra_pose))

    # -- the state, read ---------------------------------------------------------------------------
    robot = property(lambda self: self.state.robot)
    cfg = property(lambda self: self.state.cfg)
    settings = property(lambda self: self.state.settings)
    clock = property(lambda self: self.state.clock)
    log = property(lambda self: self.state.log)
    model = property(lambda self: self.state.model)
    pls = property(lambda self: self.state.pls)
    worlds = property(lambda self: self.state.worlds)
    world = property(lambda self: self.state.world, doc="The collision world of this cycle.")
    static_world = property(lambda self: self.state.static_world)
    own = property(lambda self: self.state.own)
    other = property(lambda self: self.state.other)
    goals = property(lambda self: self.state.goals, doc="Every goal's outcome (its sink: the node publishes them).")
    scaling = property(lambda self: self.state.scaling)
    rest_states = property(lambda self: self.state.rest_states)
    stats = property(lambda self: self.state.stats)
    goal = property(lambda self: self.state.goal)
    goal_reached = property(lambda self: self.state.goal_state.reached)
    goal_seq = property(lambda self: self.state.goal_state.seq, doc="How many goals arrived (accepted or not).")
    goal_status = property(lambda self: self.state.goal_state.status)

    @property
    def segment(self) -> ActiveSegment | None:
        """The segment the controller executes (None: none)."""
        return self.state.segment

    @segment.setter
    def segment(self, seg: ActiveSegment | None) -> None:
        self.state.segment = seg

    def reconfigure(self, cfg: PlsConfig, settings: NodeSettings, model: Any = None) -> None:
        """Apply changed parameters between cycles (the robot, obstacles and other arm's base stay);
        the goal, the state estimates and the running segment are kept."""
        st = self.state
        st.worlds.reconfigure(cfg.collision, settings.other_arm_stale_padding_m)
        st.cfg = cfg
        st.settings = settings
        st.other.window_s = settings.other_arm_velocity_window_s
        st.following = FollowingMonitor(settings.following_tolerance_rad, settings.following_timeout_s,
                                        settings.following_lag_s)
        if model is not None:
            st.model = model
        st.pls = make_planner(st.robot, cfg, settings, st.model)

    def set_attached_objects(self, objects: Sequence[AttachedObject]) -> None:
        """Replace the objects attached to the arm (tools, payloads; between cycles): the robot's
        capsules and every collision world follow at once, the next cycle checks and plans with
        them. Raises ConfigError (unknown link, duplicate name); nothing changes then."""
        self.robot.set_attached(objects)
        self.state.worlds.robot_changed()
        self.state.recheck_segment = True  # the running segment against the static scene too, next cycle

    # -- inputs (any thread), converted from messages by the node ----------------------------------
    def input_joints(self, arm: Arm) -> tuple[tuple[str, ...], str, str]:
        """The joint names, tf_prefix and description of ``arm``'s joint states."""
        if Arm(arm) == Arm.OWN:
            return self.robot.joint_names, self.robot.tf_prefix, "joint_states"
        return _ur_names(self.robot), self.settings.other_arm_tf_prefix, "other arm joint_states"

    def input_prefix(self, arm: Arm) -> str:
        """The tf_prefix of ``arm``'s joint names (cheap: checked per message)."""
        return self.robot.tf_prefix if arm == Arm.OWN else self.settings.other_arm_tf_prefix

    def state_window_s(self, arm: Arm) -> float:
        """How far back [s] from its latest state the arm's estimate uses states (its velocity
        window): older ones, taken in a batch, need not be decoded."""
        return (self.own if arm == Arm.OWN else self.other).window_s

    @property
    def timeline(self) -> Timeline:
        """The node clock's timeline (its jumps and epochs)."""
        return self.state.jumps.timeline

    def receipt(self, recv_s: float | None = None) -> Receipt:
        """A message arrives: the clock's epoch, then the receipt time ``recv_s`` (None: now)."""
        epoch = self.state.jumps.timeline.epoch
        return Receipt(epoch, self.clock() if recv_s is None else recv_s)

    def on_state(self, arm: Arm, q: np.ndarray, *, receipt: Receipt | None = None, recv_s: float | None = None,
                 stamp_s: float = 0.0, v: np.ndarray | None = None) -> None:
        """A joint state of ``arm``: ``q`` (6,) [rad], ``v`` (6,) [rad/s] or None, stamped
        ``stamp_s``, received at ``receipt`` (or at ``recv_s``, node clock; None: now). A state
        received across a jump of the clock is dropped; fresh ones come next."""
        r = receipt or self.receipt(recv_s)
        st = self.state
        st.jumps.update(st.own if Arm(arm) == Arm.OWN else st.other, r, q, stamp_s, v)

    def on_time_jump(self, after_s: float, delta_s: float) -> TimeJump | None:
        """The clock jumped by ``delta_s`` to ``after_s`` (its jump callback, any thread): the
        time-based state is reset at once; the next cycle holds and reports it. None when the
        jump was seen already."""
        return self.state.jumps.report(after_s, delta_s)

    def on_bad_input(self, arm: Arm, reason: str, recv_s: float | None = None) -> InputFault:
        """A refused joint state of ``arm``: recorded as its input fault, reported by the cycle."""
        t = self.clock() if recv_s is None else recv_s
        s = self.settings
        topic = s.joint_states_topic if Arm(arm) == Arm.OWN else s.other_arm_joint_states_topic
        self.stats["bad_inputs"] += 1
        return self.state.faults.record(arm, topic, reason, t)

    def recent_fault(self, arm: Arm, now: float | None = None) -> InputFault | None:
        """The arm's latest bad input when it is at most ``input_fault_hold_s`` old, else None."""
        return self.state.recent_fault(arm, now)

    def submit_goal(self, req: GoalRequest) -> None:
        """A goal request, handled at the next cycle, where it preempts the current goal."""
        if not isinstance(req, GoalRequest):
            raise TypeError(f"a goal must be a GoalRequest, got {type(req).__name__}")
        self.state.inbox.put(req, self.clock())

    def set_goal_q(self, q: np.ndarray) -> GoalDecision:
        """Set a goal configuration directly (validated like a message goal)."""
        d = validate_goal_q(self.robot, self.static_world, q, "joints", self.world)
        apply_goal(self.state, d)
        return d

    def cancel(self, send: Send | None = None) -> tuple[bool, str]:
        """Cancel the goal (``~/cancel``): hold the arm at its measured state (the hold goes out
        through ``send``), drop the goal, its status CANCELED. Returns (whether a goal was
        active, what was done)."""
        return cancel(self.state, CycleIO(CycleOutput(), send))

    def program_stopped(self, why: str) -> bool:
        """The robot program stopped (ur_robot_driver's robot_program_running false): the pursued
        goal is ABORTED at once and nothing more is sent until a new goal. True when a goal was
        aborted."""
        st = self.state
        if st.goal is None:
            return False
        abort_goal(st, CycleIO(), why)
        return True

    def on_speed_scaling(self, value: float, recv_s: float | None = None) -> None:
        """The controller's speed scaling (``node.speed_scaling.unit``: percent or fraction);
        raises ValueError on a value that is not finite or negative."""
        f = float(value)
        if self.settings.speed_scaling_unit == "percent":
            f /= 100.0
        self.state.scaling.update(self.clock() if recv_s is None else recv_s, f)

    def progress(self, seg: ActiveSegment, now: float) -> float:
        """How far [s of segment time] the controller has got along ``seg`` at ``now``."""
        return self.state.progress(seg, now)

    def remaining_s(self, seg: ActiveSegment, now: float) -> float:
        """Wall time [s] until ``seg`` ends at the present speed scaling (inf while paused)."""
        return self.state.remaining_s(seg, now)

    def own_state(self) -> tuple[np.ndarray, np.ndarray] | None:
        return self.state.own_state()

    def other_prediction(self, stationary: bool = False):
        return self.state.other_prediction(stationary)

    # -- the cycle ------------------------------------------------------------------------------------
    def cycle(self, send: Send | None = None) -> CycleOutput:
        """One cycle (see the module docstring, :func:`~.cycle_steps.run_cycle`). ``send``: called
        with each command as it is issued (the node publishes it at once); the output lists them
        too, for the report."""
        t_cycle = time.perf_counter()
        st = self.state
        io = CycleIO(CycleOutput(), send)
        out = io.out
        st.stats["cycles"] += 1
        st.worlds.inflating = False
        try:
            run_cycle(st, io)
        except PlsError as exc:  # a broken contract inside planning: report, hold, keep running
            st.log.error(f"cycle failed: {exc}")
            out.level, out.message = ERROR, f"cycle failed: {exc}"
            own = st.own_state()
            if own is not None and st.segment is not None and not st.segment.is_hold:
                hold(st, io, own[0], f"cycle failed: {exc}")
        finally:
            st.worlds.inflating = False
        for level, text in reversed(io.notes):  # what must not be hidden by the cycle's own message
            if text not in out.message:
                out.message = f"{text}; {out.message}" if out.message else text
            out.level = worse(out.level, level)
        out.cycle_s = time.perf_counter() - t_cycle
        faults = {a: f for a in Arm if (f := self.recent_fault(a)) is not None}
        out.values.update(cycle_values(st.stats, faults, st.goal_state, st.mode))
        return out


def _ur_names(robot: Robot) -> tuple[str, ...]:
    """The robot's joint names without its tf_prefix (the other arm gets its own prefix)."""
    p = robot.tf_prefix
    return tuple(n[len(p):] if p and n.startswith(p) else n for n in robot.joint_names)

"""The node's cycle in closed loop without ROS: :class:`PlannerCore` + :class:`TrajectoryFollower`
(our arm) + :class:`OtherArmScript` (the other arm), on one thread, and the offline evaluation
shared with the demo and the bag tests (collisions and clearance over recorded motion; segments
checked densely in time against the recorded other arm).

Two clocks:

- :func:`run_closed_loop`: real time (``time.monotonic``), sleeping between cycles, as the node
  runs;
- :func:`run_closed_loop_simulated`: a :class:`SimClock` that jumps over the idle time between
  cycles but runs at the wall-clock rate (``perf_counter``) while the core computes. The world
  (our arm following its commands, the other arm following its script) advances by the cycle
  period between cycles; a command issued during a cycle takes effect at the simulated time it
  was issued, so planning time is spent while both arms move, as on the robot; a cycle longer
  than the period delays the next one by its overrun. Slow cycles are penalized as in real time,
  only the waiting is skipped: 100 runs fit in minutes (``pls bench two-arm``).
"""

from __future__ import annotations

import math
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from pls_msgs_py import as_factory, deliver_joint_state, joint_state

from ..collision import CollisionWorld
from ..config import CollisionConfig, PlsConfig
from ..robot import Robot
from ..scene import Obstacle, OtherArm, Scene
from ..trajectory import Trajectory
from ..replan.cycle import PlannerCore
from ..replan.inputs import Arm
from .follower import TrajectoryFollower
from .scenario import OTHER_BASE_POSE, OTHER_JOINTS, OtherArmScript

__all__ = ["ClosedLoopLog", "run_closed_loop", "run_closed_loop_simulated", "SimClock", "interpolate_states",
           "collisions_over_time", "check_segments_against"]


@dataclass
class ClosedLoopLog:
    times: list[float] = field(default_factory=list)
    own_q: list[np.ndarray] = field(default_factory=list)
    other_q: list[np.ndarray] = field(default_factory=list)
    segments: list[tuple[float, Trajectory]] = field(default_factory=list)  # (start time, trajectory)
    holds: list[float] = field(default_factory=list)
    cycle_s: list[float] = field(default_factory=list)
    cycle_planned: list[bool] = field(default_factory=list)  # the cycle ran the planner
    messages: list[str] = field(default_factory=list)
    reached_s: float = math.nan



def _apply_command(follower: TrajectoryFollower, names: Sequence[str], core: PlannerCore, log: ClosedLoopLog,
                   cmd: Any, t_cmd: float, t0: float) -> None:
    """Hand a core's command to the follower at ``t_cmd`` (as the controller would) and log it."""
    if cmd.kind == "hold":
        follower.set_trajectory(t_cmd, names, [core.settings.hold_time_s or 1e-3], cmd.q[None], np.zeros((1, 6)))
        log.holds.append(t_cmd - t0)
    else:
        tr = cmd.trajectory
        follower.set_trajectory(t_cmd, names, tr.times_s, tr.positions, tr.velocities)
        log.segments.append((t_cmd - t0, tr))

def _feed_states(core: PlannerCore, follower: TrajectoryFollower, script: OtherArmScript | None, t0: float,
                 t_fed: float, until_s: float, dt_state: float) -> float:
    """Deliver both arms' states every ``dt_state`` after ``t_fed`` up to ``until_s`` [s], as the
    driver and the other arm publish them; returns the time of the last state delivered."""
    f = as_factory(None)
    names = core.robot.joint_names
    t = t_fed + dt_state
    while t <= until_s:
        q, v = follower.state(t)
        deliver_joint_state(core, Arm.OWN, joint_state(f, names, q, v, stamp_s=t), t)
        if script is not None:
            qo, vo = script.at(t - t0)
            deliver_joint_state(core, Arm.OTHER, joint_state(f, OTHER_JOINTS, qo, vo, stamp_s=t), t)
        t_fed = t
        t += dt_state
    return t_fed


def run_closed_loop(core: PlannerCore, start: np.ndarray, goal: np.ndarray, script: OtherArmScript | None,
                    duration_s: float, goal_at_s: float = 0.0, state_rate_hz: float = 125.0,
                    stop_when_reached: bool = True, command_delay_s: float = 0.0) -> ClosedLoopLog:
    """Run ``core`` against a simulated arm starting at ``start`` and the other arm following
    ``script`` (times relative to the run's start), in real time; the goal is given at
    ``goal_at_s``; commands reach the simulated controller ``command_delay_s`` after they are
    issued (latency). The core's clock must be ``time.monotonic``."""
    names = core.robot.joint_names
    follower = TrajectoryFollower(names, start)
    t0 = core.clock()
    log = ClosedLoopLog()
    dt_state = 1.0 / state_rate_hz
    t_fed = t0 - 0.2
    goal_given = False
    next_cycle = t0

    queue: list[tuple[float, Any]] = []

    def execute(cmd) -> None:  # the controller receives each command command_delay_s after it is issued
        queue.append((core.clock() + command_delay_s, cmd))
        if command_delay_s <= 0:
            deliver()

    def deliver() -> None:
        while queue and queue[0][0] <= core.clock():
            _t, cmd = queue.pop(0)
            apply(cmd)

    def apply(cmd) -> None:
        _apply_command(follower, names, core, log, cmd, core.clock(), t0)

    while True:
        deliver()
        now = core.clock()
        if now - t0 > duration_s:
            break
        # states up to now at the state rate
        t_fed = _feed_states(core, follower, script, t0, t_fed, now, dt_state)
        if not goal_given and now - t0 >= goal_at_s:
            core.set_goal_q(goal)
            goal_given = True
        if now >= next_cycle:
            out = core.cycle(execute)
            log.cycle_s.append(out.cycle_s)
            log.cycle_planned.append(not math.isnan(out.planning_time_s))
            if out.message and (not log.messages or log.messages[-1] != out.message):
                log.messages.append(f"{now - t0:6.2f} {out.message}")
            next_cycle += core.settings.cycle_period_s
            if next_cycle < core.clock():
                next_cycle = core.clock()
        tnow = core.clock()
        q, _ = follower.state(tnow)
        log.times.append(tnow - t0)
        log.own_q.append(q)
        log.other_q.append(script.at(tnow - t0)[0] if script is not None else np.zeros(6))
        if core.goal_reached and math.isnan(log.reached_s):
            log.reached_s = tnow - t0
            if stop_when_reached:
                break
        time.sleep(max(0.0, min(dt_state, next_cycle - core.clock())))
    return log


class SimClock:
    """Simulated seconds: stands still unless :meth:`running` (then it advances with
    ``time.perf_counter``); :meth:`advance_to` jumps forward. Use the instance as the core's
    ``clock``."""

    def __init__(self, t0_s: float = 0.0):
        self.t_s = float(t0_s)
        self._since: float | None = None

    def __call__(self) -> float:
        if self._since is None:
            return self.t_s
        return self.t_s + (time.perf_counter() - self._since)

    def advance_to(self, t_s: float) -> None:
        if self._since is not None:
            raise RuntimeError("SimClock.advance_to while running")
        self.t_s = max(self.t_s, float(t_s))

    @contextmanager
    def running(self):
        """Inside: time passes at the wall-clock rate (the core's compute time)."""
        self._since = time.perf_counter()
        try:
            yield self
        finally:
            self.t_s += time.perf_counter() - self._since
            self._since = None


def run_closed_loop_simulated(core: PlannerCore, start: np.ndarray, goal: np.ndarray, script: OtherArmScript | None,
                              duration_s: float, goal_at_s: float = 0.0, state_rate_hz: float = 125.0,
                              record_rate_hz: float = 250.0, stop_when_reached: bool = True,
                              settle_s: float = 0.0) -> ClosedLoopLog:
    """Like :func:`run_closed_loop` on a simulated clock (see the module docstring): ``core.clock``
    must be a :class:`SimClock`. Both arms' states are recorded every 1 / ``record_rate_hz``
    seconds of simulated time (``log.times`` from the run's start); after the goal is reached the
    run goes on for ``settle_s`` (recording, still cycling) before it stops."""
    clock = core.clock
    if not isinstance(clock, SimClock):
        raise TypeError("run_closed_loop_simulated: core.clock must be a SimClock")
    names = core.robot.joint_names
    follower = TrajectoryFollower(names, start)
    t0 = clock()
    log = ClosedLoopLog()
    dt_state = 1.0 / state_rate_hz
    dt_rec = 1.0 / record_rate_hz
    t_fed = t0 - 0.2
    t_rec = t0 - dt_rec
    goal_given = False
    next_cycle = t0
    stop_at = math.inf

    def record(until_s: float) -> None:  # the motion up to ``until_s``, every dt_rec
        nonlocal t_rec
        t = t_rec + dt_rec
        while t <= until_s + 1e-12:
            log.times.append(t - t0)
            log.own_q.append(follower.state(t)[0])
            log.other_q.append(script.at(t - t0)[0] if script is not None else np.zeros(6))
            t_rec = t
            t += dt_rec

    def apply(cmd) -> None:
        t_cmd = clock()
        record(t_cmd)  # the motion until the command, before it replaces the trajectory
        _apply_command(follower, names, core, log, cmd, t_cmd, t0)

    while True:
        now = clock()
        # the world up to now: recorded motion, and states at the state rate
        record(now)
        t_fed = _feed_states(core, follower, script, t0, t_fed, now + 1e-12, dt_state)
        if now - t0 > duration_s or now >= stop_at:
            break
        if not goal_given and now - t0 >= goal_at_s:
            core.set_goal_q(goal)
            goal_given = True
        if now >= next_cycle:
            with clock.running():
                out = core.cycle(apply)
            log.cycle_s.append(out.cycle_s)
            log.cycle_planned.append(not math.isnan(out.planning_time_s))
            if out.message and (not log.messages or log.messages[-1].split(" ", 1)[-1].strip() != out.message):
                log.messages.append(f"{now - t0:6.2f} {out.message}")
            next_cycle += core.settings.cycle_period_s
            if next_cycle < clock():
                next_cycle = clock()  # an overrun: the next cycle starts at once
            if core.goal_reached and math.isnan(log.reached_s):
                log.reached_s = clock() - t0
                if stop_when_reached:
                    stop_at = clock() + settle_s
        clock.advance_to(min(next_cycle, stop_at))
    return log


def interpolate_states(times: np.ndarray, qs: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Linear interpolation of recorded states (T,), (T, n) at times ``t`` (clamped)."""
    times = np.asarray(times, dtype=float)
    qs = np.asarray(qs, dtype=float)
    return np.stack([np.interp(t, times, qs[:, j]) for j in range(qs.shape[1])], axis=-1)


def collisions_over_time(robot: Robot, obstacles: Sequence[Obstacle], times: np.ndarray, own_q: np.ndarray,
                         other_q: np.ndarray | None, other_base: Sequence[float] = OTHER_BASE_POSE,
                         padding_m: float = 0.0, clearance_every: int = 1) -> dict[str, Any]:
    """Collisions (no padding by default) and the smallest clearance of our arm against the
    obstacles and the other arm at each recorded time. ``own_q``, ``other_q``: (T, 6) at
    ``times`` (T,). Returns {'collisions': colliding samples, 'collision_times_s': [...] (first
    10), 'min_clearance_m', 'min_clearance_other_m'}."""
    arms = (OtherArm(tuple(other_base), tuple(other_q[0])),) if other_q is not None else ()
    judge = CollisionConfig(padding_m=padding_m, backend="coal")  # contacts are judged by the reference checker
    world = CollisionWorld(robot, Scene(tuple(obstacles), arms), judge)
    other_only = CollisionWorld(robot, Scene((), arms), judge) if arms else None
    hits = []
    clear = math.inf
    clear_other = math.inf
    for k, (t, q) in enumerate(zip(times, own_q)):
        if arms:
            world.set_other_arm_q(0, other_q[k])
            other_only.set_other_arm_q(0, other_q[k])
        if world.collides(q):
            hits.append(float(t))
        if k % clearance_every == 0:
            clear = min(clear, world.clearance(q))
            if other_only is not None:
                clear_other = min(clear_other, other_only.clearance(q))
    return {"collisions": len(hits), "collision_times_s": hits[:10], "min_clearance_m": float(clear),
            "min_clearance_other_m": float(clear_other)}


def check_segments_against(robot: Robot, cfg: PlsConfig, obstacles: Sequence[Obstacle],
                           segments: Sequence[tuple[float, np.ndarray, np.ndarray]], other_times: np.ndarray,
                           other_q: np.ndarray, other_base: Sequence[float] = OTHER_BASE_POSE,
                           dt_s: float = 0.01, padding_m: float | None = None) -> list[dict[str, Any]]:
    """Check each published segment (start time, times (P,), positions (P, 6)) densely in time
    (``dt_s``) against the recorded motion of the other arm (linear interpolation of
    ``other_q`` at ``other_times``), until the next segment replaces it. Returns one record per
    segment: {'start_s', 'end_s', 'collision_free', 'first_hit_s', 'states'}."""
    pad = cfg.collision.padding_m if padding_m is None else padding_m
    world = CollisionWorld(robot, Scene(tuple(obstacles), (OtherArm(tuple(other_base), tuple(other_q[0])),)),
                           CollisionConfig(padding_m=pad, backend="coal"))  # judged by the reference checker
    out = []
    starts = [s[0] for s in segments]
    for i, (t0, times, pos) in enumerate(segments):
        end = t0 + float(times[-1])
        if i + 1 < len(starts):
            end = min(end, starts[i + 1])
        n = max(2, int(math.ceil((end - t0) / dt_s)) + 1)
        ts = np.linspace(t0, end, n)
        q_own = interpolate_states(np.asarray(times) + t0, np.asarray(pos), ts)
        q_oth = interpolate_states(other_times, other_q, ts)
        hit = math.nan
        for t, qa, qb in zip(ts, q_own, q_oth):
            world.set_other_arm_q(0, qb)
            if world.collides(qa):
                hit = float(t)
                break
        out.append({"start_s": float(t0), "end_s": float(end), "collision_free": math.isnan(hit),
                    "first_hit_s": hit, "states": int(n)})
    return out

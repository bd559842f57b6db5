"""Time parameterization with ruckig: limits, endpoints, staying on the checked segments."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from pls_planner.config import TrajectoryConfig
from pls_planner.errors import ConfigError, NonFiniteError, ShapeError
from pls_planner.robot import Robot
from pls_planner.trajectory import Trajectory, max_deviation_from_path, time_parameterize

CFG = TrajectoryConfig()
DENSE = dataclasses.replace(CFG, sample_period_s=0.001)
REL = 1e-6  # relative slack on the limits (floating point only)


@pytest.fixture(scope="module")
def vlim() -> np.ndarray:
    return Robot().velocity_limits


def random_path(seed: int, n: int = 5, spread: float = 2.0) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-spread, spread, (n, 6))


def per_sample_deviation(traj: Trajectory, path: np.ndarray) -> np.ndarray:
    """(T,) distance [rad] of each sample to the polyline."""
    return np.array([max_deviation_from_path(
        Trajectory(traj.times_s[i:i + 1], traj.positions[i:i + 1], traj.velocities[i:i + 1],
                   traj.accelerations[i:i + 1]), path) for i in range(len(traj))])


def check_limits(traj: Trajectory, vmax: np.ndarray, amax: float, jmax: float) -> None:
    """Reported and finite-difference velocity, acceleration and jerk within the limits; the
    reported derivatives agree with the positions."""
    t, q, v, a = traj.times_s, traj.positions, traj.velocities, traj.accelerations
    assert np.all(np.abs(v) <= vmax * (1 + REL))
    assert np.all(np.abs(a) <= amax * (1 + REL))
    dt = np.diff(t)[:, None]
    v_fd = np.diff(q, axis=0) / dt  # mean velocity over each interval: bounded like v itself
    a_fd = np.diff(v, axis=0) / dt
    j_fd = np.diff(a, axis=0) / dt
    assert np.all(np.abs(v_fd) <= vmax * (1 + REL))
    assert np.all(np.abs(a_fd) <= amax * (1 + REL))
    assert np.all(np.abs(j_fd) <= jmax * (1 + 1e-3))
    # consistency: the mean velocity over an interval is close to the velocities at its ends
    v_mid = 0.5 * (v[1:] + v[:-1])
    assert np.abs(v_fd - v_mid).max() < amax * dt.max()
    a_mid = 0.5 * (a[1:] + a[:-1])
    assert np.abs(a_fd - a_mid).max() < jmax * dt.max()


def test_endpoints_and_times(vlim):
    path = random_path(0)
    traj = time_parameterize(path, vlim, CFG)
    np.testing.assert_array_equal(traj.positions[0], path[0])
    np.testing.assert_array_equal(traj.velocities[0], np.zeros(6))
    np.testing.assert_array_equal(traj.positions[-1], path[-1])
    np.testing.assert_array_equal(traj.velocities[-1], np.zeros(6))
    np.testing.assert_array_equal(traj.accelerations[-1], np.zeros(6))
    t = traj.times_s
    assert t[0] == 0.0
    assert np.all(np.diff(t) > 0)
    # the regular grid plus the exact end
    k = np.arange(len(t) - 1)
    np.testing.assert_allclose(t[:-1], k * CFG.sample_period_s, atol=1e-12)
    assert 0 < t[-1] - t[-2] <= CFG.sample_period_s + 1e-12
    assert traj.duration_s == pytest.approx(t[-1])
    assert traj.positions.shape == traj.velocities.shape == traj.accelerations.shape == (len(t), 6)


@pytest.mark.parametrize("scale", [1.0, 0.4])
def test_limits_respected_and_reached(vlim, scale):
    cfg = dataclasses.replace(DENSE, velocity_scale=scale)
    path = random_path(1, n=4, spread=3.0)
    traj = time_parameterize(path, vlim, cfg)
    check_limits(traj, vlim * scale, cfg.acceleration_limit_rad_s2, cfg.jerk_limit_rad_s3)
    # time-optimal per segment: some joint reaches its velocity and acceleration limits
    assert np.max(np.abs(traj.velocities) / (vlim * scale)) > 0.99
    assert np.max(np.abs(traj.accelerations)) > 0.99 * cfg.acceleration_limit_rad_s2


def test_tighter_limits_take_longer(vlim):
    path = random_path(2)
    fast = time_parameterize(path, vlim, CFG)
    slow = time_parameterize(path, vlim, dataclasses.replace(CFG, velocity_scale=0.5,
                                                             acceleration_limit_rad_s2=2.0))
    assert slow.duration_s > 1.5 * fast.duration_s


def test_stays_on_segments_and_stops_at_waypoints(vlim):
    path = random_path(3, n=6)
    traj = time_parameterize(path, vlim, DENSE)
    assert max_deviation_from_path(traj, path) < 1e-3
    assert max_deviation_from_path(traj, path) < 1e-9  # one straight 1-DoF move per segment
    # every interior waypoint is reached, at rest
    for w in path[1:-1]:
        i = int(np.argmin(np.linalg.norm(traj.positions - w, axis=1)))
        assert np.linalg.norm(traj.positions[i] - w) < 1e-6
        assert np.linalg.norm(traj.velocities[i]) < 0.05


def test_sample_waypoints_puts_each_stop_in_the_samples(vlim):
    path = random_path(4, n=4)
    traj = time_parameterize(path, vlim, CFG, sample_waypoints=True)
    for w in path[1:-1]:
        d = np.linalg.norm(traj.positions - w, axis=1)
        i = int(np.argmin(d))
        assert d[i] < 1e-9
        np.testing.assert_allclose(traj.velocities[i], 0.0, atol=1e-9)
    assert np.all(np.diff(traj.times_s) > 0)
    # linear interpolation between samples then follows the polyline
    ts = np.linspace(0, traj.duration_s, 2000)
    pts = np.array([traj.sample(t)[0] for t in ts])
    dense = Trajectory(ts, pts, np.zeros_like(pts), np.zeros_like(pts))
    assert max_deviation_from_path(dense, path) < 1e-9


def test_collinear_waypoints_are_passed_without_stopping(vlim):
    a, b = np.zeros(6), np.full(6, 1.0)
    path = np.array([a, 0.5 * (a + b), b])
    traj = time_parameterize(path, vlim, DENSE)
    i = int(np.argmin(np.linalg.norm(traj.positions - path[1], axis=1)))
    assert np.linalg.norm(traj.velocities[i]) > 0.5
    single = time_parameterize(path[[0, 2]], vlim, DENSE)
    assert traj.duration_s == pytest.approx(single.duration_s)


def test_duplicate_waypoints(vlim):
    path = random_path(5, n=3)
    dup = np.array([path[0], path[0], path[1], path[1], path[2]])
    traj = time_parameterize(dup, vlim, CFG)
    ref = time_parameterize(path, vlim, CFG)
    assert traj.duration_s == pytest.approx(ref.duration_s)
    np.testing.assert_array_equal(traj.positions[-1], path[-1])


def test_single_waypoint(vlim):
    q = np.array([0.1, -1.0, 1.2, 0.0, 0.5, -0.3])
    traj = time_parameterize(q[None], vlim, CFG)
    assert len(traj) == 1
    assert traj.duration_s == 0.0
    np.testing.assert_array_equal(traj.positions[0], q)
    np.testing.assert_array_equal(traj.velocities[0], np.zeros(6))
    pos, vel = traj.sample(1.0)
    np.testing.assert_array_equal(pos, q)


def test_start_velocity_along_first_segment(vlim):
    path = random_path(6, n=3)
    d = path[1] - path[0]
    v0 = 0.3 * d / np.max(np.abs(d) / vlim)  # 30 % of the limit along the segment
    traj = time_parameterize(path, vlim, DENSE, start_velocity=v0)
    np.testing.assert_array_equal(traj.velocities[0], v0)
    np.testing.assert_array_equal(traj.positions[0], path[0])
    assert traj.brake_distance_rad == 0.0
    assert max_deviation_from_path(traj, path) < 1e-9
    check_limits(traj, vlim, DENSE.acceleration_limit_rad_s2, DENSE.jerk_limit_rad_s3)
    # faster than stopping first: the arm is already moving the right way
    rest = time_parameterize(path, vlim, DENSE)
    assert traj.duration_s < rest.duration_s


def test_start_velocity_across_the_path_brakes_first(vlim):
    path = random_path(7, n=4)
    v0 = np.array([0.5, -0.4, 0.3, 0.8, -0.2, 0.1])
    traj = time_parameterize(path, vlim, DENSE, start_velocity=v0)
    np.testing.assert_array_equal(traj.positions[0], path[0])
    np.testing.assert_array_equal(traj.velocities[0], v0)
    np.testing.assert_array_equal(traj.positions[-1], path[-1])
    np.testing.assert_array_equal(traj.velocities[-1], np.zeros(6))
    check_limits(traj, vlim, DENSE.acceleration_limit_rad_s2, DENSE.jerk_limit_rad_s3)
    dev = max_deviation_from_path(traj, path)
    assert 0 < traj.brake_distance_rad < 0.2
    assert 1e-3 < dev <= traj.brake_distance_rad + 1e-9
    # the only part off the path is the brake line at the start, out and back
    off = np.flatnonzero(per_sample_deviation(traj, path) > 1e-9)
    assert off[0] == 1
    np.testing.assert_array_equal(off, np.arange(1, off[-1] + 1))
    assert off[-1] < len(traj) // 2
    # the brake moves along v0: the first displacement is parallel to it
    step = traj.positions[5] - traj.positions[0]
    cos = step @ v0 / (np.linalg.norm(step) * np.linalg.norm(v0))
    assert cos > 1 - 1e-9


def test_start_velocity_single_waypoint_returns(vlim):
    q = np.zeros(6)
    v0 = np.full(6, 0.2)
    traj = time_parameterize(q[None], vlim, CFG, start_velocity=v0)
    assert traj.duration_s > 0
    np.testing.assert_array_equal(traj.positions[-1], q)
    np.testing.assert_array_equal(traj.velocities[-1], np.zeros(6))
    assert 0 < max_deviation_from_path(traj, q[None]) <= traj.brake_distance_rad + 1e-12


def test_sample_interpolates_and_clamps(vlim):
    traj = time_parameterize(random_path(8, n=3), vlim, CFG)
    p, v = traj.sample(-1.0)
    np.testing.assert_array_equal(p, traj.positions[0])
    p, v = traj.sample(traj.duration_s + 5)
    np.testing.assert_array_equal(p, traj.positions[-1])
    np.testing.assert_array_equal(v, np.zeros(6))
    p, v = traj.sample(traj.times_s[10])
    np.testing.assert_allclose(p, traj.positions[10], atol=1e-12)
    tm = 0.5 * (traj.times_s[10] + traj.times_s[11])
    p, v = traj.sample(tm)
    np.testing.assert_allclose(p, 0.5 * (traj.positions[10] + traj.positions[11]), atol=1e-12)
    np.testing.assert_allclose(v, 0.5 * (traj.velocities[10] + traj.velocities[11]), atol=1e-12)
    with pytest.raises(NonFiniteError):
        traj.sample(float("nan"))


def test_max_deviation_measures_distance():
    path = np.array([np.zeros(6), np.r_[1.0, np.zeros(5)]])
    pts = np.array([[0.5, 0.2, 0, 0, 0, 0], [1.3, 0, 0, 0, 0, 0], [0.2, 0, 0, 0, 0, 0]])
    traj = Trajectory(np.arange(3.0), pts, np.zeros((3, 6)), np.zeros((3, 6)))
    assert max_deviation_from_path(traj, path) == pytest.approx(0.3)
    assert max_deviation_from_path(traj, path[:1]) == pytest.approx(1.3)
    assert max_deviation_from_path(traj, np.array([path[1], path[0]])) == pytest.approx(0.3)


@pytest.mark.parametrize("bad, exc", [
    (np.zeros(6), ShapeError),
    (np.zeros((3, 5)), ShapeError),
    (np.zeros((0, 6)), ShapeError),
    (np.array([[0.0] * 6, [np.nan] + [0.0] * 5]), NonFiniteError),
    (np.array([[0.0] * 6, [np.inf] + [0.0] * 5]), NonFiniteError),
])
def test_bad_path_raises(vlim, bad, exc):
    with pytest.raises(exc):
        time_parameterize(bad, vlim, CFG)


def test_bad_limits_and_start_velocity_raise(vlim):
    path = random_path(9, n=2)
    with pytest.raises(ShapeError):
        time_parameterize(path, vlim[:5], CFG)
    with pytest.raises(NonFiniteError):
        time_parameterize(path, np.r_[vlim[:5], np.nan], CFG)
    with pytest.raises(ConfigError):
        time_parameterize(path, np.r_[vlim[:5], 0.0], CFG)
    with pytest.raises(ShapeError):
        time_parameterize(path, vlim, CFG, start_velocity=np.zeros(7))
    with pytest.raises(NonFiniteError):
        time_parameterize(path, vlim, CFG, start_velocity=np.r_[np.zeros(5), np.nan])
    with pytest.raises(ConfigError):
        time_parameterize(path, vlim, dataclasses.replace(CFG, jerk_limit_rad_s3=0.0))
    with pytest.raises(ConfigError):
        time_parameterize(path, vlim, dataclasses.replace(CFG, sample_period_s=-0.01))


# -- corner blending -------------------------------------------------------------------------

def always_valid(x: np.ndarray) -> np.ndarray:
    return np.ones(len(x), dtype=bool)


class Recorder:
    """A validity callback that records every state it was asked about; invalid inside balls."""

    def __init__(self, centers=(), radius: float = 0.0):
        self.centers = np.asarray(centers, dtype=float).reshape(-1, 6)
        self.radius = radius
        self.seen: list[np.ndarray] = []

    def __call__(self, x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        self.seen.append(x.copy())
        if not len(self.centers):
            return np.ones(len(x), dtype=bool)
        d = np.linalg.norm(x[:, None, :] - self.centers[None], axis=2)
        return np.all(d > self.radius, axis=1)

    def saw(self, states: np.ndarray) -> bool:
        seen = np.concatenate(self.seen)
        return all(np.min(np.abs(seen - q).max(axis=1)) == 0.0 for q in states)


def random_limits(seed: int, vlim: np.ndarray) -> tuple[np.ndarray, TrajectoryConfig]:
    rng = np.random.default_rng(1000 + seed)
    cfg = dataclasses.replace(DENSE, velocity_scale=float(rng.uniform(0.2, 1.0)),
                              acceleration_limit_rad_s2=float(rng.uniform(1.0, 10.0)),
                              jerk_limit_rad_s3=float(rng.uniform(10.0, 200.0)),
                              blend_tolerance_rad=float(rng.uniform(0.02, 0.2)))
    return vlim * rng.uniform(0.3, 1.5, 6), cfg


@pytest.mark.parametrize("seed", range(8))
def test_blends_keep_every_limit_and_the_deviation_bound(vlim, seed):
    lim, cfg = random_limits(seed, vlim)
    path = random_path(20 + seed, n=6, spread=1.5)
    traj = time_parameterize(path, lim, cfg, valid=always_valid)
    check_limits(traj, lim * cfg.velocity_scale, cfg.acceleration_limit_rad_s2, cfg.jerk_limit_rad_s3)
    np.testing.assert_array_equal(traj.positions[0], path[0])
    np.testing.assert_array_equal(traj.positions[-1], path[-1])
    np.testing.assert_array_equal(traj.velocities[-1], np.zeros(6))
    assert traj.corners == 4 and traj.stops == 0
    dev = max_deviation_from_path(traj, path)
    assert dev <= cfg.blend_tolerance_rad * (1 + 1e-3)
    assert traj.blend_deviation_rad == pytest.approx(dev, rel=0.02)
    assert traj.samples_valid is True
    rest = time_parameterize(path, lim, cfg)  # no callback: a stop at every corner
    assert rest.stops == 4 and max_deviation_from_path(rest, path) < 1e-9
    assert traj.duration_s < rest.duration_s
    # the arm does not stop near a corner
    for w in path[1:-1]:
        near = np.linalg.norm(traj.positions - w, axis=1) < 2 * cfg.blend_tolerance_rad
        assert np.linalg.norm(traj.velocities[near], axis=1).min() > 0.05


def test_speed_scaling_keeps_the_limits(vlim):
    from pls_planner.replan.following import scaled_trajectory

    path = random_path(30, n=5, spread=1.5)
    traj = time_parameterize(path, vlim, DENSE, valid=always_valid)
    for f in (0.5, 0.1):
        scaled, _start = scaled_trajectory(traj, 0.0, f, 0.0)
        check_limits(scaled, vlim * f, DENSE.acceleration_limit_rad_s2 * f * f, DENSE.jerk_limit_rad_s3 * f ** 3)
        assert scaled.duration_s == pytest.approx(traj.duration_s / f)


def test_zero_tolerance_or_no_callback_stops_at_every_corner(vlim):
    path = random_path(31, n=5)
    ref = time_parameterize(path, vlim, CFG)
    off = time_parameterize(path, vlim, dataclasses.replace(CFG, blend_tolerance_rad=0.0), valid=always_valid)
    np.testing.assert_array_equal(off.positions, ref.positions)
    np.testing.assert_array_equal(off.times_s, ref.times_s)
    assert off.stops == off.corners == 3 and off.checked_states == len(off)


def test_every_returned_sample_is_checked(vlim):
    rec = Recorder()
    path = random_path(32, n=5, spread=1.0)
    traj = time_parameterize(path, vlim, CFG, valid=rec)
    assert rec.saw(traj.positions)
    assert traj.checked_states == sum(len(x) for x in rec.seen)


def test_a_colliding_blend_shrinks_down_to_a_stop(vlim):
    path = random_path(33, n=4, spread=1.5)
    free = time_parameterize(path, vlim, DENSE, valid=always_valid)
    # an obstacle just inside corner 1, off the path (the path stays valid), on the free blend
    i = int(np.argmin(np.linalg.norm(free.positions - path[1], axis=1)))
    q_in = free.positions[i]
    off_path = per_sample_deviation(free, path)[i]
    assert off_path > 0.02
    small = Recorder([q_in], radius=0.5 * off_path)
    traj = time_parameterize(path, vlim, DENSE, valid=small)
    assert np.all(small(traj.positions))
    assert traj.stops == 0 and traj.samples_valid  # a smaller blend passes
    assert free.duration_s < traj.duration_s
    check_limits(traj, vlim, DENSE.acceleration_limit_rad_s2, DENSE.jerk_limit_rad_s3)

    def on_path(x: np.ndarray) -> np.ndarray:  # a world that is free only on the path
        return np.array([max_deviation_from_path(Trajectory(np.zeros(1), q[None], np.zeros((1, 6)), np.zeros((1, 6))),
                                                 path) < 1e-9 for q in x])

    traj = time_parameterize(path, vlim, DENSE, valid=on_path)
    assert traj.stops == 2 and traj.samples_valid
    assert max_deviation_from_path(traj, path) < 1e-9
    ref = time_parameterize(path, vlim, DENSE)
    assert traj.duration_s == pytest.approx(ref.duration_s)
    check_limits(traj, vlim, DENSE.acceleration_limit_rad_s2, DENSE.jerk_limit_rad_s3)


def test_an_invalid_path_is_reported_not_blended_away(vlim):
    path = random_path(34, n=3)
    mid = 0.5 * (path[0] + path[1])
    traj = time_parameterize(path, vlim, CFG, valid=Recorder([mid], radius=0.1))
    assert traj.samples_valid is False


def test_a_reversal_is_a_stop(vlim):
    a = np.zeros(6)
    b = np.r_[1.0, 0.5, np.zeros(4)]
    c = np.r_[0.0, 0.02, np.zeros(4)]
    traj = time_parameterize(np.array([a, b, c]), vlim, DENSE, valid=always_valid)
    assert traj.corners == 1 and traj.stops == 1


def test_start_from_a_moving_state_splices_onto_a_running_trajectory(vlim):
    """A new plan from a state on a straight piece of the running trajectory continues it:
    same position, velocity and acceleration at the splice, limits held across it."""
    path = random_path(35, n=5, spread=1.5)
    run = time_parameterize(path, vlim, DENSE, valid=always_valid)
    dev = per_sample_deviation(run, path)
    k = int(np.argmax(dev > 1e-12)) // 3  # accelerating along the first segment, before the first blend
    q0, v0, a0 = run.positions[k], run.velocities[k], run.accelerations[k]
    assert np.linalg.norm(v0) > 0.1 and np.linalg.norm(a0) > 0.1
    new_path = np.vstack([q0, path[1:]])
    new = time_parameterize(new_path, vlim, DENSE, start_velocity=v0, start_acceleration=a0, valid=always_valid)
    np.testing.assert_array_equal(new.positions[0], q0)
    np.testing.assert_array_equal(new.velocities[0], v0)
    np.testing.assert_array_equal(new.accelerations[0], a0)
    assert new.brake_distance_rad == 0.0 and new.stops == 0
    np.testing.assert_allclose(new.positions[1], run.positions[k + 1], atol=1e-9)
    # the two trajectories joined at the splice keep the limits
    joined = Trajectory(np.r_[run.times_s[:k], run.times_s[k] + new.times_s],
                        np.vstack([run.positions[:k], new.positions]), np.vstack([run.velocities[:k], new.velocities]),
                        np.vstack([run.accelerations[:k], new.accelerations]))
    check_limits(joined, vlim, DENSE.acceleration_limit_rad_s2, DENSE.jerk_limit_rad_s3)
    assert new.duration_s == pytest.approx(run.duration_s - run.times_s[k], abs=0.05)
    # rest-to-rest without blends: the same splice still follows the first segment
    rest = time_parameterize(new_path, vlim, DENSE, start_velocity=v0, start_acceleration=a0)
    np.testing.assert_array_equal(rest.accelerations[0], a0)
    assert rest.brake_distance_rad == 0.0 and max_deviation_from_path(rest, new_path) < 1e-9


def test_start_velocity_across_the_path_brakes_then_blends(vlim):
    path = random_path(36, n=4, spread=1.5)
    v0 = np.array([0.5, -0.4, 0.3, 0.8, -0.2, 0.1])
    a0 = np.array([1.0, 0.0, -1.0, 0.0, 0.5, 0.0])  # not along v0: a per-joint brake
    traj = time_parameterize(path, vlim, DENSE, start_velocity=v0, start_acceleration=a0, valid=always_valid)
    np.testing.assert_array_equal(traj.velocities[0], v0)
    np.testing.assert_array_equal(traj.accelerations[0], a0)
    assert 0 < traj.brake_distance_rad < 0.3
    check_limits(traj, vlim, DENSE.acceleration_limit_rad_s2, DENSE.jerk_limit_rad_s3)
    assert traj.stops == 0 and traj.corners == 2
    assert max_deviation_from_path(traj, path) <= max(traj.brake_distance_rad, DENSE.blend_tolerance_rad) + 1e-6


def test_off_path_intervals_and_state(vlim):
    path = random_path(37, n=5, spread=1.5)
    traj = time_parameterize(path, vlim, DENSE, valid=always_valid)
    assert len(traj.off_path_s) == 3  # one blend per corner
    dev = per_sample_deviation(traj, path)
    for t, d in zip(traj.times_s, dev):
        if traj.on_path(t):
            assert d < 1e-9
    assert any(d > 1e-3 and not traj.on_path(t) for t, d in zip(traj.times_s, dev))
    t = 0.5 * (traj.times_s[10] + traj.times_s[11])
    q, v, a = traj.state(t)
    np.testing.assert_allclose(a, 0.5 * (traj.accelerations[10] + traj.accelerations[11]), atol=1e-12)
    np.testing.assert_allclose(q, traj.sample(t)[0])
    braked = time_parameterize(path, vlim, DENSE, start_velocity=np.full(6, 0.3), valid=always_valid)
    assert braked.off_path_s[0][0] == 0.0 and braked.brake_distance_rad > 0
    assert not braked.on_path(0.01)
    assert time_parameterize(path, vlim, DENSE).off_path_s == ()


def test_continuation_takes_over_without_a_stop(vlim):
    from pls_planner.trajectory import continuation

    path = random_path(38, n=5, spread=1.5)
    run = time_parameterize(path, vlim, DENSE, valid=always_valid)
    blend1 = run.off_path_s[0]
    c = continuation(run, path, blend1[0])  # asked inside the first blend: the next straight piece
    assert c is not None and c.t_s >= blend1[1] and c.index == 2
    np.testing.assert_array_equal(c.q, run.positions[np.searchsorted(run.times_s, c.t_s)])
    # a new plan from there: the rest of the segment, then somewhere else
    other = path[2] + np.r_[0.5, -0.5, 0.3, 0, 0, 0]
    new_path = np.array([c.q, path[2], other])
    new = time_parameterize(new_path, vlim, DENSE, start_velocity=c.v, start_acceleration=c.a, valid=always_valid)
    assert new.brake_distance_rad == 0 and new.stops == 0 and new.corners == 1
    np.testing.assert_array_equal(new.velocities[0], c.v)
    assert continuation(run, path, run.duration_s) is None
    last = continuation(run, path, run.off_path_s[-1][1])  # on the final approach
    assert last is not None and last.index == len(path) - 1


@pytest.mark.parametrize("seed", range(20))
def test_random_paths_limits_obstacles_and_start_states(vlim, seed):
    """Random paths (2-8 waypoints, duplicates, short and long segments), limits, tolerances,
    balls near the corners and start states: the limits hold on the samples, only states on the
    path's straight segments may be invalid, the deviation bound holds beyond the brake."""
    rng = np.random.default_rng(500 + seed)
    lim, cfg = random_limits(seed, vlim)
    cfg = dataclasses.replace(cfg, sample_period_s=float(rng.choice([0.001, 0.004])))
    n = int(rng.integers(2, 9))
    path = rng.uniform(-1, 1, (n, 6)) * rng.uniform(0.05, 2.0)
    if n > 3 and rng.random() < 0.3:
        path[2] = path[1]
    centers = []
    for k in range(1, n - 1):
        if rng.random() < 0.5:
            d = rng.normal(size=6)
            centers.append(path[k] + d / np.linalg.norm(d) * rng.uniform(0.02, 0.2))
    balls = Recorder(centers, radius=0.015)
    v0 = a0 = None
    if rng.random() < 0.5:
        u = (path[1] - path[0]) / np.linalg.norm(path[1] - path[0])
        v_max = float(np.min(lim * cfg.velocity_scale / np.maximum(np.abs(u), 1e-12)))  # within the limits
        v0, a0 = u * rng.uniform(0, v_max), u * rng.uniform(-3, 3)
    traj = time_parameterize(path, lim, cfg, start_velocity=v0, start_acceleration=a0, valid=balls)
    amax = max(cfg.acceleration_limit_rad_s2, 0.0 if a0 is None else float(np.abs(a0).max()))
    check_limits(traj, lim * cfg.velocity_scale, amax, cfg.jerk_limit_rad_s3)
    np.testing.assert_allclose(traj.positions[-1], path[-1])
    bad = ~balls(traj.positions)
    assert np.all(per_sample_deviation(traj, path)[bad] < 1e-9)
    assert max_deviation_from_path(traj, path) <= max(cfg.blend_tolerance_rad * (1 + 1e-3),
                                                      traj.brake_distance_rad + cfg.blend_tolerance_rad)


def test_sample_waypoints_with_blends_samples_each_piece_start(vlim):
    path = random_path(39, n=4, spread=1.5)
    traj = time_parameterize(path, vlim, CFG, sample_waypoints=True, valid=always_valid)
    for a, b in traj.off_path_s:  # each blend's ends are samples, on the path
        for t in (a, b):
            i = int(np.argmin(np.abs(traj.times_s - t)))
            assert abs(traj.times_s[i] - t) < 1e-9
            assert per_sample_deviation(Trajectory(traj.times_s[i:i + 1], traj.positions[i:i + 1],
                                                   traj.velocities[i:i + 1], traj.accelerations[i:i + 1]), path)[0] < 1e-9
    assert np.all(np.diff(traj.times_s) > 0)


def test_retimed_keeps_the_blend_fields(vlim):
    path = random_path(40, n=4, spread=1.5)
    traj = time_parameterize(path, vlim, DENSE, valid=always_valid)
    slow = traj.retimed(0.5)
    np.testing.assert_allclose(slow.times_s, traj.times_s * 2)
    np.testing.assert_allclose(slow.velocities, traj.velocities / 2)
    np.testing.assert_allclose(slow.accelerations, traj.accelerations / 4)
    assert slow.off_path_s == tuple((2 * a, 2 * b) for a, b in traj.off_path_s)
    assert (slow.corners, slow.stops, slow.blend_deviation_rad) == (traj.corners, traj.stops, traj.blend_deviation_rad)
    check_limits(slow, vlim / 2, DENSE.acceleration_limit_rad_s2 / 4, DENSE.jerk_limit_rad_s3 / 8)
    with pytest.raises(ValueError):
        traj.retimed(0.0)

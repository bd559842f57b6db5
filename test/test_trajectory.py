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

"""Capsules that enclose collision geometry: the planner checks every link as capsules, fitted
here to cover the URDF's real shapes (meshes, boxes, spheres, cylinders) and the attached tools.

A capsule is a segment and a radius; :func:`fit_geometry` returns its placement in the
geometry's frame (local z along the segment, origin at its middle), radius and length. A
cylinder maps to the capsule over its own axis (it covers the cylinder, one radius longer at each
end); a sphere to a zero-length capsule; a box or a mesh to the smallest of several candidate
capsules (three principal axes, several radii) that contains all of its vertices. A capsule is
convex, so containing the vertices means containing the whole mesh (its convex hull).
"""

from __future__ import annotations

from dataclasses import dataclass

import coal
import numpy as np
import pinocchio as pin

from .errors import ModelFileError

__all__ = ["Capsule", "fit_geometry", "fit_points", "frame_with_z", "geometry_vertices", "point_segment_distances"]

_RADIUS_FACTORS = (1.0, 1.03, 1.07, 1.12, 1.2, 1.3, 1.45, 1.65, 1.9, 2.3, 3.0)
_TOL = 1e-9  # [m] added to every fitted radius: vertices on the surface stay inside


@dataclass(frozen=True)
class Capsule:
    """``placement``: capsule frame in the geometry's frame (z along the segment, origin at its
    middle); ``radius``, ``length`` (segment length) [m]; ``kind``: the shape it covers."""

    placement: pin.SE3
    radius: float
    length: float
    kind: str

    @property
    def volume(self) -> float:
        return float(np.pi * self.radius ** 2 * self.length + 4.0 / 3.0 * np.pi * self.radius ** 3)


def point_segment_distances(points: np.ndarray, p0: np.ndarray, p1: np.ndarray) -> np.ndarray:
    """(N, 3) points -> (N,) distances to the segment [p0, p1] [m]."""
    d = p1 - p0
    dd = float(d @ d)
    t = np.zeros(len(points)) if dd <= 1e-18 else np.clip((points - p0) @ d / dd, 0.0, 1.0)
    return np.linalg.norm(points - (p0 + t[:, None] * d), axis=1)


def _min_circle(pts: np.ndarray) -> tuple[np.ndarray, float]:
    """Smallest enclosing circle of (N, 2) points (Welzl's incremental algorithm, shuffled)."""
    rng = np.random.default_rng(0)
    p = pts[rng.permutation(len(pts))]

    def circle2(a, b):
        c = 0.5 * (a + b)
        return c, float(np.linalg.norm(a - c))

    def circle3(a, b, c):
        ax, ay = a
        bx, by = b
        cx, cy = c
        d = 2 * (ax * (by - cy) + bx * (cy - ay) + cx * (ay - by))
        if abs(d) < 1e-18:  # collinear: the widest pair
            pairs = [circle2(a, b), circle2(a, c), circle2(b, c)]
            return max(pairs, key=lambda x: x[1])
        ux = ((ax * ax + ay * ay) * (by - cy) + (bx * bx + by * by) * (cy - ay) + (cx * cx + cy * cy) * (ay - by)) / d
        uy = ((ax * ax + ay * ay) * (cx - bx) + (bx * bx + by * by) * (ax - cx) + (cx * cx + cy * cy) * (bx - ax)) / d
        centre = np.array([ux, uy])
        return centre, float(np.linalg.norm(a - centre))

    def inside(c, r, q):
        return np.linalg.norm(q - c) <= r * (1 + 1e-12) + 1e-12

    c, r = p[0].copy(), 0.0
    for i in range(1, len(p)):
        if inside(c, r, p[i]):
            continue
        c, r = p[i].copy(), 0.0
        for j in range(i):
            if inside(c, r, p[j]):
                continue
            c, r = circle2(p[i], p[j])
            for k in range(j):
                if not inside(c, r, p[k]):
                    c, r = circle3(p[i], p[j], p[k])
    return c, r


def frame_with_z(axis: np.ndarray) -> np.ndarray:
    """A rotation matrix whose third column is ``axis`` (unit)."""
    z = axis / np.linalg.norm(axis)
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


def fit_points(points: np.ndarray, kind: str = "mesh") -> Capsule:
    """The smallest candidate capsule containing every point of ``points`` (N, 3) [m]."""
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    if len(pts) == 0 or not np.all(np.isfinite(pts)):
        raise ValueError("capsule fit: no finite vertices")
    centroid = pts.mean(axis=0)
    centred = pts - centroid
    _, _, vt = np.linalg.svd(centred, full_matrices=False) if len(pts) > 1 else (None, None, np.eye(3))
    axes = list(vt) + [np.eye(3)[i] for i in range(3)]
    best: Capsule | None = None
    for axis in axes:
        rot = frame_with_z(np.asarray(axis, dtype=float))
        local = centred @ rot  # (N, 3) coordinates along x, y (across) and z (along)
        c2, r0 = _min_circle(local[:, :2]) if len(pts) > 1 else (np.zeros(2), 0.0)
        radial = np.linalg.norm(local[:, :2] - c2, axis=1)
        t = local[:, 2]
        for f in _RADIUS_FACTORS:
            radius = max(r0 * f, float(radial.max()), 1e-6)
            reach = np.sqrt(np.maximum(radius ** 2 - radial ** 2, 0.0))
            lo, hi = float(np.min(t + reach)), float(np.max(t - reach))
            if lo > hi:  # a short blob: one point holds it; the radius grows to reach every vertex
                mid = 0.5 * (lo + hi)
                radius = float(np.sqrt(np.max(radial ** 2 + (t - mid) ** 2)))
                lo = hi = mid
            centre_local = np.array([c2[0], c2[1], 0.5 * (lo + hi)])
            # the farthest vertices lie on the surface: the tolerance puts them inside
            cap = Capsule(pin.SE3(rot, centroid + rot @ centre_local), float(radius) + _TOL, float(hi - lo), kind)
            if best is None or cap.volume < best.volume:
                best = cap
    return best


def geometry_vertices(geometry: coal.CollisionGeometry) -> np.ndarray | None:
    """(N, 3) vertices of a box, a mesh or a convex shape in its own frame, None for shapes
    described by their parameters (sphere, cylinder, capsule)."""
    if isinstance(geometry, coal.Box):
        h = np.asarray(geometry.halfSide, dtype=float)
        signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=float)
        return signs * h
    if hasattr(geometry, "vertices") and hasattr(geometry, "num_vertices"):
        v = np.asarray(geometry.vertices(), dtype=float).reshape(-1, 3)
        return v
    if hasattr(geometry, "points"):
        return np.asarray(geometry.points(), dtype=float).reshape(-1, 3)
    return None


def fit_geometry(geometry: coal.CollisionGeometry, where: str = "") -> Capsule:
    """The capsule covering one coal collision geometry, in the geometry's frame. Raises
    :class:`ModelFileError` for a shape it cannot cover (a plane, a height field...)."""
    if isinstance(geometry, (coal.Cylinder, coal.Capsule)):
        kind = "cylinder" if isinstance(geometry, coal.Cylinder) else "capsule"
        return Capsule(pin.SE3.Identity(), float(geometry.radius), float(2 * geometry.halfLength), kind)
    if isinstance(geometry, coal.Sphere):
        return Capsule(pin.SE3.Identity(), float(geometry.radius), 0.0, "sphere")
    pts = geometry_vertices(geometry)
    if pts is None or len(pts) == 0:
        raise ModelFileError(f"{where}: collision geometry {type(geometry).__name__} cannot be covered by a capsule")
    kind = "box" if isinstance(geometry, coal.Box) else "mesh"
    return fit_points(pts, kind)

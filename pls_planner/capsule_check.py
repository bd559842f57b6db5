"""Do the planner's capsules cover the real geometry? Two checks of a :class:`Robot`:

- :func:`vertex_cover`: every vertex of every collision element (mesh, box) lies inside its
  fitted capsule, cylinders and spheres by construction; the largest excess [m] (<= 0: covered).
- :func:`configuration_cover`: over random and near-contact configurations, no state is free
  under the capsules and in collision under the real shapes (meshes as their convex hulls, the
  URDF's primitives, the attached objects), self and scene pairs alike, with the same pairs and
  margins. Near-contact states lie on the capsules' free side of a contact, found by bisecting
  between a free and a colliding random state.

``pls capsules --states N`` runs both and prints the figures.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from .capsule_fit import geometry_vertices, point_segment_distances
from .collision import CollisionWorld
from .config import CollisionConfig
from .robot import Robot
from .scene import Scene

__all__ = ["CoverResult", "vertex_cover", "configuration_cover"]


def vertex_cover(robot: Robot) -> float:
    """Largest distance [m] by which a vertex of a URDF collision element lies outside its
    capsule (negative: every vertex is inside, by that much at least)."""
    worst = -np.inf
    for s in robot.arm_segments:
        g = robot.collision_model.geometryObjects[s.geometry]
        pts = geometry_vertices(g.geometry)
        if pts is None:
            continue
        in_joint = pts @ np.asarray(g.placement.rotation).T + np.asarray(g.placement.translation)
        d = point_segment_distances(in_joint, s.p0, s.p1) - s.radius
        worst = max(worst, float(d.max()))
    return worst


@dataclass(frozen=True)
class CoverResult:
    states: int  # configurations checked under both geometries
    random_states: int
    near_contact_states: int
    capsule_free: int  # of those, free under the capsules
    exact_collisions: int  # free under the capsules, in collision under the real shapes (must be 0)
    exact_only_free: int  # in collision under the capsules, free under the real shapes (the cost)
    first_violation: tuple[float, ...] | None = None
    capsule_us_per_state: float = 0.0  # one batched check of every state, capsules (wall clock)
    exact_us_per_state: float = 0.0  # the same states under the real shapes

    def to_json(self) -> dict:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


def _bisect_to_contact(world: CollisionWorld, free: np.ndarray, hit: np.ndarray, steps: int) -> np.ndarray:
    """(n, 6) free and colliding states -> (n, 6) states on the free side of the first contact
    along the straight line from each free state, ``steps`` bisections in."""
    lo, hi = free.copy(), hit.copy()
    for _ in range(steps):
        mid = 0.5 * (lo + hi)
        c = world.collisions_batch(mid)
        hi[c] = mid[c]
        lo[~c] = mid[~c]
    return lo


def configuration_cover(robot: Robot, scene: Scene = Scene(), cfg: CollisionConfig = CollisionConfig(),
                        random_states: int = 50_000, near_contact_states: int = 50_000, bisections: int = 10,
                        seed: int = 0) -> CoverResult:
    """See the module docstring. ``scene``: the obstacles (other arms are capsules in both)."""
    caps = CollisionWorld(robot, scene, cfg)
    exact = CollisionWorld(robot, scene, cfg, exact=True)
    rng = np.random.default_rng(seed)
    qs = rng.uniform(robot.lower, robot.upper, (random_states, robot.model.nq))
    hit = caps.collisions_batch(qs)
    near = np.empty((0, robot.model.nq))
    free_q, hit_q = qs[~hit], qs[hit]
    if near_contact_states > 0 and len(free_q) and len(hit_q):
        a = free_q[rng.integers(len(free_q), size=near_contact_states)]
        b = hit_q[rng.integers(len(hit_q), size=near_contact_states)]
        near = _bisect_to_contact(caps, a, b, bisections)
    states = np.concatenate([qs, near])
    t0 = time.perf_counter()
    caps_hit = caps.collisions_batch(states)
    t1 = time.perf_counter()
    exact_hit = exact.collisions_batch(states)
    t2 = time.perf_counter()
    bad = np.flatnonzero(~caps_hit & exact_hit)
    n = max(1, len(states))
    return CoverResult(len(states), len(qs), len(near), int((~caps_hit).sum()), int(bad.size),
                       int((caps_hit & ~exact_hit).sum()),
                       tuple(float(v) for v in states[bad[0]]) if bad.size else None,
                       round((t1 - t0) / n * 1e6, 2), round((t2 - t1) / n * 1e6, 2))

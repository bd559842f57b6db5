"""The collision world: the robot's capsules (:attr:`Robot.segments`, fitted to its URDF geometry
and attached objects), static obstacles and other UR10e arms (coal through pinocchio); validity of a state, of a motion and of a batch of states. Every state checked is
counted in :attr:`CollisionWorld.checks`, so planning effort is reported in checks as well as
seconds (paper III-C: planning time tracks the number of collision checks).

Pairs checked:
- self: every pair of robot primitives on different links, except pairs in contact at every
  configuration (found by sampling, :func:`always_in_contact_pairs`). Adjacent links are kept
  where they can really touch (a fully folded elbow), which is stricter than skipping them.
- robot vs static obstacles (the mounted base excluded unless ``base_vs_obstacles``), and robot
  vs every primitive of every other arm, with ``padding_m`` as coal's security margin.

Backends (``collision.backend``): ``coal`` checks through pinocchio's broad phase and coal;
``compiled`` checks the same capsules, pairs and margins in numba kernels
(:mod:`pls_planner.collision_compiled`), a whole edge in one call. coal stays the reference:
diagnostics (:meth:`CollisionWorld.colliding_pairs`, :meth:`CollisionWorld.clearance`,
:meth:`CollisionWorld.is_valid_exhaustive`) always use it.
"""

from __future__ import annotations

import functools
import logging
from dataclasses import dataclass
from typing import Sequence

import coal
import numpy as np
import pinocchio as pin

from .config import CollisionConfig
from .errors import ShapeError
from .capsule_fit import obstacle_geometry  # noqa: F401 - the coal shape of an obstacle, used here and by callers
from .robot import NDOF, Robot, pose_to_se3
from .scene import Obstacle, Problem, Scene

log = logging.getLogger(__name__)


def _segment_geometry(radius: float, length: float, capsules: bool) -> coal.CollisionGeometry:
    return coal.Capsule(radius, length) if capsules else coal.Cylinder(radius, length)


def _geometry_object(name: str, joint: int, frame: int, placement: pin.SE3,
                     geometry: coal.CollisionGeometry) -> pin.GeometryObject:
    return pin.GeometryObject(name, int(joint), int(frame), pin.SE3(placement), geometry)


def _exact_geometry(robot: Robot, seg) -> tuple[coal.CollisionGeometry, pin.SE3]:
    """The real shape a capsule covers and its placement in the joint frame: the URDF element
    (a mesh as its convex hull, as coal checks convex shapes with margins) or the attached
    primitive."""
    if seg.geometry >= 0:
        g = robot.collision_model.geometryObjects[seg.geometry]
        geom = g.geometry
        if hasattr(geom, "buildConvexRepresentation"):
            geom = geom.clone()
            geom.buildConvexRepresentation(False)
            geom = geom.convex
        return geom, pin.SE3(g.placement)
    obj = next(o for o in robot.attached if f"attached_{o.name}" == seg.name)
    frame = robot.model.frames[robot.model.getFrameId(seg.link)]
    return obstacle_geometry(obj.shape), pin.SE3(frame.placement) * pose_to_se3(obj.shape.pose)


def robot_geometry_model(robot: Robot, capsules: bool = True, exact: bool = False) -> pin.GeometryModel:
    """One geometry object per :attr:`Robot.segments` entry, in its order: the fitted capsule (a
    URDF cylinder as a cylinder when not ``capsules``), or with ``exact`` the shape it covers."""
    gm = pin.GeometryModel()
    for s in robot.segments:
        if exact:
            geom, placement = _exact_geometry(robot, s)
        else:
            plain_cylinder = s.kind == "cylinder" and s.source == "urdf" and not capsules
            geom, placement = _segment_geometry(s.radius, s.length, not plain_cylinder), s.placement
        frame = robot.model.getFrameId(s.link) if robot.model.existFrame(s.link) else 0
        gm.addGeometryObject(_geometry_object(s.name, s.joint_id, frame, placement, geom))
    return gm


_CONTACT_CACHE: dict[tuple, tuple[tuple[int, int], ...]] = {}


def _always_in_contact(robot: Robot, capsules: bool, samples: int, seed: int) -> tuple[tuple[int, int], ...]:
    key = (robot.geometry_key, capsules, samples, seed)
    hit_cache = _CONTACT_CACHE.get(key)
    if hit_cache is not None:
        return hit_cache
    model = robot.model
    gm = robot_geometry_model(robot, capsules)
    n_arm = len(robot.arm_segments)
    known: tuple[tuple[int, int], ...] = ()
    only_new = gm.ngeoms > n_arm  # attached objects: the arm's own pairs as without them, only theirs sampled
    if only_new:
        arm = robot.copy()
        arm.segments = robot.arm_segments
        known = _always_in_contact(arm, capsules, samples, seed)
    pairs = [(i, j) for i in range(gm.ngeoms) for j in range(i + 1, gm.ngeoms)
             if gm.geometryObjects[i].parentJoint != gm.geometryObjects[j].parentJoint and (not only_new or j >= n_arm)]
    for i, j in pairs:
        gm.addCollisionPair(pin.CollisionPair(i, j))
    data, gdata = model.createData(), gm.createData()
    rng = np.random.default_rng(seed)
    always = np.ones(len(pairs), dtype=bool)
    for _ in range(samples):
        q = rng.uniform(model.lowerPositionLimit, model.upperPositionLimit)
        pin.computeCollisions(model, data, gm, gdata, q, False)
        hit = np.array([r.isCollision() for r in gdata.collisionResults])
        always &= hit
        if not always.any():
            break
    out = tuple(sorted(known + tuple(p for p, a in zip(pairs, always) if a)))
    if len(_CONTACT_CACHE) > 16:
        _CONTACT_CACHE.clear()
    _CONTACT_CACHE[key] = out
    return out


def always_in_contact_pairs(robot: Robot, capsules: bool = True, samples: int = 2000,
                            seed: int = 7) -> tuple[tuple[int, int], ...]:
    """Robot primitive index pairs (on different links) in contact at every one of ``samples``
    uniform configurations: they touch by construction (a joint housing and its neighbour),
    so checking them would reject every state."""
    return _always_in_contact(robot, capsules, samples, seed)


def mounted_segments(robot: Robot, samples: int = 8, seed: int = 3) -> tuple[int, ...]:
    """Indices of the primitives whose world placement does not depend on q: the base and
    the shoulder column, which only spins about its own axis. They rest on the mounting
    table, so they are not checked against static obstacles unless ``base_vs_obstacles``."""
    rng = np.random.default_rng(seed)
    ref = robot.segment_points(np.zeros(NDOF))
    moving = np.zeros(len(ref), dtype=bool)
    for _ in range(samples):
        pts = robot.segment_points(rng.uniform(robot.lower, robot.upper))
        moving |= np.abs(pts - ref).max(axis=(1, 2)) > 1e-9
    return tuple(int(i) for i in np.flatnonzero(~moving))


@dataclass
class CheckCounter:
    states: int = 0  # configurations checked
    motions: int = 0  # edges checked

    def reset(self) -> None:
        self.states = 0
        self.motions = 0


class CollisionWorld:
    """Robot + scene, ready to check configurations. Not thread-safe: one per thread.

    ``robot``: the planned arm; ``scene``: obstacles and other arms; other arms are UR10e arms of
    the same URDF, re-placed every cycle with :meth:`set_other_arm_q`.
    """

    def __init__(self, robot: Robot, scene: Scene = Scene(), cfg: CollisionConfig = CollisionConfig(),
                 batch_threads: int = 1, other_padding_m: float | None = None, exact: bool = False):
        self.robot = robot
        self.cfg = cfg
        # margin vs the other arms (default cfg.padding_m; larger when their state is uncertain)
        self.other_padding_m = cfg.padding_m if other_padding_m is None else float(other_padding_m)
        self.scene = scene
        self.counter = CheckCounter()
        self.batch_threads = batch_threads
        self._other_kin = robot.copy() if scene.other_arms else None
        self.segments = robot.segments  # the capsules this world was built with
        self.exact = exact
        gm = robot_geometry_model(robot, cfg.use_capsules, exact)
        self.n_robot = gm.ngeoms
        base_ids = set(mounted_segments(robot))
        # static obstacles
        self.obstacle_ids = []
        for k, ob in enumerate(scene.obstacles):
            gid = gm.addGeometryObject(_geometry_object(f"obstacle_{k}_{ob.type}", 0, 0, pose_to_se3(ob.pose),
                                                        obstacle_geometry(ob)))
            self.obstacle_ids.append(gid)
        # other arms: their primitives are universe-attached, placements updated per cycle
        self.other_ids: list[list[int]] = []
        self._other_base = [pose_to_se3(a.base_pose) for a in scene.other_arms]
        for a_idx, _arm in enumerate(scene.other_arms):
            ids = []
            for s in robot.arm_segments:
                ids.append(gm.addGeometryObject(_geometry_object(
                    f"other{a_idx}_{s.name}", 0, 0, pin.SE3.Identity(),
                    _segment_geometry(s.radius, s.length, cfg.use_capsules))))
            self.other_ids.append(ids)
        # pairs
        excluded = set(always_in_contact_pairs(robot, cfg.use_capsules, cfg.always_in_contact_samples))
        self_pairs = [(i, j) for i in range(self.n_robot) for j in range(i + 1, self.n_robot)
                      if gm.geometryObjects[i].parentJoint != gm.geometryObjects[j].parentJoint
                      and (i, j) not in excluded]
        world_pairs = []
        for i in range(self.n_robot):
            if cfg.base_vs_obstacles or i not in base_ids:
                world_pairs += [(i, o) for o in self.obstacle_ids]
        for ids in self.other_ids:
            world_pairs += [(i, o) for i in range(self.n_robot) for o in ids]
        # cheap-first order: other arm and obstacles near the tool are the likely hits
        for i, j in world_pairs + self_pairs:
            gm.addCollisionPair(pin.CollisionPair(i, j))
        self.n_self_pairs = len(self_pairs)
        self.n_world_pairs = len(world_pairs)
        self.excluded_pairs = tuple(sorted(excluded))
        margins = np.zeros((gm.ngeoms, gm.ngeoms))
        other_geoms = {o for ids in self.other_ids for o in ids}
        for i, j in world_pairs:
            margins[i, j] = margins[j, i] = self.other_padding_m if j in other_geoms else cfg.padding_m
        for i, j in self_pairs:
            margins[i, j] = margins[j, i] = cfg.self_padding_m
        self._margins = margins
        self.geom_model = gm
        self.model = robot.model
        self.data = robot.model.createData()
        self.geom_data = gm.createData()
        self.geom_data.setSecurityMargins(gm, margins, True, True)
        self._manager: pin.TreeBroadPhaseManager_DynamicAABBTreeCollisionManager | None = None
        self._pool: pin.TreeBroadPhaseManagerPool_DynamicAABBTreeCollisionManager | None = None
        self._fast = None
        if cfg.backend == "compiled" and not exact:  # an exact world checks the real shapes: coal only
            from .collision_compiled import CompiledChecker

            # capsules are checked as capsules; with use_capsules off that is stricter than coal's cylinders
            self._fast = CompiledChecker(robot, scene, padding_m=cfg.padding_m, other_padding_m=self.other_padding_m,
                                         self_padding_m=cfg.self_padding_m, self_pairs=self_pairs,
                                         mounted=() if cfg.base_vs_obstacles else sorted(base_ids),
                                         other_kin=self._other_kin, segments=self.segments)
        for a_idx, arm in enumerate(scene.other_arms):
            self._place_other(a_idx, np.asarray(arm.q, dtype=float))

    @property
    def backend(self) -> str:
        return "compiled" if self._fast is not None else "coal"

    # -- scene updates ----------------------------------------------------------------------
    def _place_other(self, index: int, q: np.ndarray) -> None:
        kin = self._other_kin
        poses = kin.link_poses(q)
        base = self._other_base[index]
        for gid, s in zip(self.other_ids[index], kin.arm_segments):
            self.geom_model.geometryObjects[gid].placement = base * poses[s.joint_id] * s.placement
        self._manager = None  # broad-phase structures are rebuilt lazily for the new placements
        self._pool = None
        if self._fast is not None:
            self._fast.place_other(index, q)

    def set_other_arm_q(self, index: int, q: Sequence[float]) -> None:
        """Move other arm ``index`` to configuration ``q`` (6,) [rad]."""
        qa = np.asarray(q, dtype=float)
        if qa.shape != (NDOF,):
            raise ShapeError(f"other arm q: expected {NDOF} values, got shape {qa.shape}")
        self._place_other(index, qa)
        self.scene = self.scene.with_other_arm_q(index, qa)

    def other_arm_segments(self, index: int = 0) -> np.ndarray:
        """(S, 2, 3) world segment ends of other arm ``index`` [m]."""
        q = np.asarray(self.scene.other_arms[index].q, dtype=float)
        return self._other_kin.segment_points(q, self._other_base[index], arm_only=True)

    # -- checks -----------------------------------------------------------------------------
    def is_valid(self, q: np.ndarray) -> bool:
        """True when ``q`` (6,) is within limits and collision-free. Counts one check."""
        if not self.robot.within_limits(q):
            self.counter.states += 1
            return False
        return not self.collides(q)

    def collides(self, q: np.ndarray) -> bool:
        """True when ``q`` (6,) is in collision (broad phase, stops at the first pair); no
        limit check (the planner samples inside its bounds). Counts one check."""
        self.counter.states += 1
        if self._fast is not None:
            return self._fast.collides(np.asarray(q, dtype=float))
        if self._manager is None:
            self._manager = pin.TreeBroadPhaseManager_DynamicAABBTreeCollisionManager(
                self.model, self.geom_model, self.geom_data)
        return pin.computeCollisions(self.model, self.data, self._manager, np.asarray(q, dtype=float), True)

    def collides_fn(self):
        """``collides`` as one function of a (6,) float64 array, for the planner's per-state
        callback: with the compiled backend the kernel itself (no wrapper layers), counting."""
        if self._fast is None:
            return self.collides
        from .collision_kernels import collides_one

        F, I, counter = self._fast.F, self._fast.I, self.counter  # F is updated in place as the arms move

        def collides(q: np.ndarray) -> bool:
            counter.states += 1
            return collides_one(q, F, I)

        return collides

    def is_valid_exhaustive(self, q: np.ndarray) -> bool:
        """Same answer as :meth:`is_valid`, every pair narrow-phase checked (no broad phase);
        the reference the tests compare the broad phase against."""
        self.counter.states += 1
        if not self.robot.within_limits(q):
            return False
        return not pin.computeCollisions(self.model, self.data, self.geom_model, self.geom_data,
                                         np.asarray(q, dtype=float), True)

    def _ensure_pool(self) -> pin.TreeBroadPhaseManagerPool_DynamicAABBTreeCollisionManager:
        if self._pool is None:
            self._pool = pin.TreeBroadPhaseManagerPool_DynamicAABBTreeCollisionManager(
                self.model, self.geom_model, max(1, self.batch_threads))
            for gd in self._pool.getGeometryDatas():
                gd.setSecurityMargins(self.geom_model, self._margins, True, True)
        return self._pool

    def collisions_batch(self, qs: np.ndarray, stop_at_first: bool = False) -> np.ndarray:
        """(B, 6) -> (B,) True where in collision (pooled, C++ loop). With ``stop_at_first`` the
        batch stops at its first colliding state; later entries are then unspecified. Counts the
        states actually checked (up to and including the first collision)."""
        qs = np.asarray(qs, dtype=float)
        if qs.ndim != 2 or qs.shape[1] != NDOF:
            raise ShapeError(f"expected (B, {NDOF}) configurations, got shape {qs.shape}")
        if len(qs) == 0:
            return np.zeros(0, dtype=bool)
        if self._fast is not None:
            res, n = self._fast.collisions(qs, stop_at_first)
            self.counter.states += n
            return res
        res = np.asarray(pin.computeCollisionsInParallel(self.batch_threads, self._ensure_pool(),
                                                         np.asfortranarray(qs.T), True, stop_at_first), dtype=bool)
        if stop_at_first and res.any():
            self.counter.states += int(np.argmax(res)) + 1
        else:
            self.counter.states += len(qs)
        return res

    def valid_batch(self, qs: np.ndarray) -> np.ndarray:
        """(B, 6) -> (B,) True where within limits and collision-free."""
        qs = np.asarray(qs, dtype=float)
        ok = np.all((qs >= self.robot.lower - 1e-9) & (qs <= self.robot.upper + 1e-9), axis=-1)  # (B,)
        return ok & ~self.collisions_batch(qs)

    def motion_states(self, q0: np.ndarray, q1: np.ndarray, resolution_rad: float) -> np.ndarray:
        """States checked on the straight joint-space edge q0 -> q1 (start excluded, end included),
        at most ``resolution_rad`` apart (L2), in van der Corput order so a blocked edge is found
        early. (n, 6)."""
        q0 = np.asarray(q0, dtype=float)
        q1 = np.asarray(q1, dtype=float)
        n = max(1, int(np.ceil(np.linalg.norm(q1 - q0) / resolution_rad)))
        return q0 + np.outer(_vdc_order(n) / n, q1 - q0)

    def motion_valid(self, q0: np.ndarray, q1: np.ndarray, resolution_rad: float) -> bool:
        """True when every state on the edge q0 -> q1 (start excluded) is valid. Batched."""
        self.counter.motions += 1
        if self._fast is not None:
            ok, n = self._fast.motion(np.asarray(q0, dtype=float), np.asarray(q1, dtype=float), resolution_rad)
            self.counter.states += n
            return ok
        states = self.motion_states(q0, q1, resolution_rad)
        if not (self.robot.within_limits(states[0]) and self.robot.within_limits(q1)):
            return False
        return not self.collisions_batch(states, stop_at_first=True).any()

    def skip_vertices_compiled(self, path: np.ndarray, resolution_rad: float) -> np.ndarray | None:
        """Compiled backend: the indices of ``path`` (N, 6) that greedy vertex skipping keeps
        (:func:`pls_planner.planning.skip_vertices`), every edge check in one compiled pass;
        counts its checks. None with the coal backend."""
        if self._fast is None:
            return None
        keep, checks, motions = self._fast.skip_vertices(np.asarray(path, dtype=float), resolution_rad)
        self.counter.states += checks
        self.counter.motions += motions
        return keep

    def path_valid(self, path: np.ndarray, resolution_rad: float) -> bool:
        """Every state and edge of ``path`` (N, 6)."""
        path = np.asarray(path, dtype=float)
        if not self.is_valid(path[0]):
            return False
        return all(self.motion_valid(a, b, resolution_rad) for a, b in zip(path[:-1], path[1:]))

    def colliding_pairs(self, q: np.ndarray) -> list[tuple[str, str]]:
        """Names of the pairs in collision at ``q`` (for messages and tests)."""
        pin.computeCollisions(self.model, self.data, self.geom_model, self.geom_data, np.asarray(q, dtype=float), False)
        out = []
        for k, res in enumerate(self.geom_data.collisionResults):
            if res.isCollision():
                p = self.geom_model.collisionPairs[k]
                out.append((self.geom_model.geometryObjects[p.first].name, self.geom_model.geometryObjects[p.second].name))
        return out

    def clearance(self, q: np.ndarray) -> float:
        """Smallest distance [m] between the robot and obstacles or other arms at ``q`` (padding
        not subtracted); inf when the scene is empty."""
        pin.forwardKinematics(self.model, self.data, np.asarray(q, dtype=float))
        pin.updateGeometryPlacements(self.model, self.data, self.geom_model, self.geom_data)
        best = np.inf
        req = coal.DistanceRequest()
        for k in range(self.n_world_pairs):
            p = self.geom_model.collisionPairs[k]
            g1, g2 = self.geom_model.geometryObjects[p.first], self.geom_model.geometryObjects[p.second]
            res = coal.DistanceResult()
            d = coal.distance(g1.geometry, self.geom_data.oMg[p.first], g2.geometry, self.geom_data.oMg[p.second], req, res)
            best = min(best, d)
        return float(best)


@functools.lru_cache(maxsize=64)
def _vdc_order(n: int) -> np.ndarray:
    """Indices 1..n reordered: end first, then bisection (van der Corput) order."""
    order = [n]
    seen = {n}
    k = 1
    while len(order) < n:
        k *= 2
        for i in range(1, k, 2):
            idx = int(round(i * n / k))
            if 1 <= idx < n and idx not in seen:
                seen.add(idx)
                order.append(idx)
        if k > 4 * n:
            order += [i for i in range(1, n) if i not in seen]
            break
    return np.array(order, dtype=float)


@dataclass(frozen=True)
class Validity:
    ok: bool
    reason: str = ""


def validate_problem(world: CollisionWorld, problem: Problem) -> Validity:
    """Start and goal inside the limits and collision-free in ``world`` (built for the problem's
    scene)."""
    for key in ("start", "goal"):
        q = np.asarray(getattr(problem, key), dtype=float)
        if not world.robot.within_limits(q):
            return Validity(False, f"problem {problem.id!r}: field {key!r}: outside the joint limits")
        if not world.is_valid(q):
            pairs = world.colliding_pairs(q)
            what = ", ".join(f"{a}-{b}" for a, b in pairs[:3])
            return Validity(False, f"problem {problem.id!r}: field {key!r}: in collision ({what})")
    return Validity(True)

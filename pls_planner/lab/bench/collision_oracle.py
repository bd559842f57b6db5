"""The compiled collision backend against coal, its reference: on uniform states and on states
near the collision boundary (of either checker), per scene family and on problem files.

A state that the compiled checker calls free and coal calls colliding is a *miss* (must be 0);
one that the compiled checker calls colliding and coal free is *stricter*. For the stricter
states the coal distance to the nearest obstacle or link tells by how much (their clearance
beyond the padding).
"""

from __future__ import annotations

import logging
import time
import zlib
from dataclasses import dataclass, field, replace
from typing import Iterable

import numpy as np

from ...collision import CollisionWorld
from ...config import CollisionConfig
from ...robot import Robot
from ...scene import Scene
from ..data.scene_families import DETOUR_KINDS, FAMILIES, REACH_FAMILY, detour_scene, make_scene, reach_scene

log = logging.getLogger(__name__)

ORACLE_FAMILIES = FAMILIES + (REACH_FAMILY,) + tuple(f"detour/{k}" for k in DETOUR_KINDS)


def family_scene(family: str, rng: np.random.Generator, robot: Robot) -> Scene:
    if family == REACH_FAMILY:
        return reach_scene(rng, robot)[0]
    if family.startswith("detour/"):
        return detour_scene(rng, robot, family.split("/", 1)[1])[0]
    return make_scene(family, rng, robot)


def near_contact_states(collides, rng: np.random.Generator, n: int, lower: np.ndarray, upper: np.ndarray,
                        steps: int = 16, jitter_rad: float = 1e-3) -> np.ndarray:
    """About ``n`` states near the boundary of ``collides`` ((B, 6) -> (B,) bool): pairs of
    uniform states, one free and one colliding, bisected ``steps`` times; both ends of each
    bracket, plus the bracket's middle moved by up to ``jitter_rad`` per joint."""
    out, have = [], 0
    for _ in range(50):
        if have >= n:
            break
        m = max(64, n)
        a = rng.uniform(lower, upper, (m, len(lower)))
        b = rng.uniform(lower, upper, (m, len(lower)))
        ca, cb = collides(a), collides(b)
        k = ca != cb
        if not k.any():  # every state on one side (say, a self padding that no state clears)
            continue
        lo = np.where(ca[k, None], b[k], a[k])  # free end
        hi = np.where(ca[k, None], a[k], b[k])  # colliding end
        for _ in range(steps):
            mid = 0.5 * (lo + hi)
            c = collides(mid)
            hi[c] = mid[c]
            lo[~c] = mid[~c]
        mid = 0.5 * (lo + hi) + rng.uniform(-jitter_rad, jitter_rad, lo.shape)
        pts = np.concatenate([lo, hi, np.clip(mid, lower, upper)])
        out.append(pts)
        have += len(pts)
    return np.concatenate(out)[:n] if out else np.zeros((0, len(lower)))


@dataclass
class OracleTally:
    states: int = 0
    coal_colliding: int = 0
    compiled_colliding: int = 0
    misses: int = 0  # compiled free, coal colliding
    stricter: int = 0  # compiled colliding, coal free
    stricter_clearance_m: list[float] = field(default_factory=list)  # sample of coal clearances of stricter states
    coal_s: float = 0.0
    compiled_s: float = 0.0
    miss_states: list[list[float]] = field(default_factory=list)

    def add(self, other: "OracleTally") -> None:
        for k in ("states", "coal_colliding", "compiled_colliding", "misses", "stricter"):
            setattr(self, k, getattr(self, k) + getattr(other, k))
        self.coal_s += other.coal_s
        self.compiled_s += other.compiled_s
        self.stricter_clearance_m += other.stricter_clearance_m
        self.miss_states += other.miss_states[:10]

    def to_json(self) -> dict:
        cl = np.asarray(self.stricter_clearance_m, dtype=float)
        return {"states": self.states, "coal_colliding": self.coal_colliding,
                "compiled_colliding": self.compiled_colliding, "misses": self.misses, "stricter": self.stricter,
                "stricter_fraction": self.stricter / max(1, self.states),
                "stricter_of_coal_free": self.stricter / max(1, self.states - self.coal_colliding),
                "stricter_clearance_max_m": float(cl.max()) if cl.size else 0.0,
                "stricter_clearance_median_m": float(np.median(cl)) if cl.size else 0.0,
                "coal_us_per_state": 1e6 * self.coal_s / max(1, self.states),
                "compiled_us_per_state": 1e6 * self.compiled_s / max(1, self.states),
                "miss_states": self.miss_states[:10]}


def _self_gap_m(world: CollisionWorld, q: np.ndarray) -> float:
    """Smallest coal distance between checked self pairs at ``q`` minus the self padding."""
    import coal
    import pinocchio as pin

    pin.forwardKinematics(world.model, world.data, q)
    pin.updateGeometryPlacements(world.model, world.data, world.geom_model, world.geom_data)
    best = np.inf
    req = coal.DistanceRequest()
    gm = world.geom_model
    for k in range(world.n_world_pairs, len(gm.collisionPairs)):
        p = gm.collisionPairs[k]
        d = coal.distance(gm.geometryObjects[p.first].geometry, world.geom_data.oMg[p.first],
                          gm.geometryObjects[p.second].geometry, world.geom_data.oMg[p.second], req, coal.DistanceResult())
        best = min(best, d)
    return float(best - world.cfg.self_padding_m)


def compare_states(ref: CollisionWorld, fast: CollisionWorld, qs: np.ndarray, clearance_samples: int = 50
                   ) -> OracleTally:
    """Both backends on ``qs`` (B, 6)."""
    t0 = time.perf_counter()
    c = ref.collisions_batch(qs)
    t1 = time.perf_counter()
    f = fast.collisions_batch(qs)
    t2 = time.perf_counter()
    miss = ~f & c
    strict = f & ~c
    tally = OracleTally(len(qs), int(c.sum()), int(f.sum()), int(miss.sum()), int(strict.sum()),
                        coal_s=t1 - t0, compiled_s=t2 - t1, miss_states=qs[miss][:10].tolist())
    pad = ref.cfg.padding_m
    for q in qs[strict][:clearance_samples]:
        gap_world = ref.clearance(q) - min(pad, ref.other_padding_m)
        tally.stricter_clearance_m.append(float(min(gap_world, _self_gap_m(ref, q))))
    return tally


def oracle_scene(robot: Robot, scene: Scene, cfg: CollisionConfig, n_uniform: int, n_near: int,
                 rng: np.random.Generator, clearance_samples: int = 50) -> OracleTally:
    """Uniform states, and states near coal's and near the compiled checker's boundary."""
    ref = CollisionWorld(robot, scene, replace(cfg, backend="coal"))
    fast = CollisionWorld(robot, scene, replace(cfg, backend="compiled"))
    tally = compare_states(ref, fast, rng.uniform(robot.lower, robot.upper, (n_uniform, 6)), clearance_samples)
    if n_near:  # a quarter near coal's boundary, the rest near the compiled one (cheaper to find)
        for w, n in ((ref, n_near // 4), (fast, n_near - n_near // 4)):
            qs = near_contact_states(w.collisions_batch, rng, n, robot.lower, robot.upper)
            tally.add(compare_states(ref, fast, qs, clearance_samples))
    return tally


def oracle_families(robot: Robot, cfg: CollisionConfig, states_per_family: int, families: Iterable[str] = ORACLE_FAMILIES,
                    scenes_per_family: int = 4, near_fraction: float = 0.5, seed: int = 0,
                    clearance_samples: int = 20) -> dict[str, OracleTally]:
    """``states_per_family`` states (``near_fraction`` of them near a boundary) over
    ``scenes_per_family`` seeded scenes of each family."""
    out = {}
    for fam in families:
        rng = np.random.default_rng([seed, zlib.crc32(fam.encode())])
        total = OracleTally()
        per = max(1, states_per_family // scenes_per_family)
        n_near = int(per * near_fraction)
        for _ in range(scenes_per_family):
            total.add(oracle_scene(robot, family_scene(fam, rng, robot), cfg, per - n_near, n_near, rng,
                                   clearance_samples))
        out[fam] = total
        log.info("%s: %s", fam, {k: v for k, v in total.to_json().items() if k != "miss_states"})
    return out


def oracle_problems(robot: Robot, cfg: CollisionConfig, problems, states: int, near_fraction: float = 0.5,
                    seed: int = 0, clearance_samples: int = 20) -> OracleTally:
    """``states`` states spread over the scenes of ``problems``, plus every problem's start and goal."""
    problems = list(problems)
    rng = np.random.default_rng(seed)
    total = OracleTally()
    per = max(1, states // max(1, len(problems)))
    n_near = int(per * near_fraction)
    for prob in problems:
        total.add(oracle_scene(robot, prob.scene, cfg, per - n_near, n_near, rng, clearance_samples))
        ref = CollisionWorld(robot, prob.scene, replace(cfg, backend="coal"))
        fast = CollisionWorld(robot, prob.scene, replace(cfg, backend="compiled"))
        total.add(compare_states(ref, fast, np.array([prob.start, prob.goal], dtype=float), clearance_samples))
    return total


def format_oracle(rows: dict[str, dict]) -> str:
    lines = [f"{'scene family / set':24s} {'states':>9s} {'coal hit':>8s} {'misses':>6s} {'stricter':>8s} "
             f"{'of free':>8s} {'gap max':>8s} {'gap med':>8s} {'coal us':>7s} {'comp us':>7s}"]
    for name, r in rows.items():
        lines.append(f"{name:24s} {r['states']:9d} {100 * r['coal_colliding'] / max(1, r['states']):7.1f}% "
                     f"{r['misses']:6d} {r['stricter']:8d} {100 * r['stricter_of_coal_free']:7.3f}% "
                     f"{1e3 * r['stricter_clearance_max_m']:6.2f}mm {1e3 * r['stricter_clearance_median_m']:6.3f}mm "
                     f"{r['coal_us_per_state']:7.2f} {r['compiled_us_per_state']:7.3f}")
    lines.append("misses: compiled free, coal colliding (must be 0); stricter: compiled colliding, coal free; "
                 "gap: coal's clearance beyond the padding of the stricter states (how much stricter)")
    return "\n".join(lines)

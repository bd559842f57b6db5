"""Scenes and planning problems as plain dataclasses; the problem JSON Lines reader and writer.

Format (one problem per line; metres, radians, quaternions x, y, z, w, robot base frame)::

    {"id": "p1",
     "scene": {"obstacles": [{"type": "box", "size": [sx, sy, sz], "pose": [x, y, z, qx, qy, qz, qw]},
                             {"type": "sphere", "radius": r, "pose": [...]},
                             {"type": "cylinder", "radius": r, "length": l, "pose": [...]},
                             {"type": "capsule", "radius": r, "length": l, "pose": [...]}],
               "other_arms": [{"base_pose": [...], "q": [q1, ..., q6]}]},
     "start": [q1, ..., q6], "goal": [q1, ..., q6]}

Unknown keys are ignored. Structural errors raise :class:`ProblemError` naming id and field;
collision checks of start and goal live in :mod:`pls_planner.collision`.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Iterator, Sequence

from .errors import ConfigError, ProblemError

OBSTACLE_TYPES = ("box", "sphere", "cylinder", "capsule")
IDENTITY_POSE = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0)
TWO_PI = 2 * math.pi


@dataclass(frozen=True)
class Obstacle:
    """A static primitive. ``size`` (3,) box edge lengths [m]; ``radius``/``length`` [m]
    for sphere, cylinder (along local z) and capsule (segment length along local z)."""

    type: str
    pose: tuple[float, ...] = IDENTITY_POSE
    size: tuple[float, ...] = ()
    radius: float = 0.0
    length: float = 0.0

    def to_json(self) -> dict[str, Any]:
        d: dict[str, Any] = {"type": self.type}
        if self.type == "box":
            d["size"] = list(self.size)
        else:
            d["radius"] = self.radius
            if self.type in ("cylinder", "capsule"):
                d["length"] = self.length
        d["pose"] = list(self.pose)
        return d


@dataclass(frozen=True)
class OtherArm:
    """Another UR10e: its base pose in our base frame and its joint configuration [rad]."""

    base_pose: tuple[float, ...] = IDENTITY_POSE
    q: tuple[float, ...] = (0.0,) * 6

    def to_json(self) -> dict[str, Any]:
        return {"base_pose": list(self.base_pose), "q": list(self.q)}


@dataclass(frozen=True)
class Scene:
    obstacles: tuple[Obstacle, ...] = ()
    other_arms: tuple[OtherArm, ...] = ()

    def to_json(self) -> dict[str, Any]:
        return {"obstacles": [o.to_json() for o in self.obstacles],
                "other_arms": [a.to_json() for a in self.other_arms]}

    def with_other_arm_q(self, index: int, q: Sequence[float]) -> "Scene":
        arms = list(self.other_arms)
        arms[index] = OtherArm(arms[index].base_pose, tuple(float(v) for v in q))
        return Scene(self.obstacles, tuple(arms))


@dataclass(frozen=True)
class Problem:
    id: str
    scene: Scene
    start: tuple[float, ...]
    goal: tuple[float, ...]
    meta: dict[str, Any] = field(default_factory=dict, compare=False)

    def to_json(self) -> dict[str, Any]:
        d = {"id": self.id, "scene": self.scene.to_json(), "start": list(self.start), "goal": list(self.goal)}
        if self.meta:
            d["meta"] = self.meta
        return d


# -- parsing ------------------------------------------------------------------------------
def _floats(pid: str, where: str, value: Any, n: int | None) -> tuple[float, ...]:
    if not isinstance(value, (list, tuple)):
        raise ProblemError(pid, where, f"expected a list of numbers, got {type(value).__name__}")
    if n is not None and len(value) != n:
        raise ProblemError(pid, where, f"expected {n} numbers, got {len(value)}")
    out = []
    for v in value:
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise ProblemError(pid, where, f"expected numbers, got {v!r}")
        if not math.isfinite(v):
            raise ProblemError(pid, where, f"must be finite, got {v!r}")
        out.append(float(v))
    return tuple(out)


def _positive(pid: str, where: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
        raise ProblemError(pid, where, f"expected a positive number, got {value!r}")
    return float(value)


def _pose(pid: str, where: str, value: Any) -> tuple[float, ...]:
    p = _floats(pid, where, value, 7)
    if math.sqrt(sum(v * v for v in p[3:])) < 1e-9:
        raise ProblemError(pid, where, "quaternion has zero norm")
    return p


def parse_obstacle(pid: str, where: str, d: Any) -> Obstacle:
    if not isinstance(d, dict):
        raise ProblemError(pid, where, "expected an object")
    kind = d.get("type")
    if kind not in OBSTACLE_TYPES:
        raise ProblemError(pid, f"{where}.type", f"unknown obstacle type {kind!r}; known: {list(OBSTACLE_TYPES)}")
    pose = _pose(pid, f"{where}.pose", d.get("pose", list(IDENTITY_POSE)))
    if kind == "box":
        size = _floats(pid, f"{where}.size", d.get("size"), 3)
        if min(size) <= 0:
            raise ProblemError(pid, f"{where}.size", f"edge lengths must be positive, got {list(size)}")
        return Obstacle("box", pose, size=size)
    radius = _positive(pid, f"{where}.radius", d.get("radius"))
    length = 0.0
    if kind in ("cylinder", "capsule"):
        length = _positive(pid, f"{where}.length", d.get("length"))
    return Obstacle(kind, pose, radius=radius, length=length)


def _joints(pid: str, where: str, value: Any, limit: float = TWO_PI) -> tuple[float, ...]:
    q = _floats(pid, where, value, 6)
    for j, v in enumerate(q):
        if abs(v) > limit + 1e-9:
            raise ProblemError(pid, f"{where}[{j}]", f"{v:.4f} rad is outside the joint limits [-2pi, 2pi]")
    return q


def parse_scene(pid: str, d: Any) -> Scene:
    if d is None:
        return Scene()
    if not isinstance(d, dict):
        raise ProblemError(pid, "scene", "expected an object")
    obstacles = d.get("obstacles", []) or []
    arms = d.get("other_arms", []) or []
    if not isinstance(obstacles, list):
        raise ProblemError(pid, "scene.obstacles", "expected a list")
    if not isinstance(arms, list):
        raise ProblemError(pid, "scene.other_arms", "expected a list")
    obs = tuple(parse_obstacle(pid, f"scene.obstacles[{i}]", o) for i, o in enumerate(obstacles))
    other = []
    for i, a in enumerate(arms):
        where = f"scene.other_arms[{i}]"
        if not isinstance(a, dict):
            raise ProblemError(pid, where, "expected an object")
        other.append(OtherArm(_pose(pid, f"{where}.base_pose", a.get("base_pose", list(IDENTITY_POSE))),
                              _joints(pid, f"{where}.q", a.get("q"))))
    return Scene(obs, tuple(other))


def parse_problem(d: Any, fallback_id: str = "?") -> Problem:
    if not isinstance(d, dict):
        raise ProblemError(fallback_id, "<record>", "expected a JSON object")
    pid = d.get("id", fallback_id)
    if not isinstance(pid, (str, int)) or isinstance(pid, bool):
        raise ProblemError(fallback_id, "id", f"expected a string, got {pid!r}")
    pid = str(pid)
    for key in ("start", "goal"):
        if key not in d:
            raise ProblemError(pid, key, "missing")
    scene = parse_scene(pid, d.get("scene"))
    meta = d.get("meta") if isinstance(d.get("meta"), dict) else {}
    return Problem(pid, scene, _joints(pid, "start", d["start"]), _joints(pid, "goal", d["goal"]), meta)


@dataclass(frozen=True)
class RecordError:
    """A record that could not be read: where it is and why."""

    path: str
    line: int
    problem_id: str
    reason: str

    def __str__(self) -> str:
        return f"{self.path}:{self.line}: {self.reason}"


def iter_problems(path: str | Path) -> Iterator[Problem | RecordError]:
    """Yield each line's :class:`Problem`, or a :class:`RecordError` for a bad line (truncated
    JSON, wrong fields); the other lines are still read."""
    p = Path(path)
    with p.open("r", encoding="utf-8", errors="replace") as fh:
        for lineno, line in enumerate(fh, start=1):
            if not line.strip():
                continue
            try:
                record = json.loads(line)
            except json.JSONDecodeError as exc:
                yield RecordError(str(p), lineno, f"line {lineno}", f"not valid JSON ({exc.msg} at column {exc.colno})")
                continue
            except (RecursionError, ValueError) as exc:  # nested too deep, a number too long to convert
                yield RecordError(str(p), lineno, f"line {lineno}", f"not readable JSON ({type(exc).__name__}: {exc})")
                continue
            try:
                yield parse_problem(record, fallback_id=f"line {lineno}")
            except ProblemError as exc:
                yield RecordError(str(p), lineno, exc.problem_id, str(exc))


def load_problems(path: str | Path) -> tuple[list[Problem], list[RecordError]]:
    problems, errors = [], []
    for item in iter_problems(path):
        (errors if isinstance(item, RecordError) else problems).append(item)
    return problems, errors


def write_problems(path: str | Path, problems: Iterable[Problem]) -> None:
    with Path(path).open("w", encoding="utf-8") as fh:
        for prob in problems:
            fh.write(json.dumps(prob.to_json(), separators=(",", ":")) + "\n")


@dataclass(frozen=True)
class AttachedObject:
    """A tool or payload fixed on a link of the arm: ``shape`` (an :class:`Obstacle`: box,
    sphere, cylinder or capsule) with its pose in the frame of ``link`` (tool0, a gripper link...)."""

    name: str
    link: str
    shape: Obstacle

    def to_json(self) -> dict:
        return {"name": self.name, "link": self.link, **self.shape.to_json()}


def parse_attached(where: str, text_or_dict) -> AttachedObject:
    """One attached object from its JSON text (or dict): ``{"name": "gripper_box", "link":
    "tool0", "type": "box", "size": [sx, sy, sz], "pose": [x, y, z, qx, qy, qz, qw]}`` (the
    obstacle format of :mod:`pls_planner.scene`, pose in the link's frame). Raises ConfigError."""
    try:
        d = json.loads(text_or_dict) if isinstance(text_or_dict, str) else text_or_dict
    except json.JSONDecodeError as exc:
        raise ConfigError(f"{where}: not JSON: {exc}") from exc
    if not isinstance(d, dict):
        raise ConfigError(f"{where}: expected a JSON object")
    link = d.get("link")
    if not isinstance(link, str) or not link:
        raise ConfigError(f"{where}.link: expected a link name, got {link!r}")
    try:
        shape = parse_obstacle("attached", where, d)
    except ProblemError as exc:
        raise ConfigError(str(exc)) from exc
    name = d.get("name", "")
    return AttachedObject(str(name) if name else f"attached_{shape.type}", link, shape)

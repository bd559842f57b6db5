"""Static obstacles from a scene file or from JSON entries, as the node's parameters give them.

A scene file is a problem file (JSON Lines, :func:`pls_planner.scene.load_problems`): the scene
of one of its records holds the obstacles. Entries are JSON objects in the problem file's
obstacle format (robot base frame).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Sequence

from .errors import ConfigError, ProblemError
from .scene import Obstacle, load_problems, parse_obstacle

__all__ = ["static_obstacles", "check_obstacle_entries"]


def check_obstacle_entries(entries: Sequence[str]) -> str | None:
    """None when every non-empty entry is a JSON obstacle; else why not."""
    for i, s in enumerate(entries):
        if not s.strip():
            continue
        try:
            parse_obstacle("node.obstacles", f"[{i}]", json.loads(s))
        except json.JSONDecodeError as exc:
            return f"entry {i} is not JSON: {exc.msg}"
        except ProblemError as exc:
            return exc.reason if exc.reason else str(exc)
    return None


def static_obstacles(scene_file: str, scene_id: str, entries: Sequence[str], where: str = "node"
                     ) -> tuple[Obstacle, ...]:
    """The scene of ``scene_file`` (record ``scene_id``, or the first), else the JSON
    ``entries``. ``where``: the parameter section named in errors. Raises ConfigError."""
    if scene_file:
        problems, errors = load_problems(scene_file) if Path(scene_file).is_file() else ([], [])
        if not problems and not errors:
            raise ConfigError(f"{where}.scene_file: no problems in {scene_file!r}")
        for p in problems:
            if not scene_id or p.id == scene_id:
                return p.scene.obstacles
        raise ConfigError(f"{where}.scene_file: no readable record {scene_id!r} in {scene_file!r}"
                          + (f" ({errors[0]})" if errors else ""))
    out = []
    for i, s in enumerate(entries):
        if not s.strip():
            continue
        try:
            out.append(parse_obstacle(f"{where}.obstacles", f"[{i}]", json.loads(s)))
        except (json.JSONDecodeError, ProblemError) as exc:
            raise ConfigError(f"{where}.obstacles[{i}]: {exc}") from exc
    return tuple(out)

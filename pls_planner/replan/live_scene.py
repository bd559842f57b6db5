"""The live collision scene, without ROS: obstacles added, moved and deleted at run time beside
the static ones.

The node converts each ``~/obstacles`` MarkerArray into :class:`SceneEdit` (``pls_msgs_py.scene``)
and submits them; the next cycle applies them (:func:`~.cycle_steps.apply_scene`): the collision worlds are
rebuilt with the static and live obstacles (the PLS model encodes the scene of the world it plans
in, so its encoding follows), and the running segment is checked against the new scene at once;
when that segment is blocked the arm is held and the cycle plans anew.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass
from enum import StrEnum
from ..scene import Obstacle

__all__ = ["EditKind", "SceneEdit", "LiveScene"]


class EditKind(StrEnum):
    """``add``: add or replace the obstacle of (ns, id); ``delete``: remove it; ``delete_all``:
    remove every live obstacle (of ``ns`` when it is not empty)."""

    ADD = "add"
    DELETE = "delete"
    DELETE_ALL = "delete_all"


@dataclass(frozen=True)
class SceneEdit:
    kind: EditKind
    ns: str = ""
    id: int = 0
    obstacle: Obstacle | None = None


class LiveScene:
    """The static obstacles and the live ones by (ns, id). Edits are submitted from any thread
    and applied by the cycle; :attr:`version` counts the applied changes. Thread-safe."""

    def __init__(self, static: tuple[Obstacle, ...] = ()):
        self.static = tuple(static)
        self._live: dict[tuple[str, int], Obstacle] = {}
        self._pending: list[SceneEdit] = []
        self._lock = threading.Lock()
        self.version = 0

    def submit(self, edits: list[SceneEdit]) -> None:
        with self._lock:
            self._pending.extend(edits)

    def take(self) -> list[SceneEdit]:
        with self._lock:
            edits, self._pending = self._pending, []
        return edits

    def apply(self, edits: list[SceneEdit]) -> bool:
        """Apply ``edits`` in order; True when the obstacles changed."""
        with self._lock:
            before = dict(self._live)
            for e in edits:
                key = (e.ns, int(e.id))
                if e.kind == EditKind.ADD and e.obstacle is not None:
                    self._live[key] = e.obstacle
                elif e.kind == EditKind.DELETE:
                    self._live.pop(key, None)
                elif e.kind == EditKind.DELETE_ALL:
                    for k in [k for k in self._live if not e.ns or k[0] == e.ns]:
                        del self._live[k]
            changed = self._live != before
            if changed:
                self.version += 1
            return changed

    def live(self) -> dict[tuple[str, int], Obstacle]:
        with self._lock:
            return dict(self._live)

    def obstacles(self) -> tuple[Obstacle, ...]:
        """The static obstacles, then the live ones (in the order they were first added)."""
        with self._lock:
            return self.static + tuple(self._live.values())

"""pls_planner: Planning with Learned Subgoals (PLS) for a UR10e beside a moving arm.

The Python API is the front door, :class:`Planner` (:mod:`pls_planner.planner`)::

    planner = pls_planner.Planner.from_config(path_or_mapping)
    result = planner.plan(start, goal, scene)      # -> PlannerResult, result.status: PlannerStatus

The core (everything in this package outside ``pls_planner.ros`` and ``pls_planner.lab.bench.ros``)
never imports rclpy. Importing this package loads nothing heavy: the names below load on first use.
"""

__version__ = "0.1.0"

_LAZY = {"Planner": "planner", "PlannerResult": "planner", "PlannerStatus": "planner", "load_config": "config",
         "PlsConfig": "config", "Robot": "robot", "Scene": "scene", "Obstacle": "scene", "OtherArm": "scene"}
__all__ = sorted(_LAZY)


def __getattr__(name: str):
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
    raise AttributeError(f"module 'pls_planner' has no attribute {name!r}")

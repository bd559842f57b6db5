"""Typed exceptions for broken contracts.

Expected failures (a planner timeout, no valid subgoal, an unreachable pose) are results, not
exceptions: see the ``status`` fields of the result dataclasses.
"""

from __future__ import annotations


class PlsError(Exception):
    """Base class of every error this package raises on purpose."""


class ShapeError(PlsError, ValueError):
    """An array has the wrong shape or length."""


class NonFiniteError(PlsError, ValueError):
    """An input holds NaN or infinity."""


class JointLimitError(PlsError, ValueError):
    """A joint configuration lies outside the robot's position limits."""


class UnknownJointError(PlsError, KeyError):
    """A joint name is not one of the robot's joints."""

    def __str__(self) -> str:  # KeyError quotes its message; keep the sentence readable
        return str(self.args[0]) if self.args else ""


class ModelFileError(PlsError, FileNotFoundError):
    """A robot, model or config file is missing, corrupt or for another robot."""


class ConfigError(PlsError, ValueError):
    """A configuration value is unknown, out of range or of the wrong type."""


class ProblemError(PlsError, ValueError):
    """A planning problem record is malformed; names the problem id and the field."""

    def __init__(self, problem_id: str, field: str, reason: str):
        self.problem_id = problem_id
        self.field = field
        self.reason = reason
        super().__init__(f"problem {problem_id!r}: field {field!r}: {reason}")


class FrameError(PlsError, ValueError):
    """A stamped message or a goal is expressed in a frame other than the ones accepted."""

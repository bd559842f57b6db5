"""Typed errors of the message adapters, derived from :mod:`pls_planner.errors`."""

from __future__ import annotations

from pls_planner.errors import FrameError, NonFiniteError, PlsError, ShapeError, UnknownJointError

__all__ = ["FrameError", "MessageError", "NonFiniteError", "ShapeError", "UnknownJointError"]


class MessageError(PlsError, ValueError):
    """A message is malformed (inconsistent array lengths, a zero quaternion, ...)."""

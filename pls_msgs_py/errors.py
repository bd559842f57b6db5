"""Typed errors of the message adapters, derived from :mod:`pls_planner.errors`."""

from __future__ import annotations

from pls_planner.errors import NonFiniteError, PlsError, ShapeError, UnknownJointError

__all__ = ["FrameError", "MessageError", "NonFiniteError", "ShapeError", "UnknownJointError"]


class FrameError(PlsError, ValueError):
    """A stamped message is expressed in a frame other than the one required."""


class MessageError(PlsError, ValueError):
    """A message is malformed (inconsistent array lengths, a zero quaternion, ...)."""

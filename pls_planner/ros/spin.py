"""Start, spin and shut down one rclpy node (shared by the planner node and the simulators)."""

from __future__ import annotations

import sys

import rclpy
from rclpy.exceptions import NameValidationException, ParameterException
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy

from ..errors import PlsError

# what a bad configuration raises while the node is built: our typed errors, rclpy's parameter
# type/range and name checks, an unreadable file
BAD_CONFIG = (PlsError, ParameterException, NameValidationException, OSError)


def spin_node(factory, num_threads: int = 2, args: list[str] | None = None, name: str = "") -> int:
    """rclpy.init, build the node, spin it on a MultiThreadedExecutor, shut down cleanly (as
    Jazzy's demo nodes do). Returns 2 when the arguments, the parameters or the model files
    make the node impossible to build (one FATAL line says why, no traceback)."""
    logger_name = name or getattr(factory, "__name__", "pls")
    try:
        rclpy.init(args=sys.argv if args is None else args)
    except _rclpy.RCLError as exc:  # e.g. a --params-file that cannot be read or parsed
        rclpy.logging.get_logger(logger_name).fatal(f"cannot start: {str(exc).splitlines()[0]}")
        return 2
    node = None
    try:
        node = factory()
        executor = MultiThreadedExecutor(num_threads=num_threads)
        executor.add_node(node)
        try:
            executor.spin()
        finally:
            executor.shutdown()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except BAD_CONFIG as exc:
        if node is None:
            rclpy.logging.get_logger(logger_name).fatal(str(exc).replace("\n", " "))
            return 2
        raise
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0

"""Start, spin and shut down one rclpy node (shared by the planner node and the simulators).

Every node spins on one Python thread by default (``single``: rclpy's SingleThreadedExecutor).
Several executor threads in one Python process hand the GIL to each other thousands of times a
second; on a virtual machine a handoff to an idle vCPU costs milliseconds: with three threads the
node answered a goal in 0.86 s (median; 2.8 s at most), with one in 12 ms (``pls bench latency``,
docs/latency.md).
"""

from __future__ import annotations

import sys
from typing import Any, Callable

import rclpy
from rclpy.exceptions import NameValidationException, ParameterException
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor, SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy

from ..errors import ConfigError, PlsError

# what a bad configuration raises while the node is built: our typed errors, rclpy's parameter
# type/range and name checks, an unreadable file
BAD_CONFIG = (PlsError, ParameterException, NameValidationException, OSError)

EXECUTORS = ("single", "multi")


def make_executor(kind: str, num_threads: int = 2) -> Any:
    """``single``: SingleThreadedExecutor; ``multi``: MultiThreadedExecutor(num_threads)."""
    if kind == "single":
        return SingleThreadedExecutor()
    if kind == "multi":
        return MultiThreadedExecutor(num_threads=num_threads)
    raise ConfigError(f"executor {kind!r} is not one of {list(EXECUTORS)}")


def spin_node(factory: Callable[[], Any], executor: str | Callable[[Any], str] = "single", num_threads: int = 2,
              args: list[str] | None = None, name: str = "") -> int:
    """rclpy.init, build the node, spin it on the executor ``executor`` names (or that
    ``executor(node)`` returns), shut down cleanly (as Jazzy's demo nodes do). Returns 2 when the
    arguments, the parameters or the model files make the node impossible to build (one FATAL
    line says why, no traceback)."""
    logger_name = name or getattr(factory, "__name__", "pls")
    try:
        rclpy.init(args=sys.argv if args is None else args)
    except _rclpy.RCLError as exc:  # e.g. a --params-file that cannot be read or parsed
        rclpy.logging.get_logger(logger_name).fatal(f"cannot start: {str(exc).splitlines()[0]}")
        return 2
    node = None
    try:
        node = factory()
        kind = executor(node) if callable(executor) else executor
        ex = make_executor(kind, num_threads)
        ex.add_node(node)
        try:
            ex.spin()
        finally:
            ex.shutdown()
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

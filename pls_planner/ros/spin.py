"""Start, spin and shut down one rclpy node (shared by the planner node and the simulators)."""

from __future__ import annotations

import sys

import rclpy
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor

from ..errors import ConfigError, ModelFileError


def spin_node(factory, num_threads: int = 2, args: list[str] | None = None, name: str = "") -> int:
    """rclpy.init, build the node, spin it on a MultiThreadedExecutor, shut down cleanly (as
    Jazzy's demo nodes do). Returns 2 when the node could not be built from its config or its
    model files (one FATAL line says why)."""
    rclpy.init(args=sys.argv if args is None else args)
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
    except (ConfigError, ModelFileError) as exc:
        if node is None:
            rclpy.logging.get_logger(name or getattr(factory, "__name__", "pls")).fatal(str(exc))
            return 2
        raise
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0

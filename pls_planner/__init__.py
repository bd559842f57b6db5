"""pls_planner: Planning with Learned Subgoals (PLS) for a UR10e beside a moving arm.

The core (everything in this package outside ``pls_planner.ros``) never imports rclpy.
"""

__version__ = "0.1.0"

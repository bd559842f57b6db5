"""The node's replanning cycle without ROS (paper IV-B, two-arm experiment).

The node (:mod:`pls_planner.ros.node`) converts messages into core types and calls
:class:`~.cycle.PlannerCore`; nothing here imports rclpy.
"""

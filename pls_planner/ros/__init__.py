"""The ROS 2 side of pls_planner: every module here imports rclpy.

:mod:`.node` (the ``pls_planner`` node), :mod:`.spin` (its executor), :mod:`.sim` (simulated
UR10e driver and second arm), :mod:`.bags` (record / replay), :mod:`.soak`,
:mod:`.latency_bench` and :mod:`.load_bench` (the node's benchmarks), :mod:`.demo` and
:mod:`.testing` (the DDS test harness). The logic they run lives in :mod:`pls_planner.replan`
and :mod:`pls_planner.sim`, which do not import rclpy and are tested without DDS.
"""

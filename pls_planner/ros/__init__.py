"""The ROS 2 side of pls_planner: every module here imports rclpy.

:mod:`.node` (the ``pls_planner`` node), :mod:`.spin` (its executor), :mod:`.sim` (simulated
UR10e driver and second arm), :mod:`.bags` (record / replay). The logic they run lives in
:mod:`pls_planner.replan` and :mod:`pls_planner.sim`, which do not import rclpy and are tested
without DDS. The node's benchmarks, the demo and the DDS test harness are in
:mod:`pls_planner.lab.bench.ros`.
"""

"""The ROS 2 side of pls_planner.

Modules that import rclpy: :mod:`.node` (the ``pls_planner`` node), :mod:`.sim` (simulated UR10e
driver and second arm), :mod:`.bags` (record / replay), :mod:`.demo`. The logic they run lives in
modules that do not import rclpy and are tested without DDS: :mod:`.motion` (extrapolation and
segment checks over time), :mod:`.goals`, :mod:`.params`, :mod:`.core` (the replanning cycle),
:mod:`.follower` (trajectory following like joint_trajectory_controller), :mod:`.scenario`
(the two-arm scene of the paper's Fig. 3), :mod:`.goal_status` (goal outcomes), :mod:`.frames`
(goal frames), :mod:`.following` (the speed-scaled timeline, whether the arm follows it),
:mod:`.reporting` (the /diagnostics rate).

Nothing is imported here, so ``import pls_planner.ros.motion`` stays free of rclpy.
"""

# Excerpt of github.com/ros/rosdistro at 8468e88ccd523427f9131e39d2af0938f1c298b2 2026-08-22: jazzy/distribution.yaml (package -> repository), only the entries for the keys of
# package.xml (scripts/pin_rosdep.py writes it; test/test_rosdep.py reads it).
absent:
- ament_python
- python3-threadpoolctl
- python3-threadpoolctl-pip
- python3-yourdfpy
packages:
  action_msgs: rcl_interfaces
  ament_index_python: ament_index
  builtin_interfaces: rcl_interfaces
  coal: coal
  diagnostic_msgs: common_interfaces
  geometry_msgs: common_interfaces
  launch: launch
  launch_ros: launch_ros
  ompl: ompl
  pinocchio: pinocchio
  rcl_interfaces: rcl_interfaces
  rclpy: rclpy
  ruckig: ruckig
  sensor_msgs: common_interfaces
  std_msgs: common_interfaces
  std_srvs: common_interfaces
  trajectory_msgs: common_interfaces
  unique_identifier_msgs: unique_identifier_msgs
  visualization_msgs: common_interfaces

"""ROS message adapters <-> core types, duck-typed: they work on rclpy message objects and on
rosbags message objects alike, and never import rclpy."""

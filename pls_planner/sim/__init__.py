"""Simulation without ROS: the two-arm scenario, a trajectory follower, the closed loop of the
replanning core against a simulated second arm, and the two-arm bench."""

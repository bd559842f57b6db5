"""The node over DDS, started as a user starts it: latency (:mod:`.latency`), message load
(:mod:`.load`), the long run (:mod:`.soak`), the two-arm demo (:mod:`.demo`, ``make demo``) and
the DDS harness the tests and these benchmarks share (:mod:`.testing`). Every module here imports
rclpy."""

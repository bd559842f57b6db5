"""The lab: everything that makes, trains, measures and demonstrates the product, and that the
product never imports.

- :mod:`.data`: the dataset generator, the proposal labels, problem sets and scene families;
- :mod:`.training`: the dataset as tensors, training, held-out metrics, the ONNX export;
- :mod:`.evaluation`: PLS against its baselines on problem sets (``pls eval``), the Line-S baseline;
- :mod:`.bench`: every benchmark (``pls bench NAME``); :mod:`.bench.ros` holds the ones that run
  the node over DDS, the demo and the DDS test harness (they import rclpy).

The product (robot, scene, collision, planning, the PLS step, the learned runtime, the replanning
cycle, messages, the node) lives outside this package; test/test_core_isolation.py checks that no
module of it imports one of this package.
"""

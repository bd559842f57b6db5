"""Learned subgoals and temporal estimates for PLS (paper III-B, III-C).

Modules, one concern each:

- :mod:`.config`: :class:`~.config.LearningConfig` (``config/learning.yaml``);
- :mod:`.encoding`: workspace occupancy voxels of a scene, positional encoding;
- :mod:`.fk_torch`: differentiable batched forward kinematics (g_FK of III-B);
- :mod:`.distributions`: normal / log-normal NLL (right-censored), empirical parameters, t95;
- :mod:`.models`: the CVAE (encoder q(z|x,c), decoder f(z,c)) and the time/check estimators;
- :mod:`.calibration`: coverage of t95 and the split-conformal correction;
- :mod:`.model_file`: ``models/NAME/`` (``weights.pt`` + ``model.json``) save / load;
- :mod:`.runtime`: the networks behind one numpy interface, in onnxruntime or torch;
- :mod:`.inference`: :class:`~.inference.SubgoalModel`, the deployed class (no torch import);
- :mod:`.geometry_runtime`: the geometry model (distance-field features along a motion, a
  line/box proposal mixture) on numpy alone; :mod:`.geometry`: its torch modules;
- :mod:`.line_proposer`: the no-network Line-S proposer and its distance-only time model.

Runtime only: training, the held-out metrics and the ONNX export are in
:mod:`pls_planner.lab.training`.

Importing this package imports nothing heavy; torch is imported by the modules that need it.
"""

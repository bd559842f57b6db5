"""Learned subgoals and temporal estimates for PLS (paper III-B, III-C).

Modules, one concern each:

- :mod:`.config`: :class:`~.config.LearningConfig` (``config/learning.yaml``);
- :mod:`.encoding`: workspace occupancy voxels of a scene, positional encoding;
- :mod:`.fk_torch`: differentiable batched forward kinematics (g_FK of III-B);
- :mod:`.distributions`: normal / log-normal NLL (right-censored), empirical parameters, t95;
- :mod:`.models`: the CVAE (encoder q(z|x,c), decoder f(z,c)) and the time/check estimators;
- :mod:`.calibration`: coverage of t95 and the split-conformal correction;
- :mod:`.data`: the Parquet dataset as training tensors (voxels cached per request);
- :mod:`.train`: ``train(cfg, data_dir, out_dir)``, the one path to a shipped model;
- :mod:`.model_file`: ``models/NAME/`` (``weights.pt`` + ``model.json``) save / load;
- :mod:`.export`: the ONNX export of a model directory (``onnx/``, needs torch);
- :mod:`.runtime`: the networks behind one numpy interface, in onnxruntime or torch;
- :mod:`.inference`: :class:`~.inference.SubgoalModel`, the deployed class (no torch import);
- :mod:`.bench`: timing of the scene encoding and of a 64-candidate batch;
- :mod:`.geometry_runtime`: the geometry model (distance-field features along a motion, a
  line/box proposal mixture) on numpy alone; :mod:`.geometry`: its torch modules;
  :mod:`.train_geometry`: its training on censored labels;
- :mod:`.model_metrics`: held-out figures of a model against a line and a distance
  (``pls models evaluate --problems``).

Importing this package imports nothing heavy; torch is imported by the modules that need it.
"""

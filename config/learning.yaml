# Learned subgoals and temporal estimates (paper III-B, III-C): `pls train --learning-config config/learning.yaml`.
# Every key is optional (defaults: pls_planner/learning/config.py). Units are in the names.
learning:
  grid:                          # occupancy voxels of the workspace, robot base frame
    lower_m: [-1.5, -1.5, -0.1]
    upper_m: [1.5, 1.5, 1.5]
    shape: [24, 24, 16]          # cells 0.125 x 0.125 x 0.1 m
    inflate_cells: 1.0           # occupied when a primitive is within 1.0 x half a cell diagonal (0.10 m)
  model:
    latent_dim: 8                # m of III-B
    pe_levels: 4                 # l of g_joint: frequencies 1, 2, 4, 8, 16
    env_channels: [8, 16, 32]    # three stride-2 3D convolutions
    env_dim: 64                  # environment embedding
    cvae_hidden: [256, 256]
    head_hidden: [128, 128]
    head_dropout: 0.1            # after each hidden layer of the estimator heads
    head_pe_levels: 1            # the estimators' positional encoding of from / to (frequencies 1, 2)
    head_delta_features: true    # the estimators also see (to - from) and its norm
    decoder_output: interp       # x = start + sigmoid(o0) (goal - start) + o[1:7] (ours; absolute | midpoint | interp)
    fk_points:                   # g_FK: base-frame positions of these points [frame, x, y, z offset in m]
      - [forearm_link, 0.0, 0.0, 0.0]
      - [wrist_1_link, 0.0, 0.0, 0.0]
      - [wrist_3_link, 0.0, 0.0, 0.0]
      - [tool0, 0.0, 0.0, 0.0]
      - [tool0, 0.1, 0.0, 0.0]
  loss:
    alpha: 0.5                   # g = alpha g_FK + (1 - alpha) g_joint (weights of the squared errors)
    beta: 0.5                    # KL weight
    param_weight: 0.1            # w of the parameter MSE (III-C), on the head's normalized scale
    sigma_min_time_s: 2.0e-5
    sigma_min_log_time: 0.02
    sigma_min_checks: 0.5
    sigma_min_log_checks: 0.02
  train:
    seed: 1
    epochs: 300                  # upper bound; early stopping usually ends sooner
    patience: 15                 # epochs without a better validation loss
    batch_size: 256
    lr: 1.0e-3                   # stage 1: CVAE + environment encoder
    weight_decay: 1.0e-5
    reverse_augment: true        # also learn each request reversed (goal -> start, filtered by the goal labels)
    head_epochs: 200             # stage 2: the four estimator heads on the frozen encoder
    head_patience: 15
    head_lr: 3.0e-4
    head_weight_decay: 1.0e-4
    swap_augment: true           # swap from/to of half the labelled pairs (RRTConnect plans from both ends)
    grad_clip: 10.0
    subgoal_max_time_s: 0.05     # CVAE targets: waypoints planned from the start within 0.05 s (III-B) ...
    subgoal_time_quantile: 0.95  # ... in 95 % of the runs (failed runs count as +inf; 1.0 = every run)
    max_requests: 0              # per split; 0 = all
    time_budget_s: 6600          # stop after 1 h 50 min (stage 1 gets 80 %; the full-run budget is 2 h on 2 cores)
    threads: 1                   # torch threads
    progress: true
  calibration:
    target: 0.95                 # coverage reported before / after the conformal correction
    levels: [0.5, 0.6, 0.7, 0.8, 0.85, 0.9, 0.91, 0.92, 0.93, 0.94, 0.95, 0.96, 0.97, 0.98, 0.99, 0.995]

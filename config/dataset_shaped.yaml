# Labels planned with range shaping (paper III-E), as the S variants and the node plan: the
# estimators trained on them predict the planning time the deployed planner spends. The v1 mix of
# families plus shelf-to-shelf reaching (the hard kind); a seed of its own.
# pls dataset generate --dataset-config config/dataset_shaped.yaml --out data/dataset/shaped --requests N
dataset:
  seed: 3
  families: {tabletop: 0.15, shelf: 0.2, two_arm: 0.2, cage: 0.1, shelf_reach: 0.35}
  shard_size: 10
  runs: 5
  label_time_limit_s: 0.25
  reference_time_limit_s: 0.3
  waypoint_step_rad: 0.6
  max_waypoints: 12
  subpath_pairs: 3
  min_distance_rad: 1.5
  max_attempts: 50
  split_val: 0.1
  split_test: 0.1
  label_shaping_padding_rad: [1.6, 1.6, 1.3, 1.0, 1.0, 1.0]  # = range_shaping.padding_rad of config/pls_planner.yaml

# Dataset generation (pls dataset generate --config config/pls_planner.yaml --dataset-config config/dataset.yaml)
dataset:
  seed: 1
  families: {tabletop: 0.3, shelf: 0.25, two_arm: 0.25, cage: 0.2}
  shard_size: 10              # requests per Parquet shard (a shard is complete or absent)
  runs: 10                    # RRTConnect runs per label (paper: 30 for Table I)
  label_time_limit_s: 0.25    # budget per labelled run; slower runs are recorded as failures
  reference_time_limit_s: 0.3 # BIT* budget for the reference optimal path
  waypoint_step_rad: 0.6      # densify the reference path to this max joint-space step
  max_waypoints: 16
  subpath_pairs: 3            # measured waypoint i -> j pairs per request
  min_distance_rad: 1.5
  max_attempts: 50
  split_val: 0.1
  split_test: 0.1

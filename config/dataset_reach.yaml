# Shelf-to-shelf reaching requests (narrow passages, wide joint travel): the hard kind.
# pls dataset generate --dataset-config config/dataset_reach.yaml --out data/dataset/reach --requests N
dataset:
  seed: 2
  families: {shelf_reach: 1.0}
  shard_size: 10
  runs: 5
  label_time_limit_s: 0.2
  reference_time_limit_s: 0.3
  waypoint_step_rad: 0.6
  max_waypoints: 8
  subpath_pairs: 2
  min_distance_rad: 1.5
  max_attempts: 50
  split_val: 0.1
  split_test: 0.1

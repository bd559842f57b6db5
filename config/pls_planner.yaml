# pls_planner parameters: read by the ROS 2 node (--ros-args --params-file) and by every `pls`
# command (--config). Units are in the names.
/**:                     # every node name (a remapped __node keeps these values)
  ros__parameters:
    robot:
      urdf_path: ""            # empty: the shipped urdf/ur10e.urdf
      tf_prefix: ""
      tool_frame: tool0
    collision:
      padding_m: 0.01          # safety margin robot vs obstacles and other arms
      self_padding_m: 0.0
      use_capsules: true       # URDF cylinders checked as capsules over the same segment
      base_vs_obstacles: false # the mounted base and shoulder column are not checked vs static obstacles
      always_in_contact_samples: 2000
    range_shaping:             # paper III-E: bounds around (current, target) plus per-joint padding
      enabled: true
      padding_rad: [1.6, 1.6, 1.3, 1.0, 1.0, 1.0]
    planning:
      planner: rrtconnect
      time_limit_s: 1.0
      resolution_rad: 0.05     # joint-space L2 step between checked states on an edge
      range_rad: 0.0           # RRTConnect extension step; 0: OMPL's default (20% of the extent)
      straight_line_first: true
      reference_planner: bitstar
      reference_time_limit_s: 2.0
      shortcut: false          # OMPL path simplification (costs tens of ms here)
      shortcut_time_s: 0.1
      skip_vertices: false     # ours: greedy vertex skipping over free straight edges, counted in the plan's time
      seed: 0
    trajectory:
      acceleration_limit_rad_s2: 5.0
      jerk_limit_rad_s3: 50.0
      velocity_scale: 1.0
      sample_period_s: 0.02
    ik:
      restarts: 32
      max_iterations: 150
      position_tolerance_m: 0.0001
      rotation_tolerance_rad: 0.001
      damping: 0.000001
    pls:                       # the PLS loop (paper III-D)
      model_dir: models/pls_v0
      selection: goal_oriented # goal_oriented | best_effort | random
      distribution: lognormal  # lognormal | normal
      t_d_s: 0.05              # time budget t_d for one subgoal plan
      confidence: 0.95
      conformal: true
      batch_size: 64
      max_trials: 10           # generation trials per problem (the paper's limit)
      direct_to_goal: true
      subgoal_time_limit_s: 0.1 # RRTConnect budget per subgoal or goal plan: a plan past 2 x t_d is in the heavy tail; another subgoal is tried
      shaping_fallback_s: 0.2  # beyond the paper: a shaped plan to the goal continues over the full range after this (0: never)
      final_fallback_s: 1.0    # beyond the paper: trials spent -> full-range RRTConnect to the goal for up to this long (0: off)
      fallback_after_failures: 2  # ... or as soon as this many plans in a row failed (0: only when the trials are spent)
      final_fallback_shaped_s: 0.2  # beyond the paper: when the trials are spent, the fallback plans range-shaped for this long first, then over the full range (0: full range only; after failures in a row it is always full range)
      shortcut_path: true      # beyond the paper: a whole planned problem (`pls eval`, PlsPlanner.solve) is shortened by greedy vertex skipping; its time counts in the path time
      subgoal_limit_t95_factor: 0.0  # beyond the paper: a subgoal plan's budget is this x its predicted t95, within [subgoal_limit_min_s, subgoal_time_limit_s] (0: subgoal_time_limit_s; 10 gave more failed plans on the hard set in session 4)
      subgoal_limit_min_s: 0.02
      avoid_failed_rad: 0.0    # beyond the paper: candidates this near [rad] a subgoal that failed from the same state are not chosen again (0: off; 0.5 made no difference in session 4)
      line_check: false        # beyond the paper (variant suffix -V): straight segments to the goal and the best candidates first
      line_check_candidates: 16
      inference_threads: 1     # threads of the model backend; more threads on a loaded 2-core machine made one encoding 85-110 ms instead of 0.7 ms (0: the backend's default)
    node:                      # the ROS node (pls_planner/ros/params.py lists every node.* parameter)
      cycle_period_s: 0.1      # replanning timer
      executor: single         # single: one thread | multi: three (slow on VMs)
      cpu_affinity: ""         # CPUs to run on, taskset -c syntax ("1", "0,2-3"); empty: as started
      joint_states_topic: /joint_states
      trajectory_topic: /scaled_joint_trajectory_controller/joint_trajectory
      fallback_rrtconnect: false  # true: range-shaped RRTConnect straight to the goal (also used without a model)
      plan_budget_s: 0.02      # RRTConnect time per cycle, every attempt together; a plan that does not fit is retried next cycle
      model_fallback: true     # a model missing, corrupt or for another robot: true: RRTConnect with a WARN; false: ModelFileError, exit 2
      joint_state_timeout_s: 0.2  # no joint state for this long: STALE, hold, no new segment
      input_fault_hold_s: 0.5  # a bad joint state (NaN/inf, missing, repeated or misnamed joint): ERROR, hold, no new segment for this long
      on_rejected_goal: keep   # a goal out of limits, in collision, unreachable, in another frame, NaN: keep the previous goal | hold (and drop it)
      start_tolerance_rad: 0.05  # a segment is published only if the measured state is within this of its first point
      goal_tolerance_rad: 0.01
      hold_time_s: 0.1         # time_from_start of the hold point
      hold_settle_timeout_s: 0.5  # plan from a hold once the arm is within start_tolerance_rad of it; not there after this long: hold again where it is
      check_time_margin_s: 0.1 # segment checks: the robot may run this much early or late
      check_margin_growth: 0.3 # ... plus this per second of look-ahead (the other arm speeds up)
      threat_horizon_s: 1.0    # no safe segment and staying put predicted to be hit within this: retreat to an earlier rest state, else escape
      escape_budget_s: 0.03    # escape: wall time to find a segment out of the other arm's predicted path (0: never escape, only hold)
      escape_candidates: 32    # escape targets sampled near the current state (arm raised, pan turned, random 0.3-1.0 rad)
      escape_tries: 6          # the clearest of them whose segments are checked over time (resting threat_horizon_s at the end)
      obstacles: ['{"type": "box", "size": [2.2, 1.6, 0.06], "pose": [0.7, 0.0, -0.031, 0.0, 0.0, 0.0, 1.0]}']
      other_arm:
        enabled: true
        joint_states_topic: /other_arm/joint_states
        tf_prefix: other_
        base_pose: [1.4, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0]  # in our base frame, x y z qx qy qz qw
        timeout_s: 0.5         # its states older than this are stale
        on_stale: hold         # stale, missing or bad: hold (no new segment) | inflate (plan against its last state, padded)
        stale_padding_m: 0.1   # inflate: this much more padding against it
        max_acceleration_rad_s2: 2.0  # extrapolate it at constant acceleration (clipped to this; braking joints stop); 0: constant velocity

# The shipped config/pls_planner.yaml with three changes: pls.model_dir models/pls_v2, pls.t_d_s 0.01,
# pls.confidence 0.99 (the model and the t99 <= 0.01 s selection of the hard-set evaluation).
pls_planner:
  ros__parameters:
    robot:
      urdf_path: ""  # URDF of the planned arm; empty: the shipped urdf/ur10e.urdf.
      tf_prefix: ""  # Prefix of the planned arm's joint and link names (as in the UR driver's tf_prefix).
      tool_frame: "tool0"  # The frame that pose goals and the tool markers refer to.
    collision:
      padding_m: 0.01  # Safety margin between the robot and the obstacles or the other arm. [m]
      self_padding_m: 0.0  # Safety margin between the robot's own links. [m]
      use_capsules: true  # Check the URDF's cylinders as capsules over the same segment (faster, slightly larger).
      base_vs_obstacles: false  # Check the mounted base and shoulder column against the static obstacles (they never move, so off by default).
      always_in_contact_samples: 2000  # Random configurations used at start-up to find link pairs that always touch (those pairs are not checked).
    range_shaping:
      enabled: true  # Plan within the shaped bounds around the start and the target (paper III-E).
      padding_rad: [1.6, 1.6, 1.3, 1.0, 1.0, 1.0]  # Padding of the shaped bounds, one value per joint. [rad]
    planning:
      planner: "rrtconnect"  # The planner of plain plans (pls plan, pls bench plan).
      time_limit_s: 1.0  # Budget of one plain plan. [s]
      resolution_rad: 0.05  # Largest joint-space step (L2) between two checked states on an edge. [rad]
      range_rad: 0.0  # RRTConnect's extension step; 0 lets OMPL choose (20% of the space's extent). [rad]
      straight_line_first: true  # Check the straight segment first and return it when it is free.
      reference_planner: "bitstar"  # The planner of the reference paths (dataset, evaluation).
      reference_time_limit_s: 2.0  # Budget of one reference plan. [s]
      shortcut: false  # Simplify every path with OMPL's path simplifier after solving.
      shortcut_time_s: 0.1  # Most time the path simplifier may take, within the plan's budget and counted in its time. [s]
      skip_vertices: false  # Shorten every path by greedy vertex skipping over free straight edges (beyond the paper), counted in the plan's time.
      seed: 0  # OMPL's random seed; 0: OMPL seeds itself.
    trajectory:
      acceleration_limit_rad_s2: 5.0  # Joint acceleration limit of the segments. [rad/s^2]
      jerk_limit_rad_s3: 50.0  # Joint jerk limit of the segments. [rad/s^3]
      velocity_scale: 1.0  # Fraction of the URDF's joint velocity limits the segments may use.
      sample_period_s: 0.02  # Time between two points of a published segment. [s]
    ik:
      restarts: 32  # IK runs from random seeds (besides the current state) for one pose goal.
      max_iterations: 150  # Iterations of one IK run.
      position_tolerance_m: 0.0001  # An IK solution's largest position error. [m]
      rotation_tolerance_rad: 0.001  # An IK solution's largest rotation error. [rad]
      damping: 1.0e-06  # Damping of the least-squares IK step.
    pls:
      model_dir: "models/pls_v2"  # The PLS model directory; a relative path resolves against the package's share directory.
      selection: "goal_oriented"  # How a subgoal is chosen among the candidates whose t95 fits t_d (paper III-D).
      distribution: "lognormal"  # The distribution family of the learned planning-time estimate.
      t_d_s: 0.01  # The time budget t_d that a subgoal plan's predicted t95 must fit (paper III-D). [s]
      confidence: 0.99  # The quantile of the predicted planning time that must fit t_d (0.95: t95).
      conformal: true  # Apply the model's split-conformal correction to the predicted quantile.
      batch_size: 64  # CVAE candidates generated per trial.
      max_trials: 10  # Generation trials per problem (the paper's limit).
      direct_to_goal: true  # Plan straight to the goal when its predicted t95 fits t_d.
      subgoal_time_limit_s: 0.1  # RRTConnect's budget for one subgoal or goal plan; a plan past it is in the heavy tail and another subgoal is tried. [s]
      shaping_fallback_s: 0.2  # A range-shaped plan to the goal continues over the full range after this long (beyond the paper; 0: never). [s]
      final_fallback_s: 1.0  # When the trials are spent, plan to the goal with full-range RRTConnect for up to this long (beyond the paper; 0: off). [s]
      fallback_after_failures: 2  # Start the final fallback as soon as this many plans in a row failed (0: only when the trials are spent).
      final_fallback_shaped_s: 0.2  # With range shaping and the trials spent, the final fallback plans range-shaped for this long first, then over the full range (0: full range only; after failures in a row always full range). [s]
      subgoal_limit_t95_factor: 0.0  # A subgoal plan's budget is this many times its predicted t95, within [subgoal_limit_min_s, subgoal_time_limit_s] (0: subgoal_time_limit_s).
      subgoal_limit_min_s: 0.02  # The least budget of a subgoal plan under subgoal_limit_t95_factor. [s]
      avoid_failed_rad: 0.0  # Candidates this near a subgoal that failed from the same state are not chosen again (0: off). [rad]
      shortcut_path: true  # A whole planned problem (pls eval, PlsPlanner.solve) is shortened by greedy vertex skipping; the time counts in the path time.
      line_check: false  # Before RRTConnect, try the straight segments to the goal and to the best candidates (the -V variants).
      line_check_candidates: 16  # Candidates whose straight segment from the current state is checked, best first.
      inference_threads: 1  # Torch intra-op threads of the model (process-wide); 0: torch's default.
    node:
      cycle_period_s: 0.1  # Period of the replanning timer. [s]
      joint_states_topic: "/joint_states"  # Joint states of the planned arm.
      trajectory_topic: "/scaled_joint_trajectory_controller/joint_trajectory"  # JointTrajectory command topic of the controller (reliable QoS).
      markers_topic: "~/markers"  # MarkerArray of the cycle.
      diagnostics_topic: "/diagnostics"  # DiagnosticArray of the cycle.
      joint_state_timeout_s: 0.2  # Joint states older than this are stale: hold, no new segment, diagnostic STALE. [s]
      input_fault_hold_s: 0.5  # After a bad joint state (NaN/inf, missing, duplicate or misnamed joints of the arm) the node holds, plans nothing and reports ERROR for this long. [s]
      on_rejected_goal: "keep"  # A rejected goal: keep the previous goal (keep) or hold and drop it (hold).
      model_fallback: true  # A PLS model that is missing, corrupt or for another robot: plan with range-shaped RRTConnect with a WARN (true), or refuse to start with a ModelFileError (false).
      start_tolerance_rad: 0.05  # A segment is published only if the measured state is within this of its first point (it starts at the current state). [rad]
      fallback_rrtconnect: false  # Plan straight to the goal with range-shaped RRTConnect instead of PLS (also used when the model is missing).
      fallback_time_limit_s: 0.5  # RRTConnect budget per cycle in fallback mode. [s]
      plan_budget_s: 0.02  # RRTConnect time per cycle, all plan attempts together (fallback mode: at most fallback_time_limit_s); a plan that does not fit is tried again next cycle. [s]
      max_plan_attempts: 3  # Plans tried per cycle when a plan fails or its segment is predicted to collide.
      goal_tolerance_rad: 0.01  # The goal is reached when every joint is within this of it. [rad]
      hold_time_s: 0.1  # The time_from_start of the hold point: how soon the controller is to stop there. [s]
      hold_settle_timeout_s: 0.5  # After a hold the node plans once the arm is within start_tolerance_rad of it; an arm not there this long after the hold is held again at its measured state. [s]
      check_dt_s: 0.04  # Largest time step when a segment is checked over time. [s]
      check_tail_s: 0.3  # The end state of a segment is also checked for this long after the segment's end. [s]
      check_time_margin_s: 0.1  # The robot may run this much early or late against the other arm's extrapolated motion (latency). [s]
      check_margin_growth: 0.3  # The time margin grows by this many seconds per second of look-ahead (the other arm may speed up or slow down along its path). [s/s]
      threat_horizon_s: 1.0  # When no segment towards the goal is safe and staying put is predicted to be hit within this, retreat to an earlier rest state, else escape (0: never). [s]
      escape_budget_s: 0.03  # When staying put is predicted to be hit and no retreat works, search this much wall time for an escape segment away from the other arm's predicted path (0: never). [s]
      escape_candidates: 32  # Escape targets sampled near the current state (arm raised, pan turned, random 0.3-1.0 rad offsets).
      escape_tries: 6  # Escape targets (the clearest) whose segments are checked over time.
      plan_sweep_s: 1.5  # Plans first avoid the other arm's extrapolated states over this horizon (0: only its latest state). [s]
      plan_sweep_samples: 4  # Predicted states of the other arm in that sweep.
      max_points: 0  # Most points per JointTrajectory (0: every sample).
      publish_markers: true  # Publish the MarkerArray.
      seed: 0  # Seed of the subgoal sampling and the escape candidates (0: a fresh seed).
      scene_file: ""  # Problem file (JSON Lines) whose scene obstacles are the static obstacles (empty: node.obstacles).
      scene_id: ""  # Id of the record in node.scene_file (empty: the first).
      obstacles: ["{\"type\": \"box\", \"size\": [2.2, 1.6, 0.06], \"pose\": [0.7, 0.0, -0.031, 0.0, 0.0, 0.0, 1.0]}"]  # Static obstacles, one JSON object per entry in the problem file format (robot base frame).
      other_arm:
        enabled: true  # A second UR10e is present.
        joint_states_topic: "/other_arm/joint_states"  # Joint states of the other arm.
        tf_prefix: "other_"  # Joint name prefix of the other arm.
        base_pose: [1.4, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0]  # The other arm's base pose in our base frame [x, y, z, qx, qy, qz, qw]. [m, quaternion]
        timeout_s: 0.5  # Other arm states older than this are stale (see on_stale). [s]
        on_stale: "hold"  # The other arm's states stale, missing or bad: hold, no new segment (hold), or plan against its last known state with stale_padding_m more padding (inflate).
        stale_padding_m: 0.1  # Extra padding against a stale other arm (on_stale: inflate). [m]
        velocity_window_s: 0.1  # Window of the other arm's velocity estimate. [s]
        horizon_s: 0.0  # Cap of the extrapolation (0: over the whole segment). [s]
        max_acceleration_rad_s2: 2.0  # Extrapolate the other arm at constant acceleration (a parabola fitted over velocity_window_s, clipped to this per joint; a braking joint stops, one speeding up reaches at most the velocity limit); 0: constant velocity. [rad/s^2]

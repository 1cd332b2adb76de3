# The runtime in the simulated workcell (npmo.runtime.config). Every key is shown with its default;
# any key or section may be left out. SI units: metres, radians, seconds.
backend: sim                     # sim (MuJoCo); ur3 is the real workcell (configs/ur3_sr300.yaml, npmo run)

planner:
  name: mcts                     # a planner of npmo.policies.planners.PLANNERS (mcts, greedy, greedy-k, ...)
  budget_seconds: 1.0            # s per decision, > 0; null: the planner's own default
  seed: 0                        # planner seed, >= 0
  k: 10                          # greedy-k only: randomized greedy runs per plan, >= 1

perception:
  max_attempts: 3                # consecutive failed perceptions (blocking diagnostics) before FAULT, >= 1
  min_confidence: 0.05           # an object estimate below this counts as a failed perception, in [0, 1] (a perfect
                                 # fit of a thin bar can score 0.1-0.3: its next-best pose is close)

motion:
  home_position_m: [0.31, 0.0, 0.30] # m, base frame: the pad's pose for looking (the camera sees the grid), inside safety's box
  home_yaw_rad: 0.0              # pad yaw at home, rad, in [-2 pi, 2 pi]
  travel_height_m: 0.05          # m the pad stays above object tops while travelling, > 0
  press_depth_m: 0.001           # m the pad presses into an object's top while sliding, in (0, 0.01]
  travel_speed: 0.15             # m/s, > 0 and <= safety.max_tcp_speed (as are the three speeds below)
  descend_speed: 0.03            # m/s, pressing down onto the object
  slide_speed: 0.05              # m/s, pushing along the path
  lift_speed: 0.05               # m/s, lifting off
  acceleration: 0.5              # m/s^2, > 0 and <= safety.max_tcp_acceleration
  slide_blend_m: 0.001           # m blend radius between slide waypoints, >= 0 and <= safety.max_blend
  waypoint_spacing_cells: 4      # the slide keeps every k-th grid pose of the path (and every corner/rotation change), >= 1
  relook_offset_m: 0.05          # m: a failed look is retried from home moved this far, toward where the missed object was
                                 # expected (else 8 directions in turn), in [0, 0.1]

safety:                          # npmo.drivers.limits.SafetyLimits: every path is checked against these before the arm moves
  workspace_min: [0.15, -0.30, -0.005]   # m, base frame: the box the TCP must stay in (below workspace_max on every axis)
  workspace_max: [0.58, 0.30, 0.40]      # m, base frame
  max_tcp_speed: 0.25            # m/s, > 0
  max_tcp_acceleration: 1.5      # m/s^2, > 0
  max_blend: 0.02                # m, >= 0
  max_contact_force: 60.0        # N at the pad, > 0; more is a collision, not a push
  max_joint_torque_fraction: 0.9 # of the UR3's rated joint torques, in (0, 1]
  max_step_m: 0.5                # m, > 0: a longer jump between consecutive waypoints is refused

cycle:
  max_cycles: 100                # perceive-plan-execute cycles per session, >= 1
  max_consecutive_mismatches: 5  # VERIFY mismatches in a row before FAULT, >= 1 (a push ending a cell off is one)
  max_recoveries: 3              # RECOVER attempts per session before FAULT, >= 0

sim:
  realtime: false                # pace the simulation to the wall clock (true) or run as fast as it can
  depth_noise: true              # add the depth camera's noise model to rendered frames
  camera_seed: 0                 # seed of the depth noise, >= 0

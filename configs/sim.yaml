# The runtime in the simulated workcell (npmo.runtime.config). Every key is shown with its default;
# any key or section may be left out. SI units: metres, radians, seconds. Every mistake is reported at
# once, one line each; `npmo config schema -o FILE` writes the JSON schema (for an editor), and any
# key can be overridden on the command line: `npmo sim --set motion.slide_speed=0.04`.
backend: sim                     # sim (MuJoCo); ur3 is the real workcell (configs/ur3_sr300.yaml, npmo run)

planner:
  name: mcts                     # a planner of npmo.policies.planners.PLANNERS (mcts, greedy, greedy-k, ...)
  budget_seconds: 1.0            # s per decision, > 0; null: the planner's own default (no time limit with budget_nodes)
  budget_nodes: null             # MCTS simulations per decision, >= 1; null: the planner's own (400). With
                                 # budget_seconds null, sessions replan the same for the same seed
  seed: 0                        # planner seed, >= 0
  k: 10                          # greedy-k only: randomized greedy runs per plan, >= 1 (DEFAULT_GREEDY_K)

perception:
  max_attempts: 3                # consecutive failed perceptions (blocking diagnostics) before FAULT, >= 1
  min_confidence: 0.05           # an object estimate below this counts as a failed perception, in [0, 1] (a perfect
                                 # fit of a thin bar can score 0.1-0.3: its next-best pose is close)
  target_tolerance_mm: 2.0       # mm an object's centre may lie from its target's and still be at its target, > 0, below half a cell
  target_tolerance_deg: 3.0      # degrees it may be turned from its target's yaw (modulo its symmetry), in (0, 7.5)
  pose_sigma_floor_mm: 0.3       # the least one-sigma position uncertainty of a perceived pose when DONE is decided,
                                 # >= 0 (its fit's sigma leaves out perception's systematic error)
  pose_sigma_floor_deg: 0.5      # the same for its yaw, in [0, 7.5) (from home, combined with the position floor
                                 # at the body's far end: 3.4 deg for a 1 x 2 tile)
  pipeline:                      # overrides of perception.pipeline.PerceptionConfig; null: perception's value for
                                 # the scene's heights (PerceptionConfig.for_object_height), shown for 15 mm objects
    top_fraction: null           # perception's value: 0.5; a cell is on top of something above this share of high points, in (0, 1]
    min_top_points: null         # perception's value: 2; points for a cell's top, >= 1
    blob_min_area: null          # perception's value: 2.0; cells: unexplained regions this big are reported as blobs, > 0
    low_confidence: null         # perception's value: 0.3; an estimate below this is reported as doubtful, in [0, 1]
    plane_max_tilt_deg: null     # perception's value: 2.0; degrees the fitted table may differ from the calibrated one, in (0, 90]
    plane_max_offset_m: null     # perception's value: 0.005; m the fitted table may lie off the calibrated one, in (0, 0.1]
    edge_cells: null             # perception's value: 0.2; cells the height map drops beside an edge, in [0, 5]
    free_margin_m: null          # perception's value: 0.00375; m beyond a top's height a pixel saw no top (a quarter of the object's height), in (0, 0.1]
  matching:                      # overrides of perception.matching.MatchConfig (fitting objects to segments); null: its value
    area_tol_frac: null          # perception's value: 0.2; a segment is a candidate for an object when their areas differ by at most area_tol_frac * area + area_tol_cells, >= 0
    area_tol_cells: null         # perception's value: 1.5; cells, >= 0
    accept_frac: null            # perception's value: 0.04; a one-object fit is accepted when its mismatch <= accept_frac * area + accept_cells, >= 0
    accept_cells: null           # perception's value: 1.0; cells, >= 0
    unobserved_weight: null      # perception's value: 0.4; share a body over unobserved cells costs, in [0, 1]
    hidden_weight: null          # perception's value: 0.0; the same where its top would be hidden, in [0, 1]
    subset_frac: null            # perception's value: 0.08; objects sharing a segment: their areas sum to its own within subset_frac * area + subset_cells, >= 0
    subset_cells: null           # perception's value: 2.0; cells, >= 0
    subsets_tried: null          # perception's value: 8; object subsets tried per segment, >= 1
    joint_candidates: null       # perception's value: 256; per object in a shared segment, its best poses considered, >= 1
    joint_slack_cells: null      # perception's value: 3.0; cells: poses this near its best change, >= 0
    joint_slack_frac: null       # perception's value: 0.15; or this share of its area, >= 0
    joint_beam: null             # perception's value: 64; the joint fit's beam width, >= 1
    joint_rotations_per_cell: null # perception's value: 3; rotations kept per cell, >= 1
    joint_anchor_candidates: null # perception's value: 8; anchor poses tried, >= 1
    containment: null            # perception's value: 0.8; inside a residual region: this share of the seen model must be explained, in [0, 1]
    min_visible: null            # perception's value: 0.4; and at least this share of the body seen, in [0, 1]
    rotation_weight: null        # perception's value: 0.25; cost per rotation bin away from the expected one, >= 0
    rotation_cap_bins: null      # perception's value: 2; rotation bins that cost is capped at, >= 0
    prior_weight: null           # perception's value: 0.05; cost per cell of distance from the prior pose, >= 0
    residual_min_cell: null      # perception's value: 0.5; a residual cell is one explained by less, in [0, 1]

motion:
  home_position_m: [0.31, 0.0, 0.30] # m, base frame: the pad's pose for looking (the camera sees the grid), inside safety's box
  home_yaw_rad: 0.0              # pad yaw at home, rad, in [-2 pi, 2 pi]
  travel_height_m: 0.05          # m the pad stays above object tops while travelling, > 0
  press_depth_m: 0.003           # m below an object's top the pad is commanded to while sliding: the compliant
                                 # press's travel into its stroke, in (0, 0.01]
  press_force_n: 3.0             # N the pad presses with while sliding (force mode), in (0, 20], below
                                 # safety.max_contact_force
  travel_speed: 0.15             # m/s, > 0 and <= safety.max_tcp_speed (as are the three speeds below)
  descend_speed: 0.03            # m/s, pressing down onto the object
  slide_speed: 0.05              # m/s, pushing along the path
  lift_speed: 0.05               # m/s, lifting off
  acceleration: 0.5              # m/s^2, > 0 and <= safety.max_tcp_acceleration
  slide_blend_m: 0.001           # m blend radius between slide waypoints, >= 0 and <= safety.max_blend
  waypoint_spacing_cells: 4      # the slide keeps every k-th grid pose of the path (and every corner/rotation change), >= 1
  sweep_clearance_m: null        # m a pushed body's rigid sweep (turns included, true size) keeps from other
                                 # bodies and walls, in [0, 0.002]; a push that sweeps closer is not executed; null: no
                                 # check (the default: see the README's "Rigid-body sweeps")
  close_look_height_m: 0.15      # m, base frame: the pad's height for a close look from straight above objects a look
                                 # left unconfirmed at their targets (the camera 0.12 m higher), in [0.05, 0.5]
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
  max_consecutive_mismatches: 5  # pushes in a row whose own object did not end where planned, before FAULT,
                                 # >= 1 (a push that only moved a neighbour is a mismatch, not a failed push)
  max_recoveries: 3              # RECOVER attempts per session before FAULT, >= 0
  max_corrections: 2             # corrective pushes per object (on its target cell, off it beyond the
                                 # tolerance) before the session ends not_reached, >= 0
  plan_ahead: true               # plan the next decision from the predicted layout while a push runs (used
                                 # when the look after it agrees, else planned afresh)

sim:
  realtime: false                # pace the simulation to the wall clock (true) or run as fast as it can
  depth_noise: true              # add the depth camera's noise model to rendered frames
  camera_seed: 0                 # seed of the depth noise, >= 0
  table: laminate                # laminate: 5 mm ABS tiles on a laminate worktop at friction 0.3 (a real table);
                                 # slick: 15 mm, 0.1 kg parts on friction 0.02 (ice, not a real one: the table
                                 # the loop was first built on, kept to compare)
  faults: []                     # faults injected on purpose, e.g. [{kind: camera_drop, at: 3}, {kind: arm_fault, at: 2}]:
                                 # camera_drop, camera_freeze, camera_nan, camera_wrong_size (at: the n-th camera read),
                                 # arm_fault, object_slip (the n-th push), planner_raise, planner_overrun (the n-th
                                 # decision); count: how many in a row (runtime/fault_injection.py; npmo bench faults)

# The runtime at the real workcell (npmo.runtime.config): a UR3 (CB3, 125 Hz RTDE) with an Intel
# RealSense SR300 on the wrist. Every key is shown with its default ("default ..." where this file's
# value is the workcell's own); any key or section may be left out except robot.host and
# calibration_file. SI units: metres, radians, seconds (degrees only where a key says _deg).
# The robot, camera, calibration_file, mount, workspace and scene keys are for backend ur3 only and
# a sim file refuses them; likewise this file refuses a sim section (a copied sim setting such as
# depth_noise would be silently meaningless here). Loading this file contacts nothing and reads no
# other file; `npmo run` loads the calibration (load_workcell_calibration) before any motion.
backend: ur3                     # ur3 (the real UR3 over ur-rtde) or sim (MuJoCo, see configs/sim.yaml)

robot:                           # the UR controller (npmo.drivers.ur_rtde_arm.URSettings)
  host: 192.168.1.10             # required: the controller's IPv4 address (a.b.c.d) or hostname; loopback allowed
  rtde_frequency_hz: 125         # RTDE rate: 125 (CB3) or 500 (e-Series); default null: what the controller runs at
  connect_timeout_s: 5.0         # s, in (0, 60]: building the RTDE receive/control and dashboard connections
  command_timeout_s: 2.0         # s, in (0, 30]: any single call to the controller (the watchdog)
  move_timeout_margin_s: 5.0     # s, in [0, 60]: a path move may take its planned duration plus this
  stale_state_s: 0.1             # s, in (0, 1] and >= two RTDE periods (125 Hz when null): a state whose
                                 # controller timestamp has not advanced for this long is a fault
  stop_deceleration: 1.0         # m/s^2 for stopL, >= motion.acceleration (a stop never takes longer than the
                                 # planned ramp-down) and <= safety.max_tcp_acceleration; 0.25 m/s stops in 3 cm
  tcp_offset_m: [0.0, 0.0, 0.12] # m, the pad tip in the flange (tool0) frame, each in [-0.3, 0.3], not all 0: set on
                                 # the controller as its TCP (default: the simulated tool's, ToolSpec.rod_length)

camera:                          # the wrist depth camera
  driver: realsense              # realsense (librealsense; an SR300 needs librealsense <= 2.50, built by hand)
                                 # or recorded (frames recorded in the project's depth-frame format)
  serial: "617205001234"         # realsense: the camera's serial, quoted (a string); default null: the only camera
                                 # attached; ignored by recorded
  width: 640                     # px, in [16, 4096]; SR300 depth: VGA 640 x 480
  height: 480                    # px, in [16, 4096]; must match the calibration's intrinsics
  fps: 30                        # frames per second, in [1, 300]; SR300 depth: 30 or 60
  frame_timeout_s: 1.0           # s, in (0, 30] and >= two frame periods: waiting for one frame
  recording: null                # recorded: the frames directory (NAME.frames), required then; refused for realsense

calibration_file: ../calibrations/handeye-ur3.yaml # required: the hand-eye and workspace calibration; a relative
                                 # path is relative to this file's directory (here the repository's calibrations/,
                                 # where `npmo calibrate handeye --output calibrations/handeye-ur3.yaml` writes it)

mount:                           # the camera mount's drawing values, T_tool0_camera (optical frame: x right, y down,
                                 # z forward): the calibration must agree within the tolerances
  nominal_xyz_m: [0.06, 0.0, 0.0] # m, each in [-0.25, 0.25]: 6 cm beside the pad axis along tool0 x, at the flange
                                 # (default calibration.tool.CAMERA_OFFSET_XYZ_M)
  nominal_rpy_deg: [0.0, 0.0, 0.0] # degrees, each in [-180, 180]: fixed-axis roll, pitch, yaw (looking along tool0 z)
  tolerance_m: 0.02              # m, in (0, 0.1]: the calibrated mount's distance from the nominal one
  tolerance_deg: 5.0             # degrees, in (0, 45]: the calibrated mount's rotation from the nominal one

workspace:                       # where the grid should lie (base frame) and which grid it is
  nominal_grid_origin_m: [0.226, -0.144, 0.0] # m, each in [-1, 1]: the outer corner of cell (0, 0); the
                                 # calibration's T_base_grid origin must agree within tolerance_m
  tolerance_m: 0.02              # m, in (0, 0.1]
  cell_size_m: 0.0045            # m, in (0, 0.05]: the scenarios' cell size; the calibration's must be the same
  grid_size: 64                  # cells per side, in [2, 1024]; the calibration's must be the same

scene:                           # the real objects and walls
  object_height_m: 0.015         # m, in (0, 0.1]: the objects' height (the simulated ones' too); tiles: below
                                 # width / (2 x friction) or a pressed part tips
  wall_height_m: 0.05            # m, in (0, 0.2] and below object_height_m + motion.travel_height_m (the pad
                                 # travels above the walls)

# The sections below are shared with the simulation and mean the same there (configs/sim.yaml).
planner:
  name: mcts                     # a planner of npmo.policies.planners.PLANNERS (mcts, greedy, greedy-k, ...)
  budget_seconds: 1.0            # s per decision, > 0; null: the planner's own default (no time limit with budget_nodes)
  budget_nodes: null             # MCTS simulations per decision, >= 1; null: the planner's own (400)
  seed: 0                        # planner seed, >= 0
  k: 10                          # greedy-k only: randomized greedy runs per plan, >= 1 (DEFAULT_GREEDY_K)

perception:
  max_attempts: 3                # consecutive failed perceptions (blocking diagnostics) before FAULT, >= 1
  min_confidence: 0.05           # an object estimate below this counts as a failed perception, in [0, 1]
  target_tolerance_mm: 2.0       # mm an object's centre may lie from its target's and still be at its target, > 0, below half a cell
  target_tolerance_deg: 3.0      # degrees it may be turned from its target's yaw (modulo its symmetry), in (0, 7.5)
  pose_sigma_floor_mm: 0.3       # the least one-sigma position uncertainty of a perceived pose when DONE is decided,
                                 # >= 0 (its fit's sigma leaves out perception's systematic error)
  pose_sigma_floor_deg: 0.5      # the same for its yaw, in [0, 7.5)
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
  home_position_m: [0.31, 0.0, 0.30] # m, base frame: the pad's pose for looking, inside safety's box (the camera
                                 # is then about 0.42 m above the table: inside the SR300's 0.2-1.5 m)
  home_yaw_rad: 0.0              # pad yaw at home, rad, in [-2 pi, 2 pi]
  travel_height_m: 0.05          # m the pad stays above object tops while travelling, > 0
  press_depth_m: 0.001           # m below an object's top the pad is commanded to while sliding, in (0, 0.01]
  press_force_n: null            # N the pad presses with while sliding (force mode), in (0, 20], below
                                 # safety.max_contact_force; null: by position (the ur-rtde backend has no
                                 # force mode yet and refuses a path that asks for one)
  travel_speed: 0.15             # m/s, > 0 and <= safety.max_tcp_speed (as are the three speeds below)
  descend_speed: 0.03            # m/s, pressing down onto the object
  slide_speed: 0.05              # m/s, pushing along the path
  lift_speed: 0.05               # m/s, lifting off
  acceleration: 0.5              # m/s^2, > 0 and <= safety.max_tcp_acceleration (and <= robot.stop_deceleration)
  slide_blend_m: 0.001           # m blend radius between slide waypoints, >= 0 and <= safety.max_blend
  waypoint_spacing_cells: 4      # the slide keeps every k-th grid pose of the path (and every corner/rotation change), >= 1
  sweep_clearance_m: null        # m a pushed body's rigid sweep (turns included, true size) keeps from other
                                 # bodies and walls, in [0, 0.002]; a push that sweeps closer is not executed; null: no
                                 # check (the default: see the README's "Rigid-body sweeps")
  close_look_height_m: 0.15      # m, base frame: the pad's height for a close look from straight above objects a look
                                 # left unconfirmed at their targets (the camera 0.12 m higher), in [0.05, 0.5]
  relook_offset_m: 0.05          # m: a failed look is retried from home moved this far, in [0, 0.1]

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

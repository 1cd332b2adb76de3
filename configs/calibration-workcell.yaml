# Hand-eye calibration of the wrist camera at the real workcell (npmo calibrate handeye):
#   npmo calibrate handeye --config configs/calibration-workcell.yaml --workcell configs/ur3_sr300.yaml
# --workcell names the runtime config of the workcell (backend: ur3): the robot (host, TCP offset, timeouts),
# the camera (RealSense serial and mode) and the safety limits every move is checked against, the file npmo run
# takes. The command connects, reads where the arm is, plans the views, lists them and moves only after "yes" is
# typed at a terminal (never from a pipe); the arm returns to where it started, then the calibration file is
# written (never over an older one) and checked against the workcell config's mount and grid tolerances.
# Before: the ChArUco board (printed at exactly the sizes below, glued flat on a rigid plate) lies face up where
# board.origin_in_grid_m says on the grid's nominal place; the arm starts with the tool pointing down about 30 cm
# above the middle of the grid (npmo run's home, motion.home_position_m); nothing else near the arm.
# Every key is shown; those marked (default) may be left out. Lengths in metres, angles in degrees.
backend: workcell                # workcell (the real UR3; asks before moving) | mujoco (simulation, see calibration-sim.yaml)
output_dir: calibrations         # (default) where handeye-<UTC time>.yaml is written; never overwritten

board:                           # the ChArUco board, lying face up on the table
  squares: [8, 6]                # squares along the board's x and y
  square_length_m: 0.03          # measure the printed squares: a scaled print gives a scaled mount
  marker_length_m: 0.0225
  dictionary: DICT_4X4_50        # (default) OpenCV predefined dictionary
  thickness_m: 0.003             # (default) the plate: its face is this far above the table
  origin_in_grid_m: [0.024, 0.234]   # where the board's origin corner (its image's top-left) lies in the grid frame
  yaw_in_grid_deg: 0.0           # (default) the board's x axis from the grid's x axis

workspace:                       # the grid: its size, and roughly where it is (view planning only; the calibration
                                 # measures where it really is from the board)
  cell_size_m: 0.0045            # must be the workcell config's workspace.cell_size_m
  grid_size: 64                  # must be the workcell config's workspace.grid_size
  nominal_origin_m: [0.226, -0.144, 0.0]   # grid origin in the base frame (the workcell config's nominal_grid_origin_m)
  nominal_yaw_deg: 0.0           # (default)

camera:
  nominal_mount_xyz_m: [0.06, 0.0, 0.0]    # T_tool0_camera from the drawings (the colour camera's optical frame:
                                           # x right, y down, z forward); the workcell config's mount.nominal_xyz_m
  nominal_mount_rpy_deg: [0.0, 0.0, 0.0]   # (default)
  intrinsics: camera             # (default) camera: the colour stream's factory intrinsics | calibrate: from the
                                 # same views (use it when the camera reports a distortion OpenCV cannot use)
  distortion_terms: 5            # (default) when calibrating: 0, 4 or 5 coefficients
  nominal_fovy_deg: 54.0         # (default) for planning when the camera reports no intrinsics

views:                           # planned from the arm's start pose; each checked (safety box, speed, reachability
                                 # along the straight path, collisions) before the arm is asked to move
  count: 12                      # (default) views to plan (at least solver.min_views)
  seed: 0                        # (default) same seed, same start pose: the same views
  distance_m: [0.28, 0.40]       # (default) camera to board centre (an SR300's depth works from 0.2 m)
  tilt_deg: [12.0, 32.0]         # (default) optical axis from the board's normal
  roll_deg: 50.0                 # (default) +- about the optical axis
  look_at_jitter_m: 0.025        # (default)
  margin_px: 35.0                # (default) the board's outline this far inside the image (nominal mount)
  pad_clearance_m: 0.08          # (default) the pad stays this far above the board
  candidates: 400                # (default) random candidate poses
  speed_m_s: 0.15                # (default) pad speed between views (also capped by the workcell's safety.max_tcp_speed)
  min_corner_fraction: 0.9       # (default) a view seeing fewer of the corners is dropped

solver:                          # (default values shown) what is accepted as a calibration
  min_views: 6
  min_rotation_deg: 10.0
  min_axis_spread: 0.05
  outlier_px: 2.0
  max_median_px: 1.0
  max_translation_std_mm: 0.5
  max_rotation_std_deg: 0.1

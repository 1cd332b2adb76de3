# Hand-eye calibration of the wrist camera in the simulated workcell (npmo calibrate handeye).
# Every key is shown; those marked (default) may be left out. Lengths in metres, angles in degrees.
backend: mujoco                  # mujoco (simulation) | workcell (the real UR3; asks before moving)
output_dir: calibrations         # (default) where handeye-<UTC time>.yaml is written; never overwritten

board:                           # the ChArUco board, lying face up on the table
  squares: [8, 6]                # squares along the board's x and y
  square_length_m: 0.03
  marker_length_m: 0.0225
  dictionary: DICT_4X4_50        # (default) OpenCV predefined dictionary
  thickness_m: 0.003             # (default) the plate: its face is this far above the table
  origin_in_grid_m: [0.024, 0.234]   # where the board's origin corner (its image's top-left) lies in the grid frame
  yaw_in_grid_deg: 0.0           # (default) the board's x axis from the grid's x axis

workspace:                       # the grid: its size, and roughly where it is (view planning only)
  cell_size_m: 0.0045
  grid_size: 64
  nominal_origin_m: [0.226, -0.144, 0.0]   # grid origin in the base frame
  nominal_yaw_deg: 0.0           # (default)

camera:
  nominal_mount_xyz_m: [0.06, 0.0, 0.0]    # T_tool0_camera from the drawings (optical frame: x right, y down, z forward)
  nominal_mount_rpy_deg: [0.0, 0.0, 0.0]   # (default)
  intrinsics: camera             # (default) camera: as the camera reports them | calibrate: from the same views
  distortion_terms: 5            # (default) when calibrating: 0, 4 or 5 coefficients
  nominal_fovy_deg: 54.0         # (default) for planning when the camera reports no intrinsics

views:
  count: 12                      # (default) views to plan (at least solver.min_views)
  seed: 0                        # (default)
  distance_m: [0.28, 0.40]       # (default) camera to board centre
  tilt_deg: [12.0, 32.0]         # (default) optical axis from the board's normal
  roll_deg: 50.0                 # (default) +- about the optical axis
  look_at_jitter_m: 0.025        # (default)
  margin_px: 35.0                # (default) the board's outline this far inside the image (nominal mount)
  pad_clearance_m: 0.08          # (default) the pad stays this far above the board
  candidates: 400                # (default) random candidate poses
  speed_m_s: 0.15                # (default) pad speed between views
  min_corner_fraction: 0.9       # (default) a view seeing fewer of the corners is dropped

solver:                          # (default values shown) what is accepted as a calibration
  min_views: 6
  min_rotation_deg: 10.0
  min_axis_spread: 0.05
  outlier_px: 2.0
  max_median_px: 1.0
  max_translation_std_mm: 0.5
  max_rotation_std_deg: 0.1

simulation:                      # backend mujoco only: the truth the procedure must find
  true_mount_xyz_m: [0.0617, -0.0024, 0.0041]
  true_mount_rpy_deg: [0.8, -1.1, 1.6]
  board_offset_m: [0.004, -0.003]      # the board's real place vs origin_in_grid_m on the nominal grid
  board_yaw_offset_deg: 1.5
  pixel_noise_levels: 2.0        # Gaussian RGB noise, grey levels
  joint_noise_rad: 5.0e-5        # Gaussian noise on each joint reading
  depth_noise: true
  seed: 0

"""npmo.calibration: robot model (FK, IK, reachability), the workspace on the table, hand-eye calibration."""

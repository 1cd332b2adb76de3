"""npmo.calibration"""

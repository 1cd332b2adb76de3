"""npmo.sim_backend"""

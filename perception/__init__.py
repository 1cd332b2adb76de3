"""npmo.perception"""

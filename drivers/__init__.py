"""npmo.drivers"""

"""npmo.runtime"""

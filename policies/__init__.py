"""npmo.policies"""

"""npmo.policies.planners"""

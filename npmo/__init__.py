"""npmo: non-prehensile multi-object rearrangement runtime."""

__version__ = "0.1.0"

# The grid world as a Gymnasium environment (npmo/policies/gym_env.py: make_registered).
GYM_ENV_ID = "npmo/Rearrangement-v0"
GYM_MAX_EPISODE_STEPS = 200  # step() calls: 4 x the grid world's 50 legal moves, illegal tries included


def _register_gymnasium_env() -> None:
    """``gymnasium.make("npmo/Rearrangement-v0")`` after ``import npmo``: registered by name, so the
    environment's modules (the grid world's kernels) load only when one is made."""
    try:
        import gymnasium
    except ImportError:  # npmo's runtime works without it
        return
    if GYM_ENV_ID not in gymnasium.registry:
        gymnasium.register(GYM_ENV_ID, entry_point="npmo.policies.gym_env:make_registered",
                           max_episode_steps=GYM_MAX_EPISODE_STEPS)


_register_gymnasium_env()

"""The MaskablePPO example of the docs (docs/maskable_ppo.py) runs at a tiny size: it learns on the
registered env and, masked, never takes an illegal action."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np

EXAMPLE = Path(__file__).resolve().parent.parent / "docs" / "maskable_ppo.py"


def load_example():
    spec = importlib.util.spec_from_file_location("maskable_ppo", EXAMPLE)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_example_trains_and_its_masked_policy_only_takes_legal_actions():
    example = load_example()
    model, env = example.train(steps=128, objects=3, n_steps=64, batch_size=32)
    assert model.num_timesteps >= 128
    obs, info = env.reset(seed=5)
    for _ in range(20):
        mask = env.unwrapped.action_masks()
        action, _ = model.predict(obs, action_masks=mask, deterministic=True)
        assert mask[int(action)]
        obs, _reward, terminated, truncated, info = env.step(int(action))
        assert info["legal"]
        if terminated or truncated:
            break
    result = example.evaluate(model, env, episodes=2)
    assert result["episodes"] == 2 and 0.0 <= result["success_rate"] <= 1.0 and np.isfinite(result["mean_steps"])

"""A MaskablePPO baseline (sb3-contrib) on npmo's registered Gymnasium env, in a few thousand steps.

    python docs/maskable_ppo.py --steps 4096 --objects 5

The env (``npmo/Rearrangement-v0``) gives the compact observation (uint8 masks, channels first)
and ``action_masks()``, the legal flat actions, which MaskablePPO samples within: the agent never
tries an illegal push. The masks are 0/1 already, so the CNN is told not to divide them by 255.
This is a baseline to compare against, not the paper's network: a few thousand steps of a generic
CNN policy solve the small scenes only now and then (the printed success rate says how often).
"""

from __future__ import annotations

import argparse

import gymnasium
import numpy as np

import npmo  # noqa: F401  (registers npmo/Rearrangement-v0)


def train(steps: int, objects: int, seed: int = 0, n_steps: int = 256, batch_size: int = 64):
    """A MaskablePPO model trained for ``steps`` environment steps on ``objects``-object scenes."""
    from sb3_contrib import MaskablePPO

    env = gymnasium.make(npmo.GYM_ENV_ID, objects=objects)
    model = MaskablePPO("CnnPolicy", env, n_steps=n_steps, batch_size=batch_size, seed=seed, verbose=0,
                        policy_kwargs={"normalize_images": False}, device="cpu")
    model.learn(total_timesteps=steps)
    return model, env


def evaluate(model, env, episodes: int, seed: int = 1_000_000) -> dict:
    """Success rate and mean steps of the masked greedy policy on ``episodes`` new scenes."""
    solved, steps = 0, []
    for k in range(episodes):
        obs, info = env.reset(seed=seed + k)
        done = False
        t = 0
        while not done:
            action, _ = model.predict(obs, action_masks=env.unwrapped.action_masks(), deterministic=True)
            obs, _reward, terminated, truncated, info = env.step(int(action))
            done = terminated or truncated
            t += 1
        solved += bool(info.get("success"))
        steps.append(t)
    return {"episodes": episodes, "success_rate": solved / episodes, "mean_steps": float(np.mean(steps))}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=4096)
    parser.add_argument("--objects", type=int, default=5)
    parser.add_argument("--episodes", type=int, default=20, help="evaluation scenes")
    args = parser.parse_args()
    model, env = train(args.steps, args.objects)
    print(evaluate(model, env, args.episodes))


if __name__ == "__main__":
    main()

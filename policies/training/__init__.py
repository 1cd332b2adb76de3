"""Training the policy-value network: expert data (``dataset``), imitation (``imitation``), PPO (``ppo``).

Each algorithm is one readable file with its hyperparameters in a dataclass at the top
(``DatasetConfig``, ``ILConfig``, ``PPOConfig``); ``curves`` plots the training curves.
"""

"""Training and evaluation of learned coverage policies.

- ``python -m training.train_ppo``: parameter-shared PPO (stable-baselines3).
- ``python -m training.evaluate --model PATH``: score policies (SB3 ``model.zip`` or RLlib
  checkpoints) beside the paper's controllers on the baselines' seeds.
- ``python -m training.train_rllib``: parameter-shared PPO through Ray RLlib.
"""

"""Reinforcement learning: the actor-critic and policy files, PPO, collectors, checkpoints, the training loop and
the gait prior. Importing the package imports no torch, nor does `rl.resolve` (until a policy file is loaded)."""

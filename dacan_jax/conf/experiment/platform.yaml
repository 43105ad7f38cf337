# @package _global_
# Platform (Masson, Ranchod and Konidaris 2016; the hybrid-platform package, pip install -e ".[platform]"):
# run, hop or leap, each with one parameter; a 9-number state; the return lies in [0, 1].
# The budget and schedule are those of the MP-DQN authors' Platform runs (Bester, James and Konidaris 2019):
# 20,000 training episodes, an update every step from the 500th, batch 128, a replay memory of 10,000.
# Each agent's widths and discount for it are in experiment_agent/platform_<agent>.yaml.
env:
  # dacan_jax.envs.platform: the hybrid-platform package's Platform-v0 transition for transition (bitwise, for a
  # seed and the actions), 4-5x faster; env.id=gym_platform:Platform-v0 runs on the package's own.
  id: dacan_jax/Platform-v0
train:
  total_episodes: 20000
  total_steps: 1000000  # a cap; 20,000 episodes take far fewer steps
  learning_starts: 500
  train_freq: 1
  batch_size: 128
  log_every_updates: 1000
buffer:
  capacity: 10000
checkpoint:
  every_steps: 50000

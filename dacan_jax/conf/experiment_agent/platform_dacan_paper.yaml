# @package _global_
# On Platform's 9-number state: MLP widths of 128 (those of the MP-DQN authors' Platform networks) and
# Platform's discount 0.9, as for P-DQN and MP-DQN; every other value is the agent's own.
agent:
  gamma: 0.9
  torso_features: 128
  actor_to_critic: 128

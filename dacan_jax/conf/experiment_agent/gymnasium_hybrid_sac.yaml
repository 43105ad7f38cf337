# @package _global_
# On state vectors: MLP widths of 256 in place of the frames' 1568; every other value is the agent's own.
agent:
  torso_features: 256
  actor_to_critic: 256

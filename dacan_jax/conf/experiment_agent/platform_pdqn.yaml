# @package _global_
# MP-DQN's Platform runs start the parameter network at run 3, hop 10 and leap 400, which the action
# scaling puts at these values in [-1, 1] (2 (x - low) / (high - low) - 1 with bounds 30, 720 and 430).
agent:
  initial_parameters: [-0.8, -0.97222, 0.86047]

# @package _global_
# Deadly Corridor with three continuous actions, turn, walk and strafe (degrees and movement units per tic),
# and the discrete choice of shooting: NoOp or Shoot. Everything else as experiment=deadly_corridor.
# For DACAN, Hybrid SAC and NNC (DDQN's turn table and DDPG's and MADDPG's thresholds cannot walk continuously).
defaults:
  - deadly_corridor
env:
  discrete_actions: [NoOp, Shoot]
  num_continuous: 3
  continuous_buttons: [TURN_LEFT_RIGHT_DELTA, MOVE_FORWARD_BACKWARD_DELTA, MOVE_LEFT_RIGHT_DELTA]

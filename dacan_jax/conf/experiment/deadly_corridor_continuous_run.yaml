# @package _global_
# Deadly Corridor as experiment=deadly_corridor_continuous (turn, walk and strafe as n = 3 continuous actions, NoOp or
# Shoot discrete, +100 a kill in the stored reward) at running speed: 50 movement units a tic, Doom's running speed
# and the engine's cap, with an update every 8 agent steps. DACAN's highest configuration on the scenario at 200,000
# agent steps (experiments/README.md, deadly_corridor_200k.sh lane N): greedy 832.56, 1,037.65, 816.98 over 20
# episodes on seeds 0-2 (849.15, 1,003.14, 824.15 over 100), against experiment=deadly_corridor's 966.76, 518.62,
# 620.49 (736.22, 707.17, 760.31). For DACAN, Hybrid SAC and NNC, as deadly_corridor_continuous.
defaults:
  - deadly_corridor_continuous
env:
  max_move_forward_backward: 50
  max_move_left_right: 50
train:
  train_freq: 8

# NNC: an independent DDQN (discrete actions) and DDPG (continuous actions).
defaults:
  - nnc_schema
  - _self_
name: nnc
gamma: 0.99
tau: 0.005  # paper: 0.001 (DACAN's default, so both are tuned alike)
learning_rate: 2.5e-4  # section 10
max_grad_norm: 10.0  # paper: none
target_update_period: 1000  # DDQN's, section 10
epsilon_start: 1.0
epsilon_end: 0.1
epsilon_decay_updates: 12500  # paper: not given
shared_torso: true
noise:
  kind: simplex  # section 10
  scale: 0.2

# NNC exactly as section 10 gives it (tau 0.001, simplex noise, no clipping).
defaults:
  - nnc_schema
  - _self_
name: nnc
gamma: 0.99
tau: 0.001
learning_rate: 2.5e-4
max_grad_norm: null
target_update_period: 1000
epsilon_start: 1.0
epsilon_end: 0.1
epsilon_decay_updates: 12500  # paper: not given
shared_torso: true
noise:
  kind: simplex
  scale: 0.2
n_step: 1

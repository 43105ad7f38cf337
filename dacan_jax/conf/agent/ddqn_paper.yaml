# DDQN exactly as section 10 gives it (no gradient clipping).
defaults:
  - ddqn_schema
  - _self_
name: ddqn
gamma: 0.99
learning_rate: 2.5e-4
max_grad_norm: null
target_update_period: 1000
epsilon_start: 1.0
epsilon_end: 0.1
epsilon_decay_updates: 12500  # paper: not given
n_step: 1

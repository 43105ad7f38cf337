# Double DQN over the experiment's discrete actions and discretised turns (env.discretised_turns).
defaults:
  - ddqn_schema
  - _self_
name: ddqn
gamma: 0.99
learning_rate: 2.5e-4  # section 10
max_grad_norm: 10.0  # paper: none
target_update_period: 1000  # section 10: hard copy every 1000 updates
epsilon_start: 1.0  # section 10
epsilon_end: 0.1  # section 10
epsilon_decay_updates: 12500  # paper: not given (50,000 agent steps at train_freq 4)

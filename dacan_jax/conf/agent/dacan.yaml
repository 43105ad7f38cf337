# DACAN with the defaults that learn; every departure from section 10 is in the README's Faithfulness.
defaults:
  - dacan_schema
  - _self_
name: dacan
gamma: 0.99
tau: 0.005  # paper: 0.001
critic_learning_rate: 2.5e-4  # paper: 1e-7
actor_learning_rate: 2.5e-4  # paper: 1e-7
max_grad_norm: 10.0  # paper: none
entropy_coef: 0.0
discrete_epsilon: 0.1  # paper: 0
shared_torso: true
noise:
  kind: simplex
  scale: 0.2
discrete_actor_loss: sampled  # the paper's; "expected" sums over every discrete action

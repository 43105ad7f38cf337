# DDPG exactly as section 10 gives it (tau 0.001, simplex noise, no clipping).
defaults:
  - ddpg_schema
  - _self_
name: ddpg
gamma: 0.99
tau: 0.001
critic_learning_rate: 2.5e-4
actor_learning_rate: 2.5e-4
max_grad_norm: null
shared_torso: true
noise:
  kind: simplex
  scale: 0.2
n_step: 1

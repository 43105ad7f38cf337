# DACAN exactly as section 10 gives it (learning rate 1e-7, tau 0.001, simplex noise, no clipping).
defaults:
  - dacan_schema
  - _self_
name: dacan
gamma: 0.99
tau: 0.001
critic_learning_rate: 1.0e-7
actor_learning_rate: 1.0e-7
max_grad_norm: null
entropy_coef: 0.0
discrete_epsilon: 0.0
shared_torso: true
noise:
  kind: simplex
  scale: 0.2
discrete_actor_loss: sampled
n_step: 1
critic_trunk: 0  # the paper's actor-to-critic layer
critic_heads: 1
augmentation: none
noise_decay_updates: 0
actor_to_critic: 1568  # the paper's actor-to-critic layer width

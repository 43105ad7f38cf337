# Hybrid SAC with SAC's values and no gradient clipping.
defaults:
  - hybrid_sac_schema
  - _self_
name: hybrid_sac
gamma: 0.99
tau: 0.005
critic_learning_rate: 3.0e-4
actor_learning_rate: 3.0e-4
alpha_learning_rate: 3.0e-4
max_grad_norm: null
initial_alpha: 0.1
target_entropy_continuous_per_dim: -1.0
target_entropy_discrete_ratio: 0.5
n_step: 1

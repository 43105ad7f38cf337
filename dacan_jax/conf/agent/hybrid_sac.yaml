# Hybrid SAC (Delalleau et al. 2019): twin critics, softmax + squashed Gaussian policy, two auto-tuned temperatures.
defaults:
  - hybrid_sac_schema
  - _self_
name: hybrid_sac
gamma: 0.99
tau: 0.005  # SAC
critic_learning_rate: 3.0e-4  # SAC
actor_learning_rate: 3.0e-4
alpha_learning_rate: 3.0e-4
max_grad_norm: 10.0  # as DACAN's default; SAC: none
initial_alpha: 0.1
target_entropy_continuous_per_dim: -1.0  # SAC: -dim(A)
target_entropy_discrete_ratio: 0.5  # of log(k)

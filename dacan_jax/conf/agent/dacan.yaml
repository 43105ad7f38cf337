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
discrete_epsilon: 0.1  # paper: 0
shared_torso: true
noise:
  kind: simplex
  scale: 0.2
discrete_actor_loss: expected  # paper: sampled (-log pi(a_i|s_i) A at the stored action)
# The five below (with env.render_hud) learn more than twice as many kills on Defend The Center by 100,000
# steps as the paper's critic and one-step targets did (experiments/README.md, the ablation).
entropy_coef: 0.01  # paper: none
n_step: 3  # paper: 1
critic_trunk: 50  # DrQ-v2's trunk before a_c joins; paper: 0, the actor-to-critic layer
actor_to_critic: 1024  # the trunk critic's hidden width; paper: 1568 (its actor-to-critic layer)
critic_heads: 2  # clipped double Q; paper: 1

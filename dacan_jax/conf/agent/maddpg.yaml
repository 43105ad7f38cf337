# MADDPG: one tanh output per button (pressed when > 0) and per continuous action.
defaults:
  - maddpg_schema
  - _self_
name: maddpg
gamma: 0.99
tau: 0.005  # paper: 0.001 (DACAN's default, so both are tuned alike)
critic_learning_rate: 2.5e-4  # section 10
actor_learning_rate: 2.5e-4  # section 10
max_grad_norm: 10.0  # paper: none
shared_torso: true
noise:
  kind: simplex  # section 10
  scale: 0.2

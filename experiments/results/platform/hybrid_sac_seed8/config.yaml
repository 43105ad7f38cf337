seed: 8
resume: /work/runs/platform/hybrid_sac_seed8
logger: tensorboard
wandb:
  project: dacan_jax
  entity: null
  group: null
env:
  num_envs: 1
  reward_scale: 1.0
  id: dacan_jax/Platform-v0
  kwargs: {}
  scenario: defend_the_center
  discrete_actions: null
  num_continuous: 1
  continuous_buttons: null
  max_turn_degrees: 10.0
  max_look_degrees: 10.0
  max_move_forward_backward: 25.0
  max_move_left_right: 25.0
  frame_skip: 4
  frame_stack: 4
  frame_height: 80
  frame_width: 80
  screen_resolution: RES_160X120
  episode_timeout: null
  discretised_turns: null
  discretised_turn_step: null
  turn_combine: union
  render_hud: false
  rgb: false
agent:
  name: hybrid_sac
  gamma: 0.9
  tau: 0.005
  critic_learning_rate: 0.0003
  actor_learning_rate: 0.0003
  alpha_learning_rate: 0.0003
  max_grad_norm: 10.0
  initial_alpha: 0.1
  target_entropy_continuous_per_dim: -1.0
  target_entropy_discrete_ratio: 0.5
  torso_features: 128
  actor_to_critic: 128
  n_step: 1
train:
  total_steps: 1000000
  total_episodes: 20000
  learning_starts: 500
  train_freq: 1
  batch_size: 128
  log_every_updates: 1000
  overlap: false
  max_nonfinite_updates: 20
buffer:
  capacity: 10000
checkpoint:
  every_steps: 50000
  keep: 2
  save_buffer: true

seed: 9
resume: null
logger: tensorboard
wandb:
  project: dacan_jax
  entity: null
  group: null
env:
  num_envs: 1
  reward_scale: 1.0
  kill_reward: 0.0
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
  name: dacan
  gamma: 0.9
  tau: 0.005
  critic_learning_rate: 0.00025
  actor_learning_rate: 0.00025
  max_grad_norm: 10.0
  entropy_coef: 0.01
  discrete_epsilon: 0.1
  shared_torso: true
  discrete_actor_loss: expected
  torso_features: 128
  actor_to_critic: 128
  noise:
    kind: simplex
    scale: 0.2
    simplex_frequency: 0.1
    ou_theta: 0.15
    ou_dt: 1.0
  n_step: 1
  critic_trunk: 50
  critic_heads: 2
  noise_decay_updates: 0
  noise_final_fraction: 0.1
  augmentation: none
  multipass: false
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

seed: 2
resume: null
logger: tensorboard
wandb:
  project: dacan_jax
  entity: null
  group: null
env:
  num_envs: 1
  reward_scale: 0.01
  scenario: deadly_corridor
  discrete_actions:
  - NoOp
  - Shoot
  - WalkAndShoot
  - Walk
  num_continuous: 1
  max_turn_degrees: 10.0
  max_look_degrees: 10.0
  frame_skip: 4
  frame_stack: 4
  frame_height: 80
  frame_width: 80
  screen_resolution: RES_160X120
  episode_timeout: null
  discretised_turns:
  - -8.0
  - -4.0
  - -2.0
  - 2.0
  - 4.0
  - 8.0
  discretised_turn_step: null
  turn_combine: union
  render_hud: true
  rgb: false
agent:
  name: ddpg
  gamma: 0.99
  tau: 0.005
  critic_learning_rate: 0.00025
  actor_learning_rate: 0.00025
  max_grad_norm: 10.0
  shared_torso: true
  torso_features: 1568
  actor_to_critic: 1568
  noise:
    kind: simplex
    scale: 0.2
    simplex_frequency: 0.1
    ou_theta: 0.15
    ou_dt: 1.0
  stacked_apply: unroll
  n_step: 1
train:
  total_steps: 250000
  total_episodes: 2500
  learning_starts: 5000
  train_freq: 4
  batch_size: 32
  log_every_updates: 250
  overlap: false
  max_nonfinite_updates: 20
buffer:
  capacity: 100000
checkpoint:
  every_steps: 10000
  keep: 2
  save_buffer: true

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
  kill_reward: 100.0
  damage_penalty: 0.0
  skill_curriculum: []
  skill_stage_steps: 0
  id: null
  kwargs: {}
  scenario: deadly_corridor
  discrete_actions:
  - NoOp
  - Shoot
  num_continuous: 3
  continuous_buttons:
  - TURN_LEFT_RIGHT_DELTA
  - MOVE_FORWARD_BACKWARD_DELTA
  - MOVE_LEFT_RIGHT_DELTA
  max_turn_degrees: 10.0
  max_look_degrees: 10.0
  max_move_forward_backward: 50.0
  max_move_left_right: 50.0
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
  doom_skill: null
  health_bar: false
agent:
  name: dacan
  gamma: 0.99
  tau: 0.005
  critic_learning_rate: 0.0005
  actor_learning_rate: 0.0005
  max_grad_norm: 10.0
  entropy_coef: 0.01
  discrete_epsilon: 0.1
  shared_torso: true
  discrete_actor_loss: expected
  torso_features: 1568
  actor_to_critic: 1024
  noise:
    kind: simplex
    scale: 0.2
    simplex_frequency: 0.1
    ou_theta: 0.15
    ou_dt: 1.0
  n_step: 3
  critic_trunk: 50
  critic_heads: 2
  noise_decay_updates: 0
  noise_final_fraction: 0.1
  augmentation: none
  multipass: false
  continuous_bound: tanh
train:
  total_steps: 200000
  total_episodes: null
  learning_starts: 5000
  train_freq: 8
  batch_size: 32
  log_every_updates: 250
  overlap: false
  max_nonfinite_updates: 20
  eval_every_steps: 0
  eval_episodes: 10
buffer:
  capacity: 100000
checkpoint:
  every_steps: 10000
  keep: 2
  save_buffer: true

seed: 0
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
  name: hybrid_sac
  gamma: 0.99
  tau: 0.005
  critic_learning_rate: 0.0003
  actor_learning_rate: 0.0003
  alpha_learning_rate: 0.0003
  max_grad_norm: 10.0
  initial_alpha: 0.1
  target_entropy_continuous_per_dim: -1.0
  target_entropy_discrete_ratio: 0.5
  torso_features: 1568
  actor_to_critic: 1568
  n_step: 1
train:
  total_steps: 100000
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

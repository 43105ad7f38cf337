# @package _global_
# Paper section 6, "Comparing to DDQN in big action spaces": NoOp and Shoot, turning continuous.
env:
  scenario: defend_the_center
  discrete_actions: [NoOp, Shoot]
  max_turn_degrees: 10.0  # "restricted to a maximum update of 10 degrees pr. game tick"
  # DDQN's turns (section 6): {-10, -9.9, .., 9.9, 10} but 0, each with NoOp (union: 2 + 200 actions)
  discretised_turn_step: 0.1
  turn_combine: union
  frame_skip: 4
  frame_stack: 4
  frame_height: 80
  frame_width: 80
  render_hud: true  # the scenario's status bar (health, ammo) in the frames; the paper: not said
buffer:
  capacity: 100000  # section 10: experience replay max size
train:
  batch_size: 32  # section 10

# @package _global_
# Paper section 6: NoOp, Shoot, WalkAndShoot, Walk, turning continuous.
env:
  scenario: deadly_corridor
  discrete_actions: [NoOp, Shoot, WalkAndShoot, Walk]
  # DDQN's turns (section 6): offsets {-8, -4, -2, 2, 4, 8} degrees, each with NoOp (union: 4 + 6 actions)
  discretised_turns: [-8, -4, -2, 2, 4, 8]
  render_hud: true  # the scenario's status bar (health, ammo) in the frames; the paper: not said

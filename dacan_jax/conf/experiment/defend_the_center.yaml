# @package _global_
# Paper section 6, "Comparing to DDQN in big action spaces": NoOp and Shoot, turning continuous.
env:
  scenario: defend_the_center
  discrete_actions: [NoOp, Shoot]
  # DDQN's turns (section 6): {-10, -9.9, .., 9.9, 10} but 0, each with NoOp (union: 2 + 200 actions)
  discretised_turn_step: 0.1
  render_hud: true  # the scenario's status bar (health, ammo) in the frames; the paper: not said

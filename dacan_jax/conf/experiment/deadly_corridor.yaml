# @package _global_
# Paper section 6: NoOp, Shoot, WalkAndShoot, Walk, turning continuous.
env:
  scenario: deadly_corridor
  discrete_actions: [NoOp, Shoot, WalkAndShoot, Walk]
  # DDQN's turns (section 6): offsets {-8, -4, -2, 2, 4, 8} degrees, each with NoOp (union: 4 + 6 actions)
  discretised_turns: [-8, -4, -2, 2, 4, 8]
  render_hud: true  # the scenario's status bar (health, ammo) in the frames; the paper: not said
  # Rewards enter the replay buffer times 0.01, for every agent (returns are reported raw): the scenario's returns
  # run to ~2,000 (distance toward the vest, -100 at death), and 0.01 keeps the TD targets near 1. The one Deadly
  # Corridor run that learned steadily used it. The paper does not scale rewards (README, Faithfulness).
  reward_scale: 0.01
  # +100 for each kill enters the replay buffer (1 after the 0.01 scale; the size of the scenario's death penalty),
  # for every agent; the returns reported, trained on or evaluated, stay the scenario's own. The scenario pays only
  # for distance, and an episode's kills decide how far it gets (experiments/README.md, why DACAN plateaus). DACAN's
  # default with it against without, 200,000 agent steps, seeds 0-2: greedy 869.50, 490.76, 831.32 against 565.04,
  # 438.84, 531.96. env.kill_reward=0 trains on the scenario's own reward, as the paper (README, Faithfulness).
  kill_reward: 100

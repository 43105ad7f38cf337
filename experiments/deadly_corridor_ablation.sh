#!/usr/bin/env bash
# Deadly Corridor, DACAN's default against one change at a time (issue: Deadly Corridor past the paper), 2 seeds,
# 100,000 agent steps a run, 20 greedy episodes at the end, in two lanes that share the machine:
# `bash experiments/deadly_corridor_ablation.sh A` (seed 0) and `... B` (seed 1), each in the background. Lane C is
# seed 2, for a third seed of the arms that ARMS names: `ARMS=default bash ... C` and `ARMS=rgb bash ... C` at once;
# lanes D and E are seeds 3 and 4, for five seeds of the arms ARMS names (`ARMS="default kill_reward_100" bash ... D`).
#
# As experiments/fig3.sh: each run trains into $RUNS/<name>, is evaluated and summarised into $RESULTS/<name>/; a run
# with a summary.json is skipped, one with a checkpoint resumes. Run from a checkout of a fixed commit.
set -uo pipefail
cd "$(dirname "$0")/.."

EXPERIMENT=deadly_corridor
EVAL_EPISODES=20
BUDGET=(train.total_steps=100000)
LANES="A B C D E"
# shellcheck source=experiments/lane.sh
. experiments/lane.sh
grid deadly_corridor_ablation "${1:-}"

case "$1" in
  A) seed=0 ;;
  B) seed=1 ;;
  C) seed=2 ;;
  D) seed=3 ;;
  E) seed=4 ;;
esac
# Each arm is the default of the time (agent=dacan, experiment=deadly_corridor, without the kill reward that
# experiment=deadly_corridor has since taken: env.kill_reward=0) with one change; a lane goes through the arms in this
# order, so that two lanes stopped part-way leave every finished arm with both seeds.
run "default_seed$seed" agent=dacan env.kill_reward=0 "seed=$seed"
run "kill_reward_100_seed$seed" agent=dacan env.kill_reward=100 "seed=$seed"  # +1 a kill at the 0.01 reward scale
EXPERIMENT=deadly_corridor_continuous run "continuous_movement_seed$seed" agent=dacan env.kill_reward=0 "seed=$seed"  # n = 3: turn, walk, strafe
run "shift_augmentation_seed$seed" agent=dacan env.kill_reward=0 agent.augmentation=shift "seed=$seed"
run "rgb_seed$seed" agent=dacan env.kill_reward=0 env.rgb=true "seed=$seed"
run "n_step_5_seed$seed" agent=dacan env.kill_reward=0 agent.n_step=5 "seed=$seed"
run "entropy_0.03_seed$seed" agent=dacan env.kill_reward=0 agent.entropy_coef=0.03 "seed=$seed"
run "frame_skip_2_seed$seed" agent=dacan env.kill_reward=0 env.frame_skip=2 "seed=$seed"
run "damage_penalty_1_seed$seed" agent=dacan env.kill_reward=0 env.damage_penalty=1 "seed=$seed"  # -1 a point of health lost
# Doom's skill 1, then 3, for 25,000 steps each, then the scenario's own 5 (Nightmare), which evaluate plays
run "skill_curriculum_seed$seed" agent=dacan env.kill_reward=0 "env.skill_curriculum=[1,3]" env.skill_stage_steps=25000 "seed=$seed"
# an update every 2 agent steps in place of 4: twice the updates (and the samples replayed) for the same experience
run "train_freq_2_seed$seed" agent=dacan env.kill_reward=0 train.train_freq=2 "seed=$seed"
# the kill reward at three times the size: +3 a kill at the 0.01 reward scale, above the kill_reward_100 arm's +1
run "kill_reward_300_seed$seed" agent=dacan env.kill_reward=300 "seed=$seed"
# Arms on today's default, the kill reward (env.kill_reward=100, experiment=deadly_corridor's own since the arms above
# ran), with one change; their reference is kill_reward_100 above. Twice the learning rate of both the critic and
# the actors: the kill reward's training return still climbs, slowly, from step 50,000 to 200,000.
run "kill_reward_100_lr_5e-4_seed$seed" agent=dacan env.kill_reward=100 agent.critic_learning_rate=5e-4 agent.actor_learning_rate=5e-4 "seed=$seed"
# A longer horizon: gamma 0.995 in place of 0.99 (with the 3-step returns), for an episode that pays for distance
# walked only after the monsters in front are dead.
run "kill_reward_100_gamma_0.995_seed$seed" agent=dacan env.kill_reward=100 agent.gamma=0.995 "seed=$seed"
# Four times the learning rates (1e-3), the next step past the lr_5e-4 arm.
run "kill_reward_100_lr_1e-3_seed$seed" agent=dacan env.kill_reward=100 agent.critic_learning_rate=1e-3 agent.actor_learning_rate=1e-3 "seed=$seed"
# Finer aim: the turn's maximum halved, 5 degrees a tic (20 an agent step at frame skip 4) in place of the paper's 10,
# so the same tanh output and exploration noise (scale 0.2) move the aim half as far; DDQN's turn table (up to 8
# degrees) does not fit under it and DACAN does not use it.
run "kill_reward_100_max_turn_5_seed$seed" agent=dacan env.kill_reward=100 env.max_turn_degrees=5 env.discretised_turns=null "seed=$seed"
# DrQ's random shift (pad 4, per sample, of s and s' inside update_step) on the kill reward: the shift_augmentation arm
# on today's default, at the same cost an update.
run "kill_reward_100_shift_seed$seed" agent=dacan env.kill_reward=100 agent.augmentation=shift "seed=$seed"
# DrQ's recipe (Kostrikov et al. 2020): the random shift of the shift_augmentation arm together with the higher
# replay ratio of train_freq_2 (an update every 2 agent steps), which the augmentation lets a pixel critic take
# without overfitting; each alone, on the default without the kill reward, did not rise above it.
run "kill_reward_100_shift_train_freq_2_seed$seed" agent=dacan env.kill_reward=100 agent.augmentation=shift train.train_freq=2 "seed=$seed"
# Finer aim in training: the turn's exploration noise (simplex, scale 0.2: ~8 degrees an agent step, drifting over
# ~10 steps) falls linearly to a tenth of it over 20,000 updates (by agent step 85,000 of 100,000), against monsters
# a few degrees wide down the corridor that die to one hit (in scripted episodes each kill took one: HITCOUNT = KILLCOUNT).
run "kill_reward_100_noise_decay_seed$seed" agent=dacan env.kill_reward=100 agent.noise_decay_updates=20000 agent.noise_final_fraction=0.1 "seed=$seed"
# The same decay, four times as fast: to a tenth over 5,000 updates (by agent step 25,000), so that three quarters of
# the run explore at ~0.8 degrees an agent step; the step that tells whether less turn noise, sooner, aims better.
run "kill_reward_100_noise_decay_5000_seed$seed" agent=dacan env.kill_reward=100 agent.noise_decay_updates=5000 agent.noise_final_fraction=0.1 "seed=$seed"
# The turn's maximum doubled to 20 degrees a tic (80 an agent step at frame skip 4), the other side of
# kill_reward_100_max_turn_5 (261.26 on seed 0 against the kill reward's 401.28): the same tanh output and noise turn
# twice as far, to face a monster beside the player in one agent step; DDQN's turn table (up to 8 degrees) fits under it.
run "kill_reward_100_max_turn_20_seed$seed" agent=dacan env.kill_reward=100 env.max_turn_degrees=20 "seed=$seed"
# The critic's trunk (DrQ-v2's Linear -> LayerNorm -> tanh that the state's 1,568 features pass before a_c joins) at
# 256 wide in place of 50: Deadly Corridor's frames hold six monsters, walls and the vest where Defend The Center's
# hold a ring of them; the actors read the shared torso, not the trunk, so only the critic widens.
run "kill_reward_100_critic_trunk_256_seed$seed" agent=dacan env.kill_reward=100 agent.critic_trunk=256 "seed=$seed"
# kill_reward_100 again with 20 greedy episodes on the validation seeds every 10,000 steps (train.eval_every_steps):
# the same training step for step, and best/ holds the checkpoint they rate highest, which the lane also evaluates on
# evaluate's seeds: what picking a run's checkpoint by validation gives over taking its last.
run "kill_reward_100_evals_seed$seed" agent=dacan env.kill_reward=100 train.eval_every_steps=10000 train.eval_episodes=20 "seed=$seed"
# Eight frames in the state in place of four (32 tics, about 0.9 s, at frame skip 4): the player dies to the monsters
# it has passed, which leave its 90-degree view within a few agent steps; a longer stack keeps them in the state longer.
run "kill_reward_100_frame_stack_8_seed$seed" agent=dacan env.kill_reward=100 env.frame_stack=8 "seed=$seed"
# Four times the minibatch (128 in place of the paper's 32) at the same update rate: each update averages the TD
# error over four times the transitions, and each transition is replayed four times as often (32 samples an agent
# step in place of 8); DrQ-v2 (Yarats et al. 2021) learns pixel control with 256. An update costs ~2.2x (the
# benchmark's "batch 128" row).
run "kill_reward_100_batch_128_seed$seed" agent=dacan env.kill_reward=100 train.batch_size=128 "seed=$seed"
# The player's health legible: a bar over each frame's top 2 rows (env.health_bar), where the HUD's digits are a
# few pixels at 80x80; greedy episodes lose 18-84 of their 100 points (median 48) to the first two monsters and then live on what
# is left, which the critic could not see.
run "kill_reward_100_health_bar_seed$seed" agent=dacan env.kill_reward=100 env.health_bar=true "seed=$seed"
# Half the updates: one every 8 agent steps in place of 4, 4 samples replayed an agent step in place of 8, the other
# side of kill_reward_100_batch_128 (32 samples an agent step, far below the kill reward alone on both seeds).
run "kill_reward_100_train_freq_8_seed$seed" agent=dacan env.kill_reward=100 train.train_freq=8 "seed=$seed"
# Running in place of walking: Run and RunAndShoot (MOVE_FORWARD with Doom's SPEED button, twice the walking speed)
# in place of Walk and WalkAndShoot, the same four discrete actions otherwise. Straight ahead at Nightmare, running
# returns 591.49 where walking returns 189.12 (results/deadly_corridor_constant_policy.md): the monsters have half the
# time to shoot a player that crosses the corridor twice as fast.
run "kill_reward_100_run_seed$seed" agent=dacan env.kill_reward=100 "env.discrete_actions=[NoOp,Shoot,RunAndShoot,Run]" "seed=$seed"
# The two arms above the kill reward on both seeds, together: running (kill_reward_100_run) and an update every 8
# agent steps (kill_reward_100_train_freq_8).
run "kill_reward_100_run_train_freq_8_seed$seed" agent=dacan env.kill_reward=100 "env.discrete_actions=[NoOp,Shoot,RunAndShoot,Run]" train.train_freq=8 "seed=$seed"
# Frames at 96x128 in place of 80x80 (the engine renders 160x120; the paper squares it to 80x80), on an update every
# 8 agent steps (kill_reward_100_train_freq_8, its reference), since an update at 96x128 costs ~2.5x: a monster down the
# corridor is a few pixels at 80x80, and the torso's VALID convolutions give 8x12 in place of 6x6 positions.
run "kill_reward_100_train_freq_8_frame_96x128_seed$seed" agent=dacan env.kill_reward=100 train.train_freq=8 env.frame_height=96 env.frame_width=128 "seed=$seed"
# Walking and running both in the discrete set (k = 6: NoOp, Shoot, WalkAndShoot, Walk, RunAndShoot, Run), on an update
# every 8 agent steps (its reference: kill_reward_100_run_train_freq_8): running crosses the corridor in ~20 greedy
# steps and dies at x = 800-1,000 to the last pair of monsters, walking reaches the vest more often; with both, the
# actor may run through the first monsters and walk while it fights the last.
run "kill_reward_100_walk_run_train_freq_8_seed$seed" agent=dacan env.kill_reward=100 "env.discrete_actions=[NoOp,Shoot,WalkAndShoot,Walk,RunAndShoot,Run]" train.train_freq=8 "seed=$seed"
# Colour frames on running and an update every 8 agent steps (its reference: kill_reward_100_run_train_freq_8): rgb
# rose above the default on both of its seeds at 100,000 steps (584.95, 646.85 against 357.19, 455.83), the largest
# single-arm rise, but was never tried on the kill reward with running; the monsters' red against the grey corridor.
run "kill_reward_100_run_train_freq_8_rgb_seed$seed" agent=dacan env.kill_reward=100 "env.discrete_actions=[NoOp,Shoot,RunAndShoot,Run]" train.train_freq=8 env.rgb=true "seed=$seed"
# Turn, walk and strafe as three continuous actions (n = 3, discrete NoOp/Shoot) at running speed: 50 movement units a
# tic, the engine's cap, which covers Run's distance (tests/test_env.py), on an update every 8 agent steps; its
# reference is kill_reward_100_run_train_freq_8 (n = 1, the discrete Run). Every n = 1 greedy policy so far moves
# forward and shoots at 84-100% of its steps (experiments/actions.py); n = 3 sets its speed and sidestep each step.
EXPERIMENT=deadly_corridor_continuous run "continuous_movement_run_train_freq_8_seed$seed" agent=dacan env.kill_reward=100 env.max_move_forward_backward=50 env.max_move_left_right=50 train.train_freq=8 "seed=$seed"
# Arms on experiment=deadly_corridor_continuous_run (the configuration above, continuous_movement_run_train_freq_8, as
# its own experiment), one change each; their reference is continuous_movement_run_train_freq_8.
# Half its updates again: one every 16 agent steps (2 samples replayed an agent step): at n = 1 an update every 8 rose
# above one every 4 on both seeds at 100,000 steps and on all three at 200,000, and 32 samples an agent step fell far below.
EXPERIMENT=deadly_corridor_continuous_run run "continuous_run_train_freq_16_seed$seed" agent=dacan train.train_freq=16 "seed=$seed"
# A longer horizon, gamma 0.995 in place of 0.99: the vest's +1,000 lies past the last pair of monsters, at which
# most episodes die; at n = 1 it rose above the kill reward on seeds 0 and 1 at 100,000 steps (675.86, 659.03 against
# 401.28, 650.47).
EXPERIMENT=deadly_corridor_continuous_run run "continuous_run_gamma_0.995_seed$seed" agent=dacan agent.gamma=0.995 "seed=$seed"
# Twice the exploration noise (simplex, scale 0.4 in place of 0.2) on all three continuous actions: every greedy n = 3
# policy walks at +1.00 and strafes at one end of its range at every step, where noise of 0.2 on an output at +/-1 is
# clipped half of the time, so a slower walk or the other sidestep is rarely tried.
EXPERIMENT=deadly_corridor_continuous_run run "continuous_run_noise_0.4_seed$seed" agent=dacan agent.noise.scale=0.4 "seed=$seed"
# Hybrid SAC (Delalleau et al. 2019) in DACAN's place on the same experiment, its own defaults otherwise: the other
# agent the issue names for n = 3, whose entropy terms keep a_c's spread where DACAN's greedy outputs sit at +-1.
EXPERIMENT=deadly_corridor_continuous_run run "continuous_run_hybrid_sac_seed$seed" agent=hybrid_sac "seed=$seed"
# 5-step returns in place of 3: the -100 at death and the vest's +1,000 reach five agent steps back in one update, a
# quarter of a greedy n = 3 episode (17-22 steps at running speed).
EXPERIMENT=deadly_corridor_continuous_run run "continuous_run_n_step_5_seed$seed" agent=dacan agent.n_step=5 "seed=$seed"
# Twice the updates: one every 4 agent steps (8 samples replayed an agent step), the other side of
# continuous_run_train_freq_16, which fell below the reference on both seeds.
EXPERIMENT=deadly_corridor_continuous_run run "continuous_run_train_freq_4_seed$seed" agent=dacan train.train_freq=4 "seed=$seed"
# Inverting gradients (agent.continuous_bound=inverting_gradients) in place of tanh: linear actors, clipped where
# they act, whose objective's gradient is inverted at the bounds (Hausknecht and Stone 2016). Every greedy n = 3
# policy walks and strafes at |tanh| >= 0.995, where tanh' = 1 - a^2 <= 0.01 all but stops the actors' gradient;
# inverted gradients move an action at its bound at full speed when the critic points inside.
EXPERIMENT=deadly_corridor_continuous_run run "continuous_run_inverting_gradients_seed$seed" agent=dacan agent.continuous_bound=inverting_gradients "seed=$seed"
# Two tics an agent step in place of four (env.frame_skip=2): at running speed a step covers 200 units of the ~1,300 to
# the vest, a greedy n = 3 episode is 17-20 decisions, and a monster is passed within one or two of them; at two tics
# the actor turns, aims and sidesteps twice as often (and 100,000 agent steps are half the game time).
EXPERIMENT=deadly_corridor_continuous_run run "continuous_run_frame_skip_2_seed$seed" agent=dacan env.frame_skip=2 "seed=$seed"
# The sidestep as a discrete choice: turn and walk continuous (n = 2), the discrete actions NoOp, Shoot,
# RunLeftAndShoot and RunRightAndShoot (MOVE_LEFT or MOVE_RIGHT with SPEED, Doom's running sidestep). Every greedy
# n = 3 policy strafes at one end of its range at every step, and the side it settled on decides its return (left:
# 930-1,038 on the five 200,000-step runs, right: 647-1,091 on seven, results/deadly_corridor_200k/actions_n3.md); a
# deterministic continuous strafe cannot cross from one end to the other, the critic's max over a_d compares both.
EXPERIMENT=deadly_corridor_continuous_run run "continuous_run_discrete_strafe_seed$seed" agent=dacan env.num_continuous=2 "env.continuous_buttons=[TURN_LEFT_RIGHT_DELTA,MOVE_FORWARD_BACKWARD_DELTA]" "env.discrete_actions=[NoOp,Shoot,RunLeftAndShoot,RunRightAndShoot]" "seed=$seed"

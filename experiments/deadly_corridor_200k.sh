#!/usr/bin/env bash
# Deadly Corridor, the single changes that rose most in the ablation (experiments/README.md), each
# alone at the issue's budget: 200,000 agent steps, 3 seeds, 20 greedy episodes at the end. Lane A: colour frames
# (`env.rgb=true`); lane B: turn, walk and strafe as three continuous actions (`experiment=deadly_corridor_continuous`).
# Neither takes the kill reward that the combination (deadly_corridor_combined.sh) added. Lane C: that kill reward
# alone (`env.kill_reward=100`), above the default on 3 of the ablation's 4 seeds at 100,000 steps. Lane D: the
# default itself, the reference at this budget. A, B and D pin env.kill_reward=0: their runs predate the kill reward
# of experiment=deadly_corridor. Lane E: the kill reward at 300 (`env.kill_reward=300`), the ablation's
# kill_reward_300 arm. Lane F: turn, walk and strafe as three continuous actions on the kill reward that
# experiment=deadly_corridor pays since lane C (`experiment=deadly_corridor_continuous env.kill_reward=100`): lane B on
# the current default. Lane G: gamma 0.995 on that kill reward (`env.kill_reward=100 agent.gamma=0.995`), the
# ablation's kill_reward_100_gamma_0.995 arm. Lane H: the turn's exploration noise decayed to a tenth over 20,000
# updates on that kill reward (the ablation's kill_reward_100_noise_decay arm, the same overrides, so that with RUNS
# its folder each seed goes on from its 100,000-step run; at 0.1x from agent step 85,000 on). Lane I: that kill reward
# (today's default) with 20 greedy episodes on the validation seeds every 10,000 steps (the ablation's
# kill_reward_100_evals arm, whose seeds 0 and 1 go on from their 100,000-step runs): the last checkpoint and the one
# the evaluations rate best, each played on evaluate's 20 seeds. Lane J: that kill reward with the player's health as a
# bar in the frames (`env.health_bar=true`, the ablation's kill_reward_100_health_bar arm; seeds 0 and 1 go on from
# their 100,000-step runs). Lane K: that kill reward with an update every 8 agent steps (`train.train_freq=8`, the
# ablation's kill_reward_100_train_freq_8 arm; seeds 0 and 1 go on from their 100,000-step runs). Lane L: that kill
# reward with running in place of walking (the ablation's kill_reward_100_run arm: Run and RunAndShoot, MOVE_FORWARD
# with SPEED; seeds 0 and 1 go on from their 100,000-step runs). Lane M: running and an update every 8 agent steps
# together (the ablation's kill_reward_100_run_train_freq_8 arm; seeds 0 and 1 go on from their 100,000-step runs).
# Lane N: turn, walk and strafe as three continuous actions at running speed (50 units a tic), the kill reward and an
# update every 8 agent steps (the ablation's continuous_movement_run_train_freq_8 arm; seeds 0 and 1 go on from their
# 100,000-step runs). Lane O: experiment=deadly_corridor_continuous_run (lane N's configuration) with an update every 4
# agent steps (the ablation's continuous_run_train_freq_4 arm; seeds 0 and 1 go on from their 100,000-step runs).
# Lane P: lane N's configuration with twice the learning rates of the critic and the actors (5e-4; every seed trains
# from the start). Lane Q: lane N's configuration with prioritized replay (`buffer.prioritized=true`: Schaul et al.
# 2016, proportional, alpha 0.6, beta 0.4 to 1; every seed trains from the start).
# `bash experiments/deadly_corridor_200k.sh A` (or B, C, ..., Q), each in the background. As the other grids, a run
# with a summary.json is skipped, and one with a checkpoint resumes to this budget: with RUNS the ablation's run folder,
# seeds 0 and 1 go on from their 100,000-step ablation runs (same overrides), and seed 2 trains from the start (or from
# the ablation's lane C, which has seed 2 of colour frames and of the kill reward: SEEDS=2 runs only that seed, see
# lane.sh). Each lane runs seeds 0-2; SEEDS names others too (SEEDS=3: the fourth seed alone).
set -uo pipefail
cd "$(dirname "$0")/.."

EVAL_EPISODES=20
BUDGET=(train.total_steps=200000)
LANES="A B C D E F G H I J K L M N O P Q"
# shellcheck source=experiments/lane.sh
. experiments/lane.sh
grid deadly_corridor_200k "${1:-}"

for seed in ${SEEDS:-0 1 2}; do
  case "$1" in
    A) EXPERIMENT=deadly_corridor run "rgb_seed$seed" agent=dacan env.kill_reward=0 env.rgb=true "seed=$seed" ;;
    B) EXPERIMENT=deadly_corridor_continuous run "continuous_movement_seed$seed" agent=dacan env.kill_reward=0 "seed=$seed" ;;
    C) EXPERIMENT=deadly_corridor run "kill_reward_100_seed$seed" agent=dacan env.kill_reward=100 "seed=$seed" ;;
    D) EXPERIMENT=deadly_corridor run "default_seed$seed" agent=dacan env.kill_reward=0 "seed=$seed" ;;
    E) EXPERIMENT=deadly_corridor run "kill_reward_300_seed$seed" agent=dacan env.kill_reward=300 "seed=$seed" ;;
    F) EXPERIMENT=deadly_corridor_continuous run "continuous_movement_kill_reward_seed$seed" agent=dacan env.kill_reward=100 "seed=$seed" ;;
    G) EXPERIMENT=deadly_corridor run "kill_reward_100_gamma_0.995_seed$seed" agent=dacan env.kill_reward=100 agent.gamma=0.995 "seed=$seed" ;;
    H) EXPERIMENT=deadly_corridor run "kill_reward_100_noise_decay_seed$seed" agent=dacan env.kill_reward=100 agent.noise_decay_updates=20000 agent.noise_final_fraction=0.1 "seed=$seed" ;;
    I) EXPERIMENT=deadly_corridor run "kill_reward_100_evals_seed$seed" agent=dacan env.kill_reward=100 train.eval_every_steps=10000 train.eval_episodes=20 "seed=$seed" ;;
    J) EXPERIMENT=deadly_corridor run "kill_reward_100_health_bar_seed$seed" agent=dacan env.kill_reward=100 env.health_bar=true "seed=$seed" ;;
    K) EXPERIMENT=deadly_corridor run "kill_reward_100_train_freq_8_seed$seed" agent=dacan env.kill_reward=100 train.train_freq=8 "seed=$seed" ;;
    L) EXPERIMENT=deadly_corridor run "kill_reward_100_run_seed$seed" agent=dacan env.kill_reward=100 "env.discrete_actions=[NoOp,Shoot,RunAndShoot,Run]" "seed=$seed" ;;
    M) EXPERIMENT=deadly_corridor run "kill_reward_100_run_train_freq_8_seed$seed" agent=dacan env.kill_reward=100 "env.discrete_actions=[NoOp,Shoot,RunAndShoot,Run]" train.train_freq=8 "seed=$seed" ;;
    N) EXPERIMENT=deadly_corridor_continuous run "continuous_movement_run_train_freq_8_seed$seed" agent=dacan env.kill_reward=100 env.max_move_forward_backward=50 env.max_move_left_right=50 train.train_freq=8 "seed=$seed" ;;
    O) EXPERIMENT=deadly_corridor_continuous_run run "continuous_run_train_freq_4_seed$seed" agent=dacan train.train_freq=4 "seed=$seed" ;;
    P) EXPERIMENT=deadly_corridor_continuous_run run "continuous_run_lr_5e-4_seed$seed" agent=dacan agent.critic_learning_rate=5e-4 agent.actor_learning_rate=5e-4 "seed=$seed" ;;
    Q) EXPERIMENT=deadly_corridor_continuous_run run "continuous_run_prioritized_seed$seed" agent=dacan buffer.prioritized=true "seed=$seed" ;;
  esac
done

#!/usr/bin/env bash
# Figure 3 (Deadly Corridor, 2,500 episodes a run, 250,000 agent steps at most), run by run, in two lanes that
# share the machine: `bash experiments/fig3.sh A` and `bash experiments/fig3.sh B`, each in the background.
#
# Each run trains into $RUNS/<name>, is evaluated greedily (20 episodes) and is summarised into
# $RESULTS/<name>/ (experiments/summarise.py). A run whose results folder holds a summary.json is skipped, and
# one with a checkpoint in $RUNS resumes from it, so rerunning a lane goes on where it stopped.
# Run from a checkout of a fixed commit (git worktree add ../exp <commit>); RESULTS may point into another one.
set -uo pipefail
cd "$(dirname "$0")/.."
BUDGET=(train.total_episodes=2500 train.total_steps=250000)

EXPERIMENT=deadly_corridor
# The thesis's reward: every run pins env.kill_reward=0 (experiment=deadly_corridor has since added +100 a kill).
EVAL_EPISODES=20
# shellcheck source=experiments/lane.sh
. experiments/lane.sh
grid fig3_deadly_corridor "${1:-}"

case "$1" in
  A)
    run dacan_seed0 agent=dacan env.kill_reward=0 seed=0
    run dacan_seed1 agent=dacan env.kill_reward=0 seed=1
    run dacan_seed2 agent=dacan env.kill_reward=0 seed=2
    run dacan_seed3 agent=dacan env.kill_reward=0 seed=3
    run dacan_seed4 agent=dacan env.kill_reward=0 seed=4
    run dacan_paper_seed0 agent=dacan_paper env.kill_reward=0 seed=0
    run nnc_seed0 agent=nnc env.kill_reward=0 seed=0
    run nnc_seed1 agent=nnc env.kill_reward=0 seed=1
    run dacan_paper_seed1 agent=dacan_paper env.kill_reward=0 seed=1
    run nnc_seed2 agent=nnc env.kill_reward=0 seed=2
    run dacan_paper_seed2 agent=dacan_paper env.kill_reward=0 seed=2
    # DDPG's runs are the longest (it dies least often, so 2,500 episodes are the most steps): last
    run ddpg_seed0 agent=ddpg env.kill_reward=0 seed=0
    run ddpg_seed1 agent=ddpg env.kill_reward=0 seed=1
    run ddpg_seed2 agent=ddpg env.kill_reward=0 seed=2
    ;;
  B)
    run ddqn_seed0 agent=ddqn env.kill_reward=0 seed=0
    run ddqn_seed1 agent=ddqn env.kill_reward=0 seed=1
    run ddqn_seed2 agent=ddqn env.kill_reward=0 seed=2
    run ddqn_seed3 agent=ddqn env.kill_reward=0 seed=3
    run ddqn_seed4 agent=ddqn env.kill_reward=0 seed=4
    run maddpg_seed0 agent=maddpg env.kill_reward=0 seed=0
    run hybrid_sac_seed0 agent=hybrid_sac env.kill_reward=0 seed=0
    run maddpg_seed1 agent=maddpg env.kill_reward=0 seed=1
    run hybrid_sac_seed1 agent=hybrid_sac env.kill_reward=0 seed=1
    run maddpg_seed2 agent=maddpg env.kill_reward=0 seed=2
    run hybrid_sac_seed2 agent=hybrid_sac env.kill_reward=0 seed=2
    # Algorithm 1's schedule (an update every agent step from the 32nd), once, to measure what the schedule does
    run dacan_paper_algorithm1_seed0 agent=dacan_paper env.kill_reward=0 seed=0 train.train_freq=1 train.learning_starts=32
    ;;
esac

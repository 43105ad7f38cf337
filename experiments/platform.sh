#!/usr/bin/env bash
# Platform (docs/platform.md): 10 seeds of each agent at the literature's budget (20,000 training episodes) and
# evaluation (1,000 greedy episodes), in two lanes that share the machine: `bash experiments/platform.sh A` and
# `bash experiments/platform.sh B`, each in the background (pip install -e ".[platform]" first).
#
# As experiments/fig3.sh: each run trains into $RUNS/<name>, is evaluated and summarised into $RESULTS/<name>/; a run
# with a summary.json is skipped, one with a checkpoint resumes. Run from a checkout of a fixed commit.
set -uo pipefail
cd "$(dirname "$0")/.."

EXPERIMENT=platform
EVAL_EPISODES=1000
BUDGET=()  # the experiment's own: 20,000 episodes
# shellcheck source=experiments/lane.sh
. experiments/lane.sh
grid platform "${1:-}"

# Lane A takes the even seeds, lane B the odd ones; each goes through the agents seed by seed, so that a lane
# stopped part-way leaves every agent with the same seeds.
case "$1" in
  A) seeds=(0 2 4 6 8) ;;
  B) seeds=(1 3 5 7 9) ;;
esac
for seed in "${seeds[@]}"; do
  for agent in mpdqn pdqn dacan hybrid_sac dacan_paper; do
    run "${agent}_seed${seed}" "agent=$agent" "seed=$seed"
  done
done
# Then DACAN with MP-DQN's multi-pass critic and P-DQN's sum over the actions in the actors' objective
# (agent.multipass=true, docs/platform.md), the same seeds.
for seed in "${seeds[@]}"; do
  run "dacan_multipass_seed${seed}" agent=dacan agent.multipass=true "seed=$seed"
done

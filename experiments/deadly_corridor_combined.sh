#!/usr/bin/env bash
# Deadly Corridor, DACAN with the ablation's helpful changes together (issue: Deadly Corridor past the paper):
# colour frames, +100 a kill in the stored reward, and turn, walk and strafe as n = 3 continuous actions; 200,000
# agent steps a run, 20 greedy episodes at the end. Beside it the same changes with n = 1 (turning continuous, the
# paper's four discrete actions): the n = 3 against n = 1 comparison.
# `bash experiments/deadly_corridor_combined.sh A` and `... B`, each in the background; as
# experiments/deadly_corridor_ablation.sh, finished runs are skipped and one with a checkpoint resumes.
set -uo pipefail
cd "$(dirname "$0")/.."

EVAL_EPISODES=20
BUDGET=(train.total_steps=200000)
COMBINED=(agent=dacan env.rgb=true env.kill_reward=100)
# shellcheck source=experiments/lane.sh
. experiments/lane.sh
grid deadly_corridor_combined "${1:-}"

# Three seeds of n = 3 first (the target), then two of n = 1; lane A has seeds 0 and 2, lane B seed 1, then
# each lane one n = 1 seed.
case "$1" in
  A) seeds=(0 2); n1_seed=0 ;;
  B) seeds=(1); n1_seed=1 ;;
esac
for seed in "${seeds[@]}"; do
  EXPERIMENT=deadly_corridor_continuous run "n3_seed$seed" "${COMBINED[@]}" "seed=$seed"
done
EXPERIMENT=deadly_corridor run "n1_seed$n1_seed" "${COMBINED[@]}" "seed=$n1_seed"

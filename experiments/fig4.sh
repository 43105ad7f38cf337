#!/usr/bin/env bash
# Figure 4 completed (Defend The Center, 250,000 agent steps a run): DACAN's default on seeds 0-2 and the paper's
# configuration (dacan_paper) on seed 0, beside the DDQN (200 turns) and Hybrid SAC arms already in
# experiments/results/fig4_defend_the_center/, in two lanes that share the machine: `bash experiments/fig4.sh A` and
# `bash experiments/fig4.sh B`, each in the background. A run takes about two hours with two at once.
#
# As experiments/fig3.sh: each run trains into $RUNS/<name>, is evaluated (20 greedy episodes) and summarised into
# $RESULTS/<name>/; a run with a summary.json is skipped, one with a checkpoint resumes. Run from a checkout of a
# fixed commit.
set -uo pipefail
cd "$(dirname "$0")/.."

EXPERIMENT=defend_the_center
EVAL_EPISODES=20
BUDGET=(train.total_steps=250000)
# shellcheck source=experiments/lane.sh
. experiments/lane.sh
grid fig4_defend_the_center "${1:-}"

case "$1" in
  A)
    run dacan_seed0 agent=dacan seed=0
    run dacan_seed2 agent=dacan seed=2
    ;;
  B)
    run dacan_seed1 agent=dacan seed=1
    run dacan_paper_seed0 agent=dacan_paper seed=0
    ;;
esac

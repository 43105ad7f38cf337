# Sourced by the grid scripts (fig3.sh, fig4.sh, platform.sh, deadly_corridor_ablation.sh, deadly_corridor_combined.sh).
#
# `grid NAME LANE`: LANE must be one of $LANES (A and B unless the script sets more; else the usage line, exit 2,
# before anything is made); RUNS and RESULTS default to runs/NAME and experiments/results/NAME, and both are made.
grid() {
  local lanes=${LANES:-A B} lane
  for lane in $lanes; do [ "$2" = "$lane" ] && break; done
  if [ "$2" != "$lane" ]; then echo "usage: bash $0 ${lanes// /|} (got lane '$2')" >&2; exit 2; fi
  RUNS=${RUNS:-runs/$1}
  RESULTS=${RESULTS:-experiments/results/$1}
  mkdir -p "$RUNS" "$RESULTS"
}

# `run NAME OVERRIDES...` trains one run into $RUNS/NAME with
# `python -m dacan_jax.train $EXPERIMENT OVERRIDES... $BUDGET...`, evaluates it greedily for $EVAL_EPISODES episodes
# and summarises it into $RESULTS/NAME/ (experiments/summarise.py). A run whose results folder holds a summary.json
# is skipped, and one with a checkpoint in $RUNS resumes from it to $BUDGET, so rerunning a lane goes on where it
# stopped, and a run made with a smaller budget (in a folder that $RUNS names) goes on to this one. With ARMS set
# (names without their _seedN, space-separated: ARMS="default rgb"), a lane runs only those arms; with SEEDS set
# (SEEDS="2"), only the runs whose name ends in one of those _seedN.
run() {
  local name=$1; shift
  local dir=$RUNS/$name
  if [ -n "${ARMS:-}" ] && [[ " $ARMS " != *" ${name%_seed*} "* ]]; then echo "skipping $name: not in ARMS"; return; fi
  if [ -n "${SEEDS:-}" ] && [[ " $SEEDS " != *" ${name##*_seed} "* ]]; then echo "skipping $name: not in SEEDS"; return; fi
  if [ -f "$RESULTS/$name/summary.json" ]; then echo "skipping $name: $RESULTS/$name/summary.json exists"; return; fi
  if compgen -G "$dir/checkpoints/[0-9]*" > /dev/null; then
    python -m dacan_jax.train "resume=$dir" "${BUDGET[@]}" || return
  else
    python -m dacan_jax.train "experiment=$EXPERIMENT" "$@" "${BUDGET[@]}" "hydra.run.dir=$dir" || return
  fi
  python -m dacan_jax.evaluate "run=$dir" "episodes=$EVAL_EPISODES" || return
  # a run with evaluations in training (train.eval_every_steps) also plays the checkpoint they rated best
  if [ -d "$dir/best" ]; then python -m dacan_jax.evaluate "run=$dir" checkpoint=best "episodes=$EVAL_EPISODES" || return; fi
  python experiments/summarise.py "$dir" "$name" "$RESULTS"
}

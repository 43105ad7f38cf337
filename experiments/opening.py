"""How a run's greedy episodes open: ``python experiments/opening.py RUN_DIR... [--steps 7] [--episodes 20]
[--seed 10000]`` plays each run's newest checkpoint greedily on the engine seeds ``evaluate`` plays (``seed +
episode``) and prints one Markdown row a run: the greedy return, the discrete actions of the first steps (each
distinct sequence once), the health left after ``--steps`` agent steps (median, range) and its correlation with the
episode's return, and the kills by then."""

import argparse
import sys
from pathlib import Path

import numpy as np

from dacan_jax.envs.factory import environment
from dacan_jax.errors import UsageError
from dacan_jax.evaluate import load_run
from dacan_jax.loop import TEST_SEED, greedy_episodes


def play(run, episodes: int, seed: int, steps: int):
    """Per episode: its return, the environment's discrete actions of its first ``steps`` steps, and its info after
    them (after its last step, if it ends sooner)."""
    openings = [([], {}) for _ in range(episodes)]

    def on_step(episode: int, env_action, info: dict) -> None:
        actions, after = openings[episode]
        if len(actions) < steps:
            actions.append(int(env_action[0]))
            after.clear()
            after.update(info)

    env = environment(run.config.env, seed).make(seed)
    try:
        results, _ = greedy_episodes(env, run.agent, run.state, episodes, seed=seed, on_step=on_step)
    finally:
        env.close()
    return [(r["return"], tuple(actions), after) for r, (actions, after) in zip(results, openings)]


def fail(message: str) -> None:
    print(f"error: {message}", file=sys.stderr)
    sys.exit(2)


def greedy_play_parser(doc: str) -> argparse.ArgumentParser:
    """The command line of a script that plays run folders' newest checkpoints greedily: the folders, the number of
    episodes and evaluate's first engine seed."""
    parser = argparse.ArgumentParser(description=doc.splitlines()[0])
    parser.add_argument("runs", nargs="+", type=Path)
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--seed", type=int, default=TEST_SEED)
    return parser


def load_runs(paths):
    """Every run folder loaded before any engine starts; one that does not load is one line, exit 2."""
    try:
        return [load_run(path) for path in paths]
    except UsageError as error:
        fail(str(error))


def main() -> None:
    parser = greedy_play_parser(__doc__)
    parser.add_argument("--steps", type=int, default=7)
    args = parser.parse_args()
    if args.steps < 1:
        fail(f"--steps={args.steps}; it must be >= 1")
    if args.episodes < 2:
        fail(f"--episodes={args.episodes}; it must be >= 2 (a correlation over the episodes)")
    runs = load_runs(args.runs)
    print(f"| run | step | greedy return | first {args.steps} discrete actions | health after {args.steps} steps: "
          f"median (range) | its correlation with the return | kills after {args.steps} steps |")
    print("|---|---|---|---|---|---|---|")
    for path, run in zip(args.runs, runs):
        played = play(run, args.episodes, args.seed, args.steps)
        returns = np.array([p[0] for p in played])
        health = np.array([p[2]["health"] for p in played], float)
        kills = np.array([p[2]["kills"] for p in played], float)
        names = environment(run.config.env, args.seed).spec.discrete_action_names
        sequences = sorted({p[1] for p in played})
        shown = "; ".join(", ".join(names[a] if names else str(a) for a in s) for s in sequences)
        print(f"| {path.name} | {run.step:,} | {returns.mean():.2f} | {shown} | {np.median(health):.0f} "
              f"({health.min():.0f}-{health.max():.0f}) | {np.corrcoef(health, returns)[0, 1]:.2f} | {kills.mean():.2f} |")


if __name__ == "__main__":
    main()

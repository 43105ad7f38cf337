"""Which discrete actions a run's greedy episodes take: ``python experiments/actions.py RUN_DIR... [--episodes 20]
[--seed 10000] [--bin 400]`` plays each run's newest checkpoint greedily on the engine seeds ``evaluate`` plays
(``seed + episode``) and prints one Markdown row a run: the greedy return, each discrete action's share of all
steps, and, for each stretch of the corridor (``position_x`` in bins of ``--bin`` units, where the step began), the
action taken most there, its share and the steps there; then each continuous action's mean and standard deviation
over the steps (in [-1, 1], named by its ViZDoom button where the environment has them)."""

import collections

import numpy as np
from opening import fail, greedy_play_parser, load_runs  # experiments/, on sys.path as this script's folder

from dacan_jax import config as config_lib
from dacan_jax.envs.factory import environment, is_gymnasium
from dacan_jax.loop import greedy_episodes


def play(run, episodes: int, seed: int, bin_width: int):
    """The greedy episodes' returns, the count of each discrete action, those counts by position_x bin, and the
    continuous actions, one row a step."""
    overall, by_bin, continuous = collections.Counter(), collections.defaultdict(collections.Counter), []
    where = {}  # position_x before the next step: the reset's, then each step's info

    def on_step(episode: int, env_action, info: dict) -> None:
        start = where.get(episode, 0.0)  # the reset's position: every Deadly Corridor episode starts at x = 0
        overall[int(env_action[0])] += 1
        continuous.append(np.asarray(env_action[1], float))
        by_bin[int(start // bin_width) * bin_width][int(env_action[0])] += 1
        where[episode] = float(info.get("position_x", 0.0))  # 0 where the environment has none

    env = environment(run.config.env, seed).make(seed)
    try:
        results, _ = greedy_episodes(env, run.agent, run.state, episodes, seed=seed, on_step=on_step)
    finally:
        env.close()
    return [r["return"] for r in results], overall, by_bin, np.stack(continuous)


def main() -> None:
    parser = greedy_play_parser(__doc__)
    parser.add_argument("--bin", type=int, default=400)
    args = parser.parse_args()
    if args.episodes < 1:
        fail(f"--episodes={args.episodes}; it must be >= 1")
    if args.bin < 1:
        fail(f"--bin={args.bin}; it must be >= 1")
    runs = load_runs(args.runs)
    print(f"| run | step | greedy return | discrete actions (share of steps) | by position_x bin of {args.bin}: "
          "the action taken most, its share (steps) | continuous actions: mean ± std |")
    print("|---|---|---|---|---|---|")
    for path, run in zip(args.runs, runs):
        returns, overall, by_bin, continuous = play(run, args.episodes, args.seed, args.bin)
        buttons = (range(continuous.shape[1]) if is_gymnasium(run.config.env)
                   else config_lib.to_env_config(run.config.env, args.seed).resolved_continuous_buttons())
        moves = ", ".join(f"{b} {m:.2f} ± {d:.2f}" for b, m, d in zip(buttons, continuous.mean(0), continuous.std(0)))
        names = environment(run.config.env, args.seed).spec.discrete_action_names
        total = sum(overall.values())
        shares = ", ".join(f"{names[a]} {n / total:.0%}" for a, n in overall.most_common())
        bins = "; ".join(f"{x}: {names[c.most_common(1)[0][0]]} {c.most_common(1)[0][1] / sum(c.values()):.0%} "
                         f"({sum(c.values())})" for x, c in sorted(by_bin.items()))
        print(f"| {path.name} | {run.step:,} | {sum(returns) / len(returns):.2f} | {shares} | {bins} | {moves} |")


if __name__ == "__main__":
    main()

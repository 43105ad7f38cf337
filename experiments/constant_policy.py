"""A policy that learns nothing, as a floor for the learnt ones: ``python experiments/constant_policy.py
[--scenario deadly_corridor] [--action WalkAndShoot] [--skills 1 3 5] [--episodes 20] [--seed 10000]`` plays the one
discrete action (any of ``dacan_jax.types.DISCRETE_ACTION_BUTTONS``: Walk, Run, RunAndShoot, ...) with every
continuous action at 0 (straight ahead, no turning) for ``--episodes`` episodes at each of Doom's skill levels, on the
engine seeds ``evaluate`` plays (``seed + episode``), and prints one Markdown row a level: return (mean,
std, median), episodes past a return of 1,500 (at the vest, on Deadly Corridor), kills and length."""

import argparse
import sys

import numpy as np

from dacan_jax.envs.vizdoom_env import DoomEnvConfig, HybridDoomEnv, check_skill


def play(env: HybridDoomEnv, action: int, episodes: int, seed: int):
    returns, kills, lengths = [], [], []
    for episode in range(episodes):
        env.reset(seed=seed + episode)
        total, length = 0.0, 0
        while True:
            _, reward, terminated, truncated, info = env.step((action, np.zeros(env.num_continuous, np.float32)))
            total, length = total + reward, length + 1
            if terminated or truncated:
                break
        returns.append(total), kills.append(info["kills"]), lengths.append(length)
    return np.array(returns), np.array(kills), np.array(lengths)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="deadly_corridor")
    parser.add_argument("--action", default="WalkAndShoot")
    parser.add_argument("--skills", type=int, nargs="+", default=[1, 3, 5])
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--seed", type=int, default=10_000)
    args = parser.parse_args()
    try:  # before any engine starts
        config = DoomEnvConfig(scenario=args.scenario, discrete_actions=(args.action,))
        config.validate()
        for skill in args.skills:
            check_skill("--skills", skill)
    except ValueError as error:
        print(f"error: {error}", file=sys.stderr)
        raise SystemExit(2)
    action = 0  # the one discrete action the engine is given
    env = HybridDoomEnv(config)
    print(f"| {args.scenario}, {args.action} straight ahead, skill | return (mean ± std) | median | past 1,500 | kills "
          f"| length |\n|---|---|---|---|---|---|")
    try:
        for skill in args.skills:
            env.set_doom_skill(skill)
            returns, kills, lengths = play(env, action, args.episodes, args.seed)
            print(f"| {skill} | {returns.mean():.2f} ± {returns.std():.2f} | {np.median(returns):.0f} | "
                  f"{int((returns > 1500).sum())} of {args.episodes} | {kills.mean():.2f} | {lengths.mean():.1f} |")
    finally:
        env.close()


if __name__ == "__main__":
    main()

"""A short demo: DACAN trains on the real ViZDoom engine for a few thousand steps.

    python -m dacan_jax.demo --scenario defend_the_center --steps 3000

It prints each finished episode (return, kills) and the speed. The full trainer with configs,
checkpoints and plots is ``python -m dacan_jax.train`` (next milestone).
"""

from __future__ import annotations

import argparse
import time

import jax

from dacan_jax.agents import DacanConfig, make
from dacan_jax.envs import DoomEnvConfig, HybridDoomEnv, available_scenarios, spec_from_env
from dacan_jax.loop import collect_and_learn
from dacan_jax.replay import ReplayBuffer


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="defend_the_center")
    parser.add_argument("--steps", type=int, default=3000)
    parser.add_argument("--learning-starts", type=int, default=500)
    parser.add_argument("--train-freq", type=int, default=4)
    parser.add_argument("--buffer", type=int, default=20_000)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    if args.scenario not in available_scenarios():
        parser.error(f"unknown scenario {args.scenario!r}; valid scenarios: {', '.join(available_scenarios())}")
    if args.steps < 1 or args.learning_starts < 0 or args.train_freq < 1:
        parser.error("--steps and --train-freq must be positive and --learning-starts non-negative")

    env = HybridDoomEnv(DoomEnvConfig(scenario=args.scenario, seed=args.seed))
    agent = make("dacan", spec_from_env(env), DacanConfig())
    state = agent.init(jax.random.key(args.seed))
    buffer = ReplayBuffer(args.buffer, env.observation_space.shape[:2], env.config.frame_stack, env.num_continuous, seed=args.seed)
    print(f"DACAN on {args.scenario}: {args.steps} steps, learning from step {args.learning_starts}, jax on {jax.devices()[0]}")
    start = time.perf_counter()

    def on_episode(step, episode_return, length, info):
        rate = step / (time.perf_counter() - start)
        print(f"step {step:6d}  return {episode_return:7.2f}  kills {info['kills']:3.0f}  length {length:4d}  {rate:6.1f} steps/s", flush=True)

    result = collect_and_learn(
        env, agent, state, buffer, jax.random.key(args.seed + 1), args.steps, args.learning_starts,
        args.train_freq, batch_size=32, seed=args.seed, on_episode=on_episode,
    )
    elapsed = time.perf_counter() - start
    env.close()
    print(f"done: {args.steps} steps in {elapsed:.1f}s ({args.steps / elapsed:.1f} steps/s), "
          f"{len(result.episode_returns)} episodes, {int(result.state.step)} updates")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

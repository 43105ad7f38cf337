"""Speed and memory of the hot path, measured side by side in one process.

    python -m dacan_jax.benchmark [--quick] [--json PATH]

- ``update_step`` of every agent: ms per call at batch 32, 80x80x4, Deadly Corridor's actions (DACAN
  with shared and separate torsos), with the FLOPs XLA's cost analysis counts for one call and the
  GFLOP/s that achieves;
- the environment: agent steps per second of ``HybridDoomEnv`` against a bare
  ``DoomGame.make_action`` loop on the same engine settings (the wrapper's overhead ratio);
- the replay buffer: bytes per stored transition at capacity 100,000.
"""

from __future__ import annotations

import argparse
import json
import time

import jax
import numpy as np

from dacan_jax.agents import DacanConfig, DdpgConfig, DdqnConfig, MaddpgConfig, NncConfig, make
from dacan_jax.envs import DoomEnvConfig, HybridDoomEnv, doom_spec
from dacan_jax.replay import Batch, ReplayBuffer


# Deadly Corridor's action sets (4 discrete actions, 1 turn; DDQN's 6 turn offsets by union).
BENCH_SPEC = doom_spec(DoomEnvConfig(scenario="deadly_corridor", discretised_turns=(-8, -4, -2, 2, 4, 8)))
AGENTS = (
    ("dacan", "shared torso", DacanConfig()),
    ("dacan", "separate torsos", DacanConfig(shared_torso=False)),
    ("ddqn", "", DdqnConfig()),
    ("ddpg", "3 pairs", DdpgConfig()),
    ("maddpg", "3 actors", MaddpgConfig()),
    ("nnc", "", NncConfig()),
)


def random_batch(obs_shape: tuple[int, ...], num_discrete: int, num_continuous: int, batch_size: int, seed: int = 0) -> Batch:
    rng = np.random.default_rng(seed)
    return Batch(
        obs=rng.integers(0, 256, (batch_size, *obs_shape), dtype=np.uint8),
        action_discrete=rng.integers(0, num_discrete, batch_size).astype(np.int32),
        action_continuous=rng.uniform(-1, 1, (batch_size, num_continuous)).astype(np.float32),
        reward=rng.normal(size=batch_size).astype(np.float32),
        terminated=np.zeros(batch_size, np.float32),
        next_obs=rng.integers(0, 256, (batch_size, *obs_shape), dtype=np.uint8),
    )


def bench_update_step(name: str, variant: str, config, iters: int, batch_size: int = 32) -> dict:
    agent = make(name, BENCH_SPEC, config)
    state = agent.init(jax.random.key(0))
    batch = jax.device_put(random_batch(BENCH_SPEC.obs_shape, *agent.action_spec, batch_size))
    start = time.perf_counter()
    compiled = jax.jit(agent.pure_update_step).lower(state, batch).compile()
    compile_s = time.perf_counter() - start
    cost = compiled.cost_analysis()
    cost = cost[0] if isinstance(cost, (list, tuple)) else cost
    flops = float(cost.get("flops", float("nan")))
    state, _ = agent.update_step(state, batch)  # warm the donated, jitted path
    jax.block_until_ready(state)
    start = time.perf_counter()
    for _ in range(iters):
        state, metrics = agent.update_step(state, batch)
    jax.block_until_ready((state, metrics))
    seconds = (time.perf_counter() - start) / iters
    return {
        "agent": name,
        "variant": variant,
        "ms_per_update": 1e3 * seconds,
        "gflop_per_update": flops / 1e9,
        "achieved_gflops": flops / 1e9 / seconds,
        "compile_s": compile_s,
    }


def bench_matmul_peak(size: int = 2048, iters: int = 10) -> dict:
    """Dense f32 matmul GFLOP/s of this machine: the reference ceiling for update_step."""
    a = jax.random.normal(jax.random.key(0), (size, size), jax.numpy.float32)
    b = jax.random.normal(jax.random.key(1), (size, size), jax.numpy.float32)
    matmul = jax.jit(lambda a, b: a @ b)
    jax.block_until_ready(matmul(a, b))
    best = float("inf")
    for _ in range(iters):  # the best of several: a ceiling, not an average
        start = time.perf_counter()
        jax.block_until_ready(matmul(a, b))
        best = min(best, time.perf_counter() - start)
    return {"size": size, "gflops": 2 * size**3 / best / 1e9}


def bench_env(steps: int, scenario: str = "defend_the_center") -> dict:
    env = HybridDoomEnv(DoomEnvConfig(scenario=scenario, seed=0))
    rng = np.random.default_rng(0)
    actions = [(int(rng.integers(env.num_discrete)), rng.uniform(-1, 1, 1).astype(np.float32)) for _ in range(steps)]

    env.reset(seed=0)
    start = time.perf_counter()
    for action in actions:
        _, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            env.reset()
    wrapped = steps / (time.perf_counter() - start)

    # The same engine, the same settings and buttons: only make_action and the screen read.
    game, table, scale = env.game, env._discrete_table, env._continuous_scale
    frame_skip = env.config.frame_skip
    button_lists = []
    for discrete, continuous in actions:
        buttons = table[discrete].copy()
        buttons[env._first_continuous :] = continuous * scale
        button_lists.append(buttons.tolist())
    game.new_episode()
    start = time.perf_counter()
    for buttons in button_lists:
        game.make_action(buttons, frame_skip)
        if game.is_episode_finished():
            game.new_episode()
        else:
            game.get_state().screen_buffer
    bare = steps / (time.perf_counter() - start)
    env.close()
    return {"scenario": scenario, "env_steps_per_s": wrapped, "bare_steps_per_s": bare, "overhead_ratio": bare / wrapped}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Benchmark dacan_jax's hot path")
    parser.add_argument("--quick", action="store_true", help="fewer iterations (well under a minute)")
    parser.add_argument("--json", default=None, help="write the results to this path")
    args = parser.parse_args(argv)
    iters, env_steps = (10, 1000) if args.quick else (50, 5000)

    results = {"device": str(jax.devices()[0]), "update_step": [], "env": None, "replay": None}
    for name, variant, config in AGENTS:
        results["update_step"].append(bench_update_step(name, variant, config, iters))
    results["env"] = bench_env(env_steps)
    buffer = ReplayBuffer(100_000, (80, 80), 4, 1)
    results["replay"] = {"capacity": 100_000, "bytes_per_transition": buffer.nbytes / buffer.capacity, "total_gib": buffer.nbytes / 2**30}

    print(f"device: {results['device']}")
    print(f"{'update_step (batch 32, 80x80x4, deadly_corridor)':48s} {'ms':>8s} {'GFLOP':>8s} {'GFLOP/s':>8s} {'compile s':>9s}")
    for row in results["update_step"]:
        print(f"{(row['agent'] + ' ' + row['variant']).strip():48s} {row['ms_per_update']:8.2f} {row['gflop_per_update']:8.3f} "
              f"{row['achieved_gflops']:8.1f} {row['compile_s']:9.2f}")
    env = results["env"]
    print(f"env {env['scenario']}: {env['env_steps_per_s']:.0f} steps/s, bare make_action loop "
          f"{env['bare_steps_per_s']:.0f} steps/s, overhead ratio {env['overhead_ratio']:.2f}")
    replay = results["replay"]
    print(f"replay: {replay['bytes_per_transition']:.0f} bytes per transition, {replay['total_gib']:.3f} GiB at 100,000")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(results, f, indent=2)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

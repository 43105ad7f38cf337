"""Speed and memory of the hot path, measured side by side in one process.

    python -m dacan_jax.benchmark [--quick] [--json PATH] [--num-envs 1,2,4,8]

- ``update_step`` of every agent: ms per call at batch 32, 80x80x4, Deadly Corridor's actions (DACAN
  with shared and separate torsos), with the FLOPs XLA's cost analysis counts for one call and the
  GFLOP/s that achieves;
- the environment: agent steps per second of ``HybridDoomEnv`` against a bare
  ``DoomGame.make_action`` loop on the same engine settings (the wrapper's overhead ratio);
- the trainer: agent steps per second of the real host loop at ``train_freq`` 4 with learning on
  (with and without overlap, and for several ``env.num_envs``), next to the sum of its parts, and how
  long an ``act`` takes while an update runs, on the update's device and on the second device that
  ``train.overlap`` acts on;
- the replay buffer: bytes per stored transition and the process RSS with 100,000 transitions, and the ms of
  one batch from it, uniform and prioritized (``buffer.prioritized``);
- a dense f32 matmul peak, the ceiling each update_step's GFLOP/s is compared with.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import time
from typing import Any, NamedTuple

import jax
import numpy as np

from dacan_jax import registration
from dacan_jax.agents import (
    DacanConfig,
    DdpgConfig,
    DdqnConfig,
    HybridSacConfig,
    MaddpgConfig,
    NncConfig,
    make,
)
from dacan_jax.agents.base import jit
from dacan_jax.envs import DoomEnvConfig, HybridDoomEnv, doom_spec, spec_from_env
from dacan_jax.loop import Learner, request_acting_device
from dacan_jax.replay import Batch, PrioritizedReplayBuffer, ReplayBuffer

# Deadly Corridor's action sets (4 discrete actions, 1 turn; DDQN's 6 turn offsets by union).
BENCH_SPEC = doom_spec(DoomEnvConfig(scenario="deadly_corridor", discretised_turns=(-8, -4, -2, 2, 4, 8)))


class Case(NamedTuple):
    agent: str
    variant: str
    config: Any
    xla_defaults: bool = False  # compiled with XLA's default options instead of agents.base.jit's
    batch_size: int = 32
    quick: bool = True  # measured by --quick too (the slowest reference rows are left to the full run)
    guard: bool = True  # False: the same update without the non-finite guard (agents.base.update_is_finite)


@contextlib.contextmanager
def without_guard(agent: str):
    """Within: agents build and trace their update without the non-finite guard (the update skeleton's
    ``update_is_finite`` gives None, which :meth:`Adam.step` and :func:`polyak` read as "apply
    unconditionally"): the update as it was before the guard, the reference for its cost."""
    from dacan_jax.agents import base

    original = base.update_is_finite
    base.update_is_finite = lambda *args: None
    try:
        yield
    finally:
        base.update_is_finite = original


AGENTS = (
    Case("dacan", "shared torso", DacanConfig.paper_critic()),
    Case("dacan", "separate torsos", DacanConfig.paper_critic(shared_torso=False)),
    # The default since the learning issue: DrQ-v2's trunk and twin heads in place of the paper's critic.
    Case("dacan", "trunk 50, twin Q", DacanConfig()),
    Case("ddqn", "", DdqnConfig()),
    Case("ddpg", "3 pairs, unrolled", DdpgConfig()),
    Case("ddpg", "3 pairs, vmapped", DdpgConfig(stacked_apply="vmap"), quick=False),
    Case("maddpg", "3 actors", MaddpgConfig()),
    Case("nnc", "", NncConfig()),
    Case("hybrid_sac", "twin critics", HybridSacConfig()),
    # The references for agents.base.XLA_CPU_OPTIONS: the same updates under XLA's defaults.
    Case("dacan", "shared torso, XLA defaults", DacanConfig.paper_critic(), xla_defaults=True),
    Case("ddqn", "XLA defaults", DdqnConfig(), xla_defaults=True),
    # The references for the non-finite guard: the same updates applied unconditionally.
    Case("dacan", "trunk 50, twin Q, no guard", DacanConfig(), guard=False),
    Case("ddqn", "no guard", DdqnConfig(), guard=False),
    # The paper's batch is 32; four times the FLOPs move about the same parameter bytes.
    Case("dacan", "shared torso, batch 128", DacanConfig.paper_critic(), batch_size=128, quick=False),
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


def bench_update_steps(agents, rounds: int, iters: int) -> tuple[list[dict], dict]:
    """ms per ``update_step`` of each :class:`Case` (batch 32 unless it says), 80x80x4, with XLA's FLOP
    and byte counts and compile time, and the median ratio of its GFLOP/s to a 2048^2 f32 matmul's in the
    same round. The agents take turns, ``iters`` calls each per round, and each reports its median round: on a shared,
    noisy machine ratios measured side by side hold better than one long run each. The ceilings, in the
    same rounds: the 2048^2 matmul (the peak), a matmul of the dense layers' own shape (batch 32 times
    1568 x 1568) and the memory bandwidth of a large elementwise op. Returns (rows, ceilings)."""
    prepared = []
    for case in agents:
        with contextlib.nullcontext() if case.guard else without_guard(case.agent):  # traced inside
            agent = make(case.agent, BENCH_SPEC, case.config)
            state = agent.init(jax.random.key(0))
            batch = jax.device_put(random_batch(BENCH_SPEC.obs_shape, *agent.action_spec, case.batch_size))
            update = jax.jit(agent.pure_update_step, donate_argnums=0) if case.xla_defaults else agent.update_step
            start = time.perf_counter()
            compiled = update.lower(state, batch).compile()  # the jitted, donating update, compiled once
            compile_s = time.perf_counter() - start
        cost = compiled.cost_analysis()
        cost = cost[0] if isinstance(cost, (list, tuple)) else cost
        state, _ = compiled(state, batch)
        jax.block_until_ready(state)
        prepared.append({"name": case.agent, "variant": case.variant, "batch_size": case.batch_size, "update": compiled, "state": state,
                         "batch": batch, "flops": float(cost.get("flops", float("nan"))),
                         "bytes": float(cost.get("bytes accessed", float("nan"))), "compile_s": compile_s, "times": []})
    size = 2048
    a, b = (jax.random.normal(jax.random.key(i), (size, size), jax.numpy.float32) for i in (0, 1))
    matmul = jit(lambda a, b: a @ b)  # under the agents' compiler options
    jax.block_until_ready(matmul(a, b))
    # The dense layers' own shape in the update: batch 32 times a 1568 x 1568 kernel.
    skinny_a = jax.random.normal(jax.random.key(2), (32, 1568))
    skinny_b = jax.random.normal(jax.random.key(3), (1568, 1568))
    jax.block_until_ready(matmul(skinny_a, skinny_b))
    length = 2**25  # 128 MiB per array: far beyond a core's 2 MiB L2 (a host's shared L3 may hold them)
    x, y = jax.numpy.ones(length), jax.numpy.ones(length)
    # Reads two arrays, writes one; donating x writes into its pages (a fresh output would page-fault).
    triad = jit(lambda x, y: x + 0.5 * y, donate_argnums=0)
    x = jax.block_until_ready(triad(x, y))
    peaks, skinny, bandwidths = [], [], []  # the ceilings, measured in every round next to the updates
    for _ in range(rounds):
        best = float("inf")
        for _ in range(3):
            start = time.perf_counter()
            jax.block_until_ready(matmul(a, b))
            best = min(best, time.perf_counter() - start)
        peaks.append(2 * size**3 / best / 1e9)
        best = float("inf")
        for _ in range(10):
            start = time.perf_counter()
            jax.block_until_ready(matmul(skinny_a, skinny_b))
            best = min(best, time.perf_counter() - start)
        skinny.append(2 * 32 * 1568**2 / best / 1e9)
        best = float("inf")
        for _ in range(3):
            start = time.perf_counter()
            x = jax.block_until_ready(triad(x, y))
            best = min(best, time.perf_counter() - start)
        bandwidths.append(3 * 4 * length / best / 1e9)
        for p in prepared:
            state = p["state"]
            start = time.perf_counter()
            for _ in range(iters):
                state, metrics = p["update"](state, p["batch"])
            jax.block_until_ready((state, metrics))
            p["times"].append((time.perf_counter() - start) / iters)
            p["state"] = state
    peak, bandwidth = float(np.median(peaks)), float(np.median(bandwidths))
    ceilings = {"matmul_2048_gflops": peak, "matmul_32x1568x1568_gflops": float(np.median(skinny)),
                "memory_gbytes_per_s": bandwidth}
    rows = []
    for p in prepared:
        seconds = float(np.median(p["times"]))
        fractions = [p["flops"] / 1e9 / t / peak for t, peak in zip(p["times"], peaks)]
        rows.append({"agent": p["name"], "variant": p["variant"], "batch_size": p["batch_size"],
                     "ms_per_update": 1e3 * seconds,
                     "gflop_per_update": p["flops"] / 1e9, "achieved_gflops": p["flops"] / 1e9 / seconds,
                     "fraction_of_peak": float(np.median(fractions)), "gbytes_per_update": p["bytes"] / 1e9,
                     "achieved_gbytes_per_s": p["bytes"] / 1e9 / seconds, "compile_s": p["compile_s"]})
    return rows, ceilings


def act_and_store(agent, state, env, buffer, obs, noise_state, key):
    """One acting step of the host loop as a part to time on its own: ``act`` (the one device fetch),
    ``env.step``, ``buffer.add``. ``loop.run_loop`` does the same, batched over its environments."""
    action, noise_state = agent.act(state, obs, noise_state, key, True)
    discrete, continuous = int(action.discrete), np.asarray(action.continuous)
    next_obs, reward, terminated, truncated, info = env.step(agent.to_env_action(discrete, continuous))
    buffer.add(buffer.newest_frame(obs), discrete, continuous, reward, terminated, truncated, buffer.newest_frame(next_obs))
    return next_obs, reward, terminated, truncated, info, noise_state


def bench_parts(steps: int, train_freq: int = 4, scenario: str = "defend_the_center") -> dict:
    """The host loop's parts with DACAN: one acting step (jitted act, env step, buffer add) and one
    update (sample and update_step); their sum per agent step at ``train_freq`` gives steps/s."""
    env = HybridDoomEnv(DoomEnvConfig(scenario=scenario, seed=0))
    agent = make("dacan", spec_from_env(env), DacanConfig())
    buffer = ReplayBuffer(10_000, (80, 80), 4, 1, seed=0)
    state = agent.init(jax.random.key(0))
    obs, _ = env.reset(seed=1)
    noise_state = agent.init_noise(jax.random.key(2))
    # The keys made before the clock starts: an eager PRNG call costs 60 us, and the trainer makes its
    # keys inside its jitted act.
    keys = list(jax.random.split(jax.random.key(3), 2 * steps))
    for step in range(2 * steps):  # the first half warms up (compiles act, fills the buffer)
        if step == steps:
            start = time.perf_counter()
        obs, _, terminated, truncated, _, noise_state = act_and_store(agent, state, env, buffer, obs, noise_state,
                                                                      keys[step])
        if terminated or truncated:
            obs, _ = env.reset()
    act_ms = 1e3 * (time.perf_counter() - start) / steps
    env.close()
    updates = max(steps // train_freq, 10)
    state, _ = agent.update_step(state, buffer.sample(32))
    jax.block_until_ready(state)
    start = time.perf_counter()
    for _ in range(updates):
        state, metrics = agent.update_step(state, buffer.sample(32))
    jax.block_until_ready(state)
    update_ms = 1e3 * (time.perf_counter() - start) / updates
    return {"act_env_store_ms": act_ms, "sample_update_ms": update_ms, "train_freq": train_freq,
            "sum_of_parts_steps_per_s": 1e3 / (act_ms + update_ms / train_freq)}


def trainer_steps_per_s(overrides: list[str]) -> float:
    """Agent steps per second of the real trainer (``dacan_jax.train``) under these overrides, learning on:
    the median over its logging intervals after the first."""
    import csv
    import tempfile
    from pathlib import Path

    from dacan_jax.config import compose
    from dacan_jax.train import train

    cfg = compose(overrides)
    with tempfile.TemporaryDirectory() as run_dir, contextlib.redirect_stdout(io.StringIO()):
        train(cfg, Path(run_dir))
        with open(Path(run_dir) / "metrics.csv") as f:
            rates = [float(r["steps_per_s"]) for r in csv.DictReader(f) if r["kind"] == "train"]
    return float(np.median(rates[1:] if len(rates) > 2 else rates))


def bench_trainer(steps: int, num_envs: int = 1, overlap: bool = False, train_freq: int = 4) -> float:
    """Agent steps per second of the real trainer, DACAN on defend_the_center (:func:`trainer_steps_per_s`)."""
    return trainer_steps_per_s([f"train.total_steps={steps}", "train.learning_starts=200", f"train.train_freq={train_freq}",
                                "train.log_every_updates=25", "buffer.capacity=20000", f"checkpoint.every_steps={steps}",
                                "checkpoint.save_buffer=false", f"env.num_envs={num_envs}", f"train.overlap={overlap}"])


def bench_act_during_update(rounds: int) -> dict:
    """How long DACAN's ``act`` takes to come back while an ``update_step`` runs: alone; queued on the
    update's device (the CPU client runs one device's programs in order, so it waits for the update);
    and on the second device ``train.overlap`` acts on (``loop.acting_device``). Medians of ``rounds``."""
    agent = make("dacan", BENCH_SPEC, DacanConfig())
    state = agent.init(jax.random.key(0))
    learner = Learner(agent, state, overlap=True)  # only for its acting copy and devices
    if learner.acting_device is None:
        raise RuntimeError("no second device to act on: call dacan_jax.loop.request_acting_device() before JAX starts")
    batch = random_batch(BENCH_SPEC.obs_shape, *agent.action_spec, 32)
    obs = np.zeros(BENCH_SPEC.obs_shape, np.uint8)
    acting = (learner.acting, learner.init_noise(jax.random.key(1)), learner.place(jax.random.key(2)))  # what act reads
    on = {"same": jax.device_put(acting, learner.update_device), "acting": acting}

    def act(name):
        acting, noise_state, key = on[name]
        action, _ = agent.act(acting, obs, noise_state, key, True)
        np.asarray(action.discrete)  # the fetch the host loop waits for

    for name in on:
        act(name)
    state, _ = agent.update_step(state, batch)
    jax.block_until_ready(state)
    alone, during = [], {"same": [], "acting": []}
    for _ in range(rounds):
        start = time.perf_counter()
        act("acting")
        alone.append(time.perf_counter() - start)
        for name in during:
            state, _ = agent.update_step(state, batch)
            start = time.perf_counter()
            act(name)
            during[name].append(time.perf_counter() - start)
            jax.block_until_ready(state)
    return {"act_alone_ms": 1e3 * float(np.median(alone)),
            "act_during_update_same_device_ms": 1e3 * float(np.median(during["same"])),
            "act_during_update_acting_device_ms": 1e3 * float(np.median(during["acting"])),
            "acting_device": str(learner.acting_device)}


def bench_env(steps: int, scenario: str = "defend_the_center", rounds: int = 5) -> dict:
    """Agent steps per second of ``HybridDoomEnv`` and of a bare ``DoomGame.make_action`` loop on the
    same engine, settings and buttons (only make_action and the screen read), in ``rounds`` alternating
    chunks of ``steps / rounds`` each; the ratio is the median of the per-round ratios."""
    env = HybridDoomEnv(DoomEnvConfig(scenario=scenario, seed=0))
    rng = np.random.default_rng(0)
    chunk = max(steps // rounds, 1)
    actions = [(int(rng.integers(env.num_discrete)), rng.uniform(-1, 1, 1).astype(np.float32)) for _ in range(chunk)]
    game, table, scale = env.game, env._discrete_table, env._continuous_scale
    frame_skip = env.config.frame_skip
    button_lists = []
    for discrete, continuous in actions:
        buttons = table[discrete].copy()
        buttons[env._first_continuous :] = continuous * scale
        button_lists.append(buttons.tolist())

    wrapped, bare = [], []
    for _ in range(rounds):
        env.reset(seed=0)
        start = time.perf_counter()
        for action in actions:
            _, _, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                env.reset()
        wrapped.append(chunk / (time.perf_counter() - start))

        game.new_episode()
        start = time.perf_counter()
        for buttons in button_lists:
            game.make_action(buttons, frame_skip)
            if game.is_episode_finished():
                game.new_episode()
            else:
                game.get_state().screen_buffer
        bare.append(chunk / (time.perf_counter() - start))
    env.close()
    return {"scenario": scenario, "env_steps_per_s": float(np.median(wrapped)), "bare_steps_per_s": float(np.median(bare)),
            "overhead_ratio": float(np.median(np.asarray(bare) / np.asarray(wrapped)))}


PLATFORM_ID = registration.PLATFORM_ID  # experiment=platform's (dacan_jax.envs.platform)
REFERENCE_PLATFORM_ID = "gym_platform:Platform-v0"  # the hybrid-platform package's, which it reproduces


PLATFORM_AGENTS = (("mpdqn", "mpdqn", ()), ("pdqn", "pdqn", ()), ("dacan", "dacan", ("agent.multipass=false",)),
                   ("dacan_multipass", "dacan", ("agent.multipass=true",)), ("hybrid_sac", "hybrid_sac", ()))


def platform_agents():
    """(row, agent, config) of the Platform agents as ``experiment=platform agent=<agent> OVERRIDES`` composes
    them (with conf/experiment_agent/platform_<agent>.yaml); DACAN with its one critic pass and with
    ``agent.multipass`` (a pass per discrete action)."""
    from dacan_jax.config import compose, to_agent_config

    return tuple((row, name, to_agent_config(compose(["experiment=platform", f"agent={name}", *overrides]).agent))
                 for row, name, overrides in PLATFORM_AGENTS)


def platform_env_ms(env_id: str, actions: list, rounds: int = 3) -> float:
    """ms per agent step of ``env_id`` through the adapter under these actions (resets included), the
    median of ``rounds`` passes after one that warms up (numba compiles the reference's collisions)."""
    from dacan_jax.envs.gymnasium_env import make_gymnasium

    env = make_gymnasium(env_id, seed=0)
    times = []
    for _ in range(rounds + 1):
        env.reset()
        start = time.perf_counter()
        for action in actions:
            _, _, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                env.reset()
        times.append(1e3 * (time.perf_counter() - start) / len(actions))
    env.close()
    return float(np.median(times[1:]))


def bench_platform(env_steps: int, iters: int, trainer_steps: int) -> dict:
    """Platform (docs/platform.md), where the state is 9 numbers and the host loop is the cost: the
    environment alone (random actions, through the adapter), the project's and the reference's in turn in this
    process, and their ratio; each agent's ``act`` and ``update_step`` (batch 128) in ms; and the trainer's agent
    steps/s end to end (experiment=platform, MP-DQN, an update every step)."""
    from dacan_jax.envs.gymnasium_env import make_gymnasium

    env = make_gymnasium(PLATFORM_ID, seed=0)
    spec = env.spec_for_agents()
    obs, _ = env.reset()
    env.close()
    rng = np.random.default_rng(0)
    actions = [(int(rng.integers(3)), rng.uniform(-1, 1, 3).astype(np.float32)) for _ in range(env_steps)]
    env_ms = platform_env_ms(PLATFORM_ID, actions)
    try:
        reference_ms = platform_env_ms(REFERENCE_PLATFORM_ID, actions)
    except ValueError:  # hybrid-platform not installed: pip install -e ".[platform]"
        reference_ms = float("nan")

    agents = {}
    batch = Batch(obs=rng.uniform(-1, 1, (128, *spec.obs_shape)).astype(np.float32),
                  action_discrete=rng.integers(0, 3, 128).astype(np.int32),
                  action_continuous=rng.uniform(-1, 1, (128, 3)).astype(np.float32),
                  reward=rng.uniform(0, 0.1, 128).astype(np.float32), terminated=np.zeros(128, np.float32),
                  next_obs=rng.uniform(-1, 1, (128, *spec.obs_shape)).astype(np.float32))
    batch = jax.device_put(batch)
    for row, name, config in platform_agents():
        agent = make(name, spec, config)
        state = agent.init(jax.random.key(0))
        noise_state, key = agent.init_noise(jax.random.key(1)), jax.random.key(2)
        action, _ = agent.act(state, np.asarray(obs), noise_state, key, True)
        int(action.discrete)
        start = time.perf_counter()
        for _ in range(iters):
            action, noise_state = agent.act(state, np.asarray(obs), noise_state, key, True)
            int(action.discrete)  # the host fetch the loop makes
        act_ms = 1e3 * (time.perf_counter() - start) / iters
        state, _ = agent.update_step(state, batch)
        jax.block_until_ready(state)
        start = time.perf_counter()
        for _ in range(iters):
            state, _ = agent.update_step(state, batch)
        jax.block_until_ready(state)
        agents[row] = {"act_ms": act_ms, "update_ms": 1e3 * (time.perf_counter() - start) / iters}

    overrides = ["experiment=platform", "agent=mpdqn", f"train.total_steps={trainer_steps}", "train.total_episodes=null",
                 "train.learning_starts=200", "train.log_every_updates=50", f"checkpoint.every_steps={trainer_steps}",
                 "checkpoint.save_buffer=false"]
    trainer = trainer_steps_per_s(overrides)
    reference_trainer = (trainer_steps_per_s(overrides + [f"env.id={REFERENCE_PLATFORM_ID}"])
                         if np.isfinite(reference_ms) else float("nan"))
    mpdqn = agents["mpdqn"]
    return {"env_step_ms": env_ms, "env_steps_per_s": 1e3 / env_ms, "reference_env_step_ms": reference_ms,
            "reference_over_project_env_ms": reference_ms / env_ms, "agents": agents,
            "trainer_mpdqn_steps_per_s": trainer, "trainer_mpdqn_reference_env_steps_per_s": reference_trainer,
            "sum_of_parts_mpdqn_steps_per_s": 1e3 / (env_ms + mpdqn["act_ms"] + mpdqn["update_ms"])}


def sample_ms(buffer, rounds: int, samples: int = 200, prioritized: bool = False) -> float:
    """Median over ``rounds`` of the ms that one ``sample(32)`` takes (with prioritized replay, together with
    the ``update_priorities`` that follows every update)."""
    td = np.random.default_rng(0).uniform(0.0, 2.0, 32)
    times = []
    for _ in range(rounds):
        start = time.perf_counter()
        for _ in range(samples):
            buffer.sample(32)
            if prioritized:
                buffer.update_priorities(buffer.last_sampled, td)
        times.append((time.perf_counter() - start) * 1e3 / samples)
    return float(np.median(times))


def bench_replay_memory(capacity: int = 100_000, rounds: int = 5) -> dict:
    """Replay bytes per transition, and the process RSS before and after filling a buffer of ``capacity``;
    then the ms of one batch from it, uniform and prioritized (``buffer.prioritized``), on the same frames."""
    import psutil

    process = psutil.Process()
    before = process.memory_info().rss
    buffer = ReplayBuffer(capacity, (80, 80), 4, 1)
    frame = np.zeros((80, 80), np.uint8)
    action = np.zeros(1, np.float32)
    for t in range(capacity):  # every page written, as in a long run
        buffer.add(frame, 0, action, 0.0, False, t % 500 == 499, frame)
    after = process.memory_info().rss
    uniform_ms = sample_ms(buffer, rounds)
    prioritized = PrioritizedReplayBuffer(capacity, (80, 80), 4, 1, beta_steps=capacity)
    prioritized.load_state_dict(buffer.state_dict())  # the same slots, every transition at priority 1
    prioritized_ms = sample_ms(prioritized, rounds, prioritized=True)
    return {"capacity": capacity, "bytes_per_transition": buffer.nbytes / buffer.capacity,
            "buffer_gib": buffer.nbytes / 2**30, "rss_before_gib": before / 2**30, "rss_after_gib": after / 2**30,
            "sample_ms": uniform_ms, "prioritized_sample_ms": prioritized_ms,
            "prioritized_over_uniform": prioritized_ms / uniform_ms}


def main(argv: list[str] | None = None) -> int:
    request_acting_device()  # before JAX starts: the overlap measurements act on a second CPU device
    parser = argparse.ArgumentParser(description="Benchmark dacan_jax's hot path; every number from this process")
    parser.add_argument("--quick", action="store_true", help="fewer iterations (about two minutes)")
    parser.add_argument("--smoke", action="store_true", help="--quick's rows, one iteration each: every field, no usable numbers (tests)")
    parser.add_argument("--json", default=None, help="write the results to this path")
    parser.add_argument("--num-envs", default="1,2,4,8", help="engine counts for the trainer's steps/s (comma list)")
    parser.add_argument("--trainer-steps", type=int, default=None, help="agent steps per trainer measurement")
    args = parser.parse_args(argv)
    rounds, iters, env_steps, parts_steps, trainer_steps = (
        (1, 1, 200, 40, 300) if args.smoke else (3, 2, 1000, 200, 400) if args.quick else (10, 5, 5000, 1000, 3000))
    trainer_steps = args.trainer_steps or trainer_steps
    num_envs = [int(n) for n in args.num_envs.split(",")]

    # One compilation cache for this process's trainer runs: each builds a new agent, whose functions
    # XLA would otherwise compile again (the steps/s exclude the first logging interval either way).
    if not jax.config.jax_compilation_cache_dir:
        import atexit
        import shutil
        import tempfile

        cache = tempfile.mkdtemp(prefix="dacan_jax_benchmark_xla_cache_")
        atexit.register(shutil.rmtree, cache, ignore_errors=True)
        jax.config.update("jax_compilation_cache_dir", cache)
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)

    results = {"device": str(jax.devices()[0])}
    cases = [case for case in AGENTS if case.quick] if args.quick or args.smoke else AGENTS
    results["update_step"], ceilings = bench_update_steps(cases, rounds, iters)
    peak, bandwidth = ceilings["matmul_2048_gflops"], ceilings["memory_gbytes_per_s"]
    results["matmul_peak"] = {"size": 2048, "gflops": peak}
    results["matmul_update_shape"] = {"shape": "32x1568 @ 1568x1568", "gflops": ceilings["matmul_32x1568x1568_gflops"]}
    results["memory_bandwidth"] = {"array_mib": 128, "gbytes_per_s": bandwidth}
    results["env"] = bench_env(env_steps)
    # The host loop's parts, the trainer and the trainer with overlap, in rounds: the machine drifts from
    # minute to minute, so each ratio is the median of its rounds' ratios.
    parts, plain, overlapped = [], [], []
    for _ in range(1 if args.quick or args.smoke else 3):
        parts.append(bench_parts(parts_steps))
        plain.append(bench_trainer(trainer_steps))
        overlapped.append(bench_trainer(trainer_steps, overlap=True))
    sums, plain, overlapped = (np.asarray([p["sum_of_parts_steps_per_s"] for p in parts]), np.asarray(plain),
                               np.asarray(overlapped))
    training = {k: float(np.median([p[k] for p in parts])) for k in ("act_env_store_ms", "sample_update_ms")}
    training.update(train_freq=parts[0]["train_freq"], sum_of_parts_steps_per_s=float(np.median(sums)),
                    trainer_steps_per_s=float(np.median(plain)), trainer_vs_parts=float(np.median(plain / sums)),
                    trainer_overlap_steps_per_s=float(np.median(overlapped)),
                    overlap_vs_no_overlap=float(np.median(overlapped / plain)),
                    rounds=[{"sum_of_parts": float(a), "trainer": float(b), "trainer_overlap": float(c)}
                            for a, b, c in zip(sums, plain, overlapped)])
    results["training"] = training
    results["num_envs"] = {str(n): training["trainer_steps_per_s"] if n == 1 else
                           bench_trainer(trainer_steps, num_envs=n) for n in num_envs}
    results["act_during_update"] = bench_act_during_update(3 if args.smoke else 10)
    results["replay"] = bench_replay_memory(rounds=1 if args.smoke else 5)
    results["platform"] = bench_platform(env_steps, 10 * iters, max(trainer_steps, 300))

    skinny = ceilings["matmul_32x1568x1568_gflops"]
    print(f"device: {results['device']}; dense f32 matmul peak {peak:.0f} GFLOP/s (2048^2); at the update's dense "
          f"shape (32x1568 @ 1568x1568) {skinny:.0f} GFLOP/s ({skinny / peak:.0%} of peak); memory bandwidth "
          f"{bandwidth:.1f} GB/s (x + 0.5 y, 128 MiB arrays); medians of the rounds")
    print(f"{'update_step (batch 32, 80x80x4, corridor)':40s} {'ms':>7s} {'GFLOP':>6s} {'GFLOP/s':>7s} "
          f"{'of peak':>7s} {'GB':>6s} {'GB/s':>5s} {'compile s':>9s}")
    for row in results["update_step"]:
        print(f"{(row['agent'] + ' ' + row['variant']).strip():40s} {row['ms_per_update']:7.2f} "
              f"{row['gflop_per_update']:6.3f} {row['achieved_gflops']:7.1f} {row['fraction_of_peak']:7.1%} "
              f"{row['gbytes_per_update']:6.3f} {row['achieved_gbytes_per_s']:5.1f} {row['compile_s']:9.2f}")
    rows = {(r["agent"], r["variant"]): r for r in results["update_step"]}
    dacan, ddqn = rows["dacan", "shared torso"], rows["ddqn", ""]
    print(f"dacan (shared torso) / ddqn update_step: {dacan['ms_per_update'] / ddqn['ms_per_update']:.2f}x; "
          f"agents.base.XLA_CPU_OPTIONS / XLA defaults: dacan "
          f"{dacan['ms_per_update'] / rows['dacan', 'shared torso, XLA defaults']['ms_per_update']:.2f}x, ddqn "
          f"{ddqn['ms_per_update'] / rows['ddqn', 'XLA defaults']['ms_per_update']:.2f}x")
    guarded, unguarded = rows["dacan", "trunk 50, twin Q"], rows["dacan", "trunk 50, twin Q, no guard"]
    print(f"non-finite guard / none: dacan (trunk 50, twin Q) {guarded['ms_per_update'] / unguarded['ms_per_update']:.2f}x, "
          f"ddqn {ddqn['ms_per_update'] / rows['ddqn', 'no guard']['ms_per_update']:.2f}x")
    env = results["env"]
    print(f"env {env['scenario']}: {env['env_steps_per_s']:.0f} steps/s, bare make_action loop "
          f"{env['bare_steps_per_s']:.0f} steps/s, overhead ratio {env['overhead_ratio']:.2f}")
    t = results["training"]
    print(f"training (dacan, defend_the_center, train_freq {t['train_freq']}): act+env+store {t['act_env_store_ms']:.2f} ms, "
          f"sample+update {t['sample_update_ms']:.1f} ms -> sum of parts {t['sum_of_parts_steps_per_s']:.1f} steps/s; "
          f"trainer {t['trainer_steps_per_s']:.1f} steps/s ({t['trainer_vs_parts']:.2f}x the parts), "
          f"with overlap {t['trainer_overlap_steps_per_s']:.1f} ({t['overlap_vs_no_overlap']:.2f}x)")
    if len(t["rounds"]) > 1:
        print("  rounds (sum of parts / trainer / with overlap): " + ", ".join(
            f"{r['sum_of_parts']:.1f}/{r['trainer']:.1f}/{r['trainer_overlap']:.1f}" for r in t["rounds"]))
    a = results["act_during_update"]
    print(f"act alone {a['act_alone_ms']:.2f} ms; while an update runs: on its device {a['act_during_update_same_device_ms']:.2f} ms, "
          f"on the acting device ({a['acting_device']}) {a['act_during_update_acting_device_ms']:.2f} ms")
    print("trainer steps/s by env.num_envs: " + ", ".join(f"{n}: {v:.1f}" for n, v in results["num_envs"].items()))
    r = results["replay"]
    print(f"replay: {r['bytes_per_transition']:.0f} bytes per transition, {r['buffer_gib']:.3f} GiB at "
          f"{r['capacity']:,}; process RSS {r['rss_before_gib']:.2f} -> {r['rss_after_gib']:.2f} GiB filling it")
    print(f"replay sample (batch 32, 80x80x4, {r['capacity']:,} held): uniform {r['sample_ms']:.2f} ms, prioritized "
          f"with its priority update {r['prioritized_sample_ms']:.2f} ms ({r['prioritized_over_uniform']:.2f}x)")
    p = results["platform"]
    print(f"platform env: {p['env_step_ms']:.3f} ms a step ({p['env_steps_per_s']:.0f} steps/s), the reference "
          f"(hybrid-platform) {p['reference_env_step_ms']:.3f} ms: {p['reference_over_project_env_ms']:.1f}x")
    print("platform agents: " + ", ".join(
        f"{name} act {a['act_ms']:.2f} ms, update_step (batch 128) {a['update_ms']:.2f} ms" for name, a in p["agents"].items()))
    print(f"platform trainer (mpdqn, an update every step): {p['trainer_mpdqn_steps_per_s']:.0f} steps/s "
          f"({p['trainer_mpdqn_reference_env_steps_per_s']:.0f} on the reference env); sum of its parts (env + act + "
          f"update) {p['sum_of_parts_mpdqn_steps_per_s']:.0f} steps/s")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(results, f, indent=2)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

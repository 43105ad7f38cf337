"""DACAN learns: the synthetic hybrid probe is solved within 2,000 updates on CPU."""

import dataclasses
import time

import jax
import numpy as np
import pytest

from dacan_jax.agents import DacanConfig, make
from dacan_jax.envs import HybridProbeEnv, spec_from_env
from dacan_jax.loop import collect_and_learn, evaluate_greedy
from dacan_jax.noise import NoiseConfig
from dacan_jax.replay import ReplayBuffer

# A small network and a fast schedule: the probe tests the losses, not the paper's capacity.
PROBE_CONFIG = DacanConfig.paper_critic(
    tau=0.01,
    critic_learning_rate=1e-3,
    actor_learning_rate=1e-3,
    torso_features=64,
    actor_to_critic=64,
    noise=NoiseConfig("gaussian", scale=0.3),
)


def random_policy_return(env, episodes, seed):
    rng = np.random.default_rng(seed)
    total = 0.0
    for episode in range(episodes):
        env.reset(seed=seed + episode)
        action = (int(rng.integers(env.num_discrete)), rng.uniform(-1, 1, env.num_continuous))
        total += env.step(action)[1]
    return total / episodes


@pytest.mark.parametrize("num_continuous, overlap, bound", [(1, False, "tanh"), (2, True, "tanh"),
                                                          (2, False, "inverting_gradients")])
def test_dacan_solves_the_hybrid_probe(num_continuous, overlap, bound):
    """With ``overlap`` the loop acts on the second CPU device (tests/conftest.py), one update old."""
    env = HybridProbeEnv(num_discrete=3, num_continuous=num_continuous)
    agent = make("dacan", spec_from_env(env), dataclasses.replace(PROBE_CONFIG, continuous_bound=bound))
    state = agent.init(jax.random.key(1))
    buffer = ReplayBuffer(5000, (36, 36), 1, num_continuous, seed=1)
    start = time.perf_counter()
    result = collect_and_learn(
        env, agent, state, buffer, 1, total_steps=2000, learning_starts=200, train_freq=1, batch_size=64,
        overlap=overlap,
    )
    elapsed = time.perf_counter() - start
    greedy = evaluate_greedy(env, agent, result.state, episodes=200)
    baseline = random_policy_return(env, 200, seed=5)
    print(f"n={num_continuous}, overlap={overlap}, {bound}: greedy return {greedy.mean():.3f}, random {baseline:.3f}, {elapsed:.1f}s for 2000 steps")
    assert int(result.state.step) == 2000 - 200 + 1
    assert baseline < 0.25  # the task is not solved by chance
    assert greedy.mean() >= 0.85  # the optimum is 1

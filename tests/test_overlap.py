"""``train.overlap``: ``act`` runs on a second device, on parameters one update old, while the update
runs on the first (tests/conftest.py asks JAX for the second CPU device, as the trainer does)."""

import jax
import numpy as np
import pytest

from dacan_jax import loop
from dacan_jax.agents import DacanConfig, make
from dacan_jax.benchmark import random_batch
from dacan_jax.envs import HybridProbeEnv, spec_from_env
from dacan_jax.loop import Learner


def same(a, b) -> bool:
    return jax.tree.all(jax.tree.map(np.array_equal, jax.device_get(a), jax.device_get(b)))


@pytest.fixture
def probe_agent():
    env = HybridProbeEnv(num_discrete=3, num_continuous=1)
    return env, make("dacan", spec_from_env(env), DacanConfig.paper_critic(torso_features=64, actor_to_critic=64))


def test_overlap_acts_on_the_second_device_one_update_old(probe_agent):
    env, agent = probe_agent
    state = agent.init(jax.random.key(1))
    learner = Learner(agent, state, overlap=True)
    assert (str(learner.update_device), str(learner.acting_device)) == ("cpu:0", "cpu:1")
    before = jax.device_get(state.params.online)
    batch = random_batch(env.observation_space.shape, 3, 1, 8)
    learner.update(batch)
    assert {str(d) for x in jax.tree.leaves(learner.acting.params.online) for d in x.devices()} == {"cpu:1"}
    assert same(learner.acting.params.online, before)  # one update old
    after_one = jax.device_get(learner.state.params.online)
    assert not same(after_one, before)
    learner.update(batch)
    assert same(learner.acting.params.online, after_one)
    assert {str(d) for x in jax.tree.leaves(learner.state) for d in x.devices()} == {"cpu:0"}

    # act gives the same action on either device
    obs, _ = env.reset(seed=0)
    noise, key = learner.init_noise(jax.random.key(3)), learner.place(jax.random.key(4))
    on_acting, _ = agent.act(learner.acting, obs, noise, key, True)
    on_update, _ = agent.act(*jax.device_put((learner.acting, obs, noise, key), learner.update_device), True)
    assert next(iter(on_acting.continuous.devices())) == learner.acting_device
    assert int(on_acting.discrete) == int(on_update.discrete)
    np.testing.assert_allclose(on_acting.continuous, on_update.continuous, atol=1e-6)


def test_overlap_without_a_second_device_says_so_and_acts_one_update_old(probe_agent, monkeypatch):
    env, agent = probe_agent
    state = agent.init(jax.random.key(0))
    monkeypatch.setattr(loop, "acting_device", lambda device: None)  # as when JAX started before the request
    with pytest.warns(UserWarning, match="no second device to act on"):
        learner = Learner(agent, state, overlap=True)
    before = jax.device_get(state.params.online)
    learner.update(random_batch(env.observation_space.shape, 3, 1, 8))
    assert learner.acting_device is None and learner.place(before) is before
    assert same(learner.acting.params.online, before)
    assert not same(learner.state.params.online, before)


def test_no_overlap_acts_on_the_newest_state(probe_agent):
    env, agent = probe_agent
    learner = Learner(agent, agent.init(jax.random.key(0)))
    learner.update(random_batch(env.observation_space.shape, 3, 1, 8))
    assert learner.acting is learner.state and learner.acting_device is None

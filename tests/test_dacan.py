"""DACAN's update_step and act: jit equivalence, shapes, exact Polyak, and each actor's direction."""

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from absl.testing import parameterized

from dacan_jax.agents import DacanConfig, make
from dacan_jax.agents.dacan import continuous_actor_loss, make_loss_fn, mixed_continuous_actions
from dacan_jax.envs import EnvSpec
from dacan_jax.noise import NoiseConfig
from dacan_jax.replay import Batch

OBS_SHAPE = (36, 36, 2)
SMALL = dict(torso_features=32, actor_to_critic=32)


def make_batch(num_discrete, num_continuous, batch_size=8, seed=0, same_obs=False):
    rng = np.random.default_rng(seed)
    obs = rng.integers(0, 256, (batch_size, *OBS_SHAPE), dtype=np.uint8)
    if same_obs:
        obs[:] = obs[0]
    return Batch(
        obs=obs,
        action_discrete=rng.integers(0, num_discrete, batch_size).astype(np.int32),
        action_continuous=rng.uniform(-1, 1, (batch_size, num_continuous)).astype(np.float32),
        reward=rng.normal(size=batch_size).astype(np.float32),
        terminated=(rng.uniform(size=batch_size) < 0.3).astype(np.float32),
        next_obs=rng.integers(0, 256, (batch_size, *OBS_SHAPE), dtype=np.uint8),
    )


def q_at_own_actions(agent_networks, params, batch):
    """max_a_d Q(s, mu_c(s), a_d) with the given params (all online)."""
    features = agent_networks.features(params.critic, batch.obs)
    actor_input = agent_networks.actor_input(features, batch.obs)
    actions = agent_networks.continuous_actions(params.continuous_actors, actor_input)
    return jnp.max(agent_networks.q_values(params.critic, features, actions), axis=-1)


class UpdateStepTest(parameterized.TestCase):
    @chex.variants(with_jit=True, without_jit=True)
    @parameterized.product(num_continuous=(1, 2), shared_torso=(True, False))
    def test_update_step_jit_equivalence_shapes_and_polyak(self, num_continuous, shared_torso):
        tau = 0.05
        spec = EnvSpec(OBS_SHAPE, 3, num_continuous)
        agent = make("dacan", spec, DacanConfig.paper_critic(tau=tau, shared_torso=shared_torso, **SMALL))
        state = agent.init(jax.random.key(0))
        batch = make_batch(3, num_continuous)

        new_state, metrics = self.variant(agent.pure_update_step)(state, batch)
        reference, _ = jax.jit(agent.pure_update_step)(state, batch)

        def comparable(s):
            return s._replace(key=jax.random.key_data(s.key))

        chex.assert_trees_all_close(comparable(new_state), comparable(reference), rtol=1e-4, atol=1e-5)
        chex.assert_trees_all_equal_shapes_and_dtypes(state, new_state)
        self.assertEqual(int(new_state.step), 1)
        for name in ("critic_loss", "continuous_actor_loss", "discrete_actor_loss", "q_mean", "advantage_mean", "entropy"):
            self.assertTrue(np.isfinite(float(metrics[name])), name)
        # The continuous actors are stacked: leading axis n on every leaf.
        for leaf in jax.tree.leaves(new_state.params.online.continuous_actors):
            self.assertEqual(leaf.shape[0], num_continuous)
        # Every target moved by exactly tau toward its new online network.
        expected = jax.tree.map(
            lambda online, target: tau * online + (1 - tau) * target,
            new_state.params.online,
            state.params.target,
        )
        chex.assert_trees_all_close(new_state.params.target, expected, rtol=1e-6, atol=1e-7)
        # And the online networks did move (a stub that returns its input would fail here).
        moved = jax.tree.map(lambda a, b: jnp.any(a != b), new_state.params.online, state.params.online)
        self.assertTrue(all(jax.tree.leaves(jax.tree.map(bool, moved.critic))))
        self.assertTrue(any(bool(x) for x in jax.tree.leaves(moved.discrete_actor)))
        self.assertTrue(any(bool(x) for x in jax.tree.leaves(moved.continuous_actors)))

    @parameterized.parameters(1, 2)
    def test_continuous_actor_update_raises_q_at_its_output(self, num_continuous):
        spec = EnvSpec(OBS_SHAPE, 3, num_continuous)
        agent = make("dacan", spec, DacanConfig.paper_critic(actor_learning_rate=1e-3, **SMALL))
        networks = agent.networks
        state = agent.init(jax.random.key(1))
        batch = make_batch(3, num_continuous, batch_size=16, seed=1)
        new_state, _ = agent.pure_update_step(state, batch)
        old = state.params.online
        # Judge the new actors by the critic they were trained against (the old one).
        moved = old._replace(continuous_actors=new_state.params.online.continuous_actors)
        before = jnp.mean(q_at_own_actions(networks, old, batch))
        after = jnp.mean(q_at_own_actions(networks, moved, batch))
        self.assertGreater(float(after), float(before))

    def test_discrete_actor_update_raises_probability_of_positive_advantage(self):
        spec = EnvSpec(OBS_SHAPE, 4, 1)
        agent = make("dacan", spec, DacanConfig.paper_critic(actor_learning_rate=1e-3, **SMALL))
        networks = agent.networks
        state = agent.init(jax.random.key(2))
        batch = make_batch(4, 1, batch_size=8, seed=2, same_obs=True)
        old = state.params.online
        features = networks.features(old.critic, batch.obs[:1])
        q = networks.q_values(old.critic, features, batch.action_continuous[:1])[0]
        logits = networks.discrete_logits(old.discrete_actor, networks.actor_input(features, batch.obs[:1]))[0]
        advantage = q - jnp.sum(jax.nn.softmax(logits) * q)
        best = int(jnp.argmax(advantage))
        self.assertGreater(float(advantage[best]), 0.0)
        # Every sample took the best action, at the same continuous action and state.
        batch = batch._replace(
            action_discrete=np.full(8, best, np.int32),
            action_continuous=np.repeat(batch.action_continuous[:1], 8, axis=0),
        )
        new_state, _ = agent.pure_update_step(state, batch)
        # Judge the new actor on the features it was trained on (the old critic's, when shared).
        new_logits = networks.discrete_logits(
            new_state.params.online.discrete_actor, networks.actor_input(features, batch.obs[:1])
        )[0]
        self.assertGreater(float(jax.nn.softmax(new_logits)[best]), float(jax.nn.softmax(logits)[best]))

    def test_jitted_update_step_donates_and_runs(self):
        spec = EnvSpec(OBS_SHAPE, 2, 1)
        agent = make("dacan", spec, DacanConfig.paper_critic(**SMALL))
        state = agent.init(jax.random.key(3))
        for seed in range(3):
            state, metrics = agent.update_step(state, make_batch(2, 1, seed=seed))
        self.assertEqual(int(state.step), 3)
        self.assertTrue(np.isfinite(float(metrics["critic_loss"])))


class ActTest(parameterized.TestCase):
    @parameterized.parameters("simplex", "gaussian", "ou")
    def test_act_greedy_and_exploring(self, noise_kind):
        spec = EnvSpec(OBS_SHAPE, 3, 2)
        agent = make("dacan", spec, DacanConfig.paper_critic(noise=NoiseConfig(noise_kind, scale=0.5), **SMALL))
        state = agent.init(jax.random.key(0))
        obs = make_batch(3, 2, batch_size=1).obs[0]
        networks = agent.networks
        params = state.params.online
        features = networks.features(params.critic, obs[None])
        actor_input = networks.actor_input(features, obs[None])
        mean_action = networks.continuous_actions(params.continuous_actors, actor_input)[0]
        greedy_discrete = int(jnp.argmax(networks.discrete_logits(params.discrete_actor, actor_input)[0]))

        noise_state = agent.init_noise(jax.random.key(1))
        greedy, _ = agent.act(state, obs, noise_state, jax.random.key(2), False)
        self.assertEqual(int(greedy.discrete), greedy_discrete)
        np.testing.assert_allclose(greedy.continuous, mean_action, rtol=1e-5, atol=1e-6)

        continuous, discrete = [], []
        for i in range(30):
            action, noise_state = agent.act(state, obs, noise_state, jax.random.key(10 + i), True)
            continuous.append(np.asarray(action.continuous))
            discrete.append(int(action.discrete))
        continuous = np.stack(continuous)
        self.assertEqual(continuous.shape, (30, 2))
        self.assertTrue(np.all(np.abs(continuous) <= 1.0))
        self.assertGreater(float(np.std(continuous[:, 0])), 1e-3)  # noise was added
        self.assertGreater(len(set(discrete)), 1)  # sampled from a near-uniform softmax


def test_make_rejects_unknown_agent_and_bad_config():
    spec = EnvSpec(OBS_SHAPE, 2, 1)
    with pytest.raises(ValueError, match="unknown agent 'sac'; valid agents: dacan"):
        make("sac", spec)
    with pytest.raises(ValueError, match="tau=0"):
        make("dacan", spec, DacanConfig.paper_critic(tau=0.0))
    with pytest.raises(ValueError, match="unknown noise kind 'pink'"):
        make("dacan", spec, DacanConfig.paper_critic(noise=NoiseConfig("pink")))
    with pytest.raises(ValueError, match="continuous_bound='sigmoid'; valid: tanh, inverting_gradients"):
        make("dacan", spec, DacanConfig.paper_critic(continuous_bound="sigmoid"))


def test_paper_config_is_section_10():
    paper = DacanConfig.paper()
    assert paper.critic_learning_rate == paper.actor_learning_rate == 1e-7
    assert paper.tau == 0.001 and paper.gamma == 0.99 and paper.noise.kind == "simplex"
    assert paper.torso_features == paper.actor_to_critic == 1568


@pytest.mark.parametrize("max_grad_norm", [None, 10.0, 1e-3])
def test_one_pass_adam_equals_optax_chain_and_apply_updates(max_grad_norm):
    """Adam.step == optax's chain(clip_by_global_norm, adam).update + apply_updates, step after step
    (1e-3 clips every step, 10 none of them, None has no clipping stage)."""
    import optax

    from dacan_jax.agents.base import Adam

    rng = np.random.default_rng(0)
    params = {"w": jnp.asarray(rng.normal(size=(5, 7)), jnp.float32), "b": jnp.zeros(7), "s": jnp.ones(())}
    adam = Adam(1e-2, max_grad_norm)
    state, reference_state, reference = adam.init(params), adam.reference.init(params), params
    for step in range(5):
        grads = jax.tree.map(lambda p: jnp.asarray(rng.normal(size=p.shape), jnp.float32) * (step + 1), params)
        params, state = jax.jit(adam.step)(grads, state, params)
        updates, reference_state = adam.reference.update(grads, reference_state, reference)
        reference = optax.apply_updates(reference, updates)
        chex.assert_trees_all_close(params, reference, rtol=1e-5, atol=1e-7)
        chex.assert_trees_all_close(state, reference_state, rtol=1e-5, atol=1e-7)
    assert jax.tree.structure(state) == jax.tree.structure(reference_state)


def test_compiler_options_apply_on_cpu_and_fall_back_when_xla_rejects_them(monkeypatch):
    from dacan_jax.agents import base

    assert base.compiler_options() == base.XLA_CPU_OPTIONS  # the suite runs on the CPU
    monkeypatch.setattr(base, "XLA_CPU_OPTIONS", {"xla_cpu_experimental_ynn_fusion_type": "NOT_A_FUSION_TYPE"})
    base.compiler_options.cache_clear()
    try:
        with pytest.warns(UserWarning, match="NOT_A_FUSION_TYPE"):
            assert base.compiler_options() is None
        assert float(base.jit(lambda x: x * 2)(3.0)) == 6.0  # XLA's defaults
    finally:
        base.compiler_options.cache_clear()


@pytest.mark.parametrize("num_continuous", [1, 2])
def test_update_step_equals_the_straightforward_version(num_continuous):
    """DACAN's update (the actor-to-critic layer's state half computed once per state, dense weights
    stored (out, in), one-pass Adam, compiled with the agents' XLA options) gives the numbers of the
    straightforward one: flax's nn.Conv and nn.Dense layers, a dense layer over [features, actions]
    for every Q, and optax's chain + apply_updates + incremental_update, under XLA's default options,
    over three updates."""
    import dataclasses

    import flax.linen as nn
    import optax

    from dacan_jax.agents import dacan
    from dacan_jax.agents.base import polyak
    from dacan_jax.networks import HybridNetworks

    class FlaxBaseNetwork(nn.Module):  # the paper's base network in flax's own layers
        features: int

        @nn.compact
        def __call__(self, obs):
            x = obs.astype(jnp.float32) / 255.0
            x = nn.relu(nn.Conv(32, (8, 8), (4, 4), padding="VALID")(x))
            x = nn.relu(nn.Conv(64, (4, 4), (2, 2), padding="VALID")(x))
            x = nn.relu(nn.Conv(32, (3, 3), (1, 1), padding="VALID")(x))
            return nn.relu(nn.Dense(self.features)(x.reshape(x.shape[:-3] + (-1,))))

    def flax_dense(layer):  # networks.Dense's {"weight": (out, in)} as nn.Dense's {"kernel": (in, out)}
        return {"kernel": jnp.swapaxes(layer["weight"], -1, -2), "bias": layer["bias"]}

    def dense(layer, x):
        return nn.Dense(layer["bias"].shape[-1]).apply({"params": flax_dense(layer)}, x)

    @dataclasses.dataclass(frozen=True)
    class Straightforward(HybridNetworks):
        def features(self, critic_params, obs):
            torso = dict(critic_params["params"]["torso"], Dense_0=flax_dense(critic_params["params"]["torso"]["Dense_0"]))
            return FlaxBaseNetwork(self.torso_features).apply({"params": torso}, obs)

        def q_values(self, critic_params, features, actions):
            p = critic_params["params"]
            layer = p["actor_to_critic_layer"]
            kernel = jnp.concatenate([layer["weight_features"], layer["weight_actions"]], axis=1).T  # (F + n, W)
            h = jax.nn.relu(jnp.concatenate([features, actions], axis=-1) @ kernel + layer["bias"])
            return dense(p["q_layer"], h)

        def project(self, critic_params, features):
            return features

        def q_from_projection(self, critic_params, features, actions):
            return self.q_values(critic_params, features, actions)

        def discrete_logits(self, discrete_params, actor_input):
            return dense(discrete_params["params"]["Dense_0"], actor_input)

        def continuous_actions(self, continuous_params, actor_input):
            layer = continuous_params["params"]["Dense_0"]  # (n, 1, F) weights, one actor per row
            return jnp.stack([jnp.tanh(dense(jax.tree.map(lambda a: a[j], layer), actor_input))[..., 0]
                              for j in range(layer["bias"].shape[0])], axis=-1)

    spec = EnvSpec(OBS_SHAPE, 3, num_continuous)
    config = DacanConfig.paper_critic(tau=0.05, max_grad_norm=1.0, **SMALL)
    agent = make("dacan", spec, config)
    networks = agent.networks
    straight = Straightforward(networks.num_discrete, networks.num_continuous, networks.shared_torso,
                             networks.torso_features, networks.actor_to_critic)
    loss_fn = dacan.make_loss_fn(straight, config)
    optimizers = [optax.chain(optax.clip_by_global_norm(1.0), optax.adam(config.critic_learning_rate)),
                  *[optax.chain(optax.clip_by_global_norm(1.0), optax.adam(config.actor_learning_rate))] * 2]

    @jax.jit
    def straightforward_update(state, batch):
        online, target = state.params
        grads, metrics = jax.grad(loss_fn, has_aux=True)(online, target, batch)
        new_params, new_opt_states = [], []
        for opt, g, os, p in zip(optimizers, grads, state.opt_states, online):
            updates, os = opt.update(g, os, p)
            new_params.append(optax.apply_updates(p, updates))
            new_opt_states.append(os)
        online = type(online)(*new_params)
        target = polyak(online, target, config.tau)
        return state._replace(params=(online, target), opt_states=type(state.opt_states)(*new_opt_states)), metrics

    state = agent.init(jax.random.key(0))
    reference = jax.tree.map(jnp.copy, state)  # agent.update_step donates state
    for seed in range(3):
        batch = make_batch(3, num_continuous, seed=seed)
        state, metrics = agent.update_step(state, batch)  # under agents.base.XLA_CPU_OPTIONS; the reference: XLA's defaults
        reference, reference_metrics = straightforward_update(reference, batch)
        for name in reference_metrics:
            np.testing.assert_allclose(metrics[name], reference_metrics[name], rtol=1e-4, atol=1e-6, err_msg=name)
        chex.assert_trees_all_close(tuple(state.params), tuple(reference.params), rtol=1e-4, atol=1e-6)
        chex.assert_trees_all_close(state.opt_states, reference.opt_states, rtol=1e-4, atol=1e-6)


class InvertingGradientsTest(parameterized.TestCase):
    """``continuous_bound="inverting_gradients"``: linear actors, clipped where they act and in the targets,
    bounded in their objective's gradient by Hausknecht and Stone's inversion."""

    def setUp(self):
        spec = EnvSpec(OBS_SHAPE, 3, 2)
        self.config = DacanConfig.paper_critic(continuous_bound="inverting_gradients", actor_learning_rate=1e-3, **SMALL)
        self.agent = make("dacan", spec, self.config)
        state = self.agent.init(jax.random.key(4))
        # Actor 0's bias at 3: its linear output lies past the bound 1 on every frame.
        online = state.params.online
        actors = jax.tree.map(lambda x: x, online.continuous_actors)
        actors["params"]["Dense_0"]["bias"] = actors["params"]["Dense_0"]["bias"].at[0].set(3.0)
        online = online._replace(continuous_actors=actors)
        self.state = state._replace(params=state.params._replace(online=online, target=online))
        self.batch = make_batch(3, 2, batch_size=16, seed=4)

    def raw_actions(self, params):
        networks = self.agent.networks
        actor_input = networks.actor_input(networks.features(params.critic, self.batch.obs), self.batch.obs)
        return networks.continuous_actions(params.continuous_actors, actor_input)

    def test_the_actors_are_linear_and_act_inside_the_bounds(self):
        self.assertFalse(self.agent.networks.squash_continuous)
        raw = self.raw_actions(self.state.params.online)
        self.assertTrue(bool(jnp.all(raw[:, 0] > 1.0)))
        noise_state = self.agent.init_noise(jax.random.key(5))
        for explore in (False, True):
            action, _ = self.agent.act(self.state, self.batch.obs[0], noise_state, jax.random.key(6), explore)
            self.assertTrue(bool(jnp.all(jnp.abs(action.continuous) <= 1.0)))
        greedy, _ = self.agent.act(self.state, self.batch.obs[0], noise_state, jax.random.key(6), False)
        np.testing.assert_allclose(greedy.continuous, np.clip(raw[0], -1.0, 1.0), rtol=1e-5, atol=1e-6)

    def test_the_actors_gradient_is_the_inverted_gradient_of_their_objective(self):
        networks, params = self.agent.networks, self.state.params
        online = params.online
        features = networks.features(online.critic, self.batch.obs)
        actor_input = networks.actor_input(features, self.batch.obs)
        raw = self.raw_actions(online)
        others = jnp.clip(self.raw_actions(params.target), -1.0, 1.0)

        # dJ/da at the linear outputs, by hand: the objective of the actors as a function of their actions.
        def objective(actions):
            mixed = mixed_continuous_actions(actions, others)
            return continuous_actor_loss(jax.vmap(lambda a: networks.q_values(online.critic, features, a))(mixed))

        g = jax.grad(objective)(raw)
        inverted = jnp.where(g < 0, g * (1.0 - raw) / 2.0, g * (raw + 1.0) / 2.0)
        _, pullback = jax.vjp(lambda p: networks.continuous_actions(p, actor_input), online.continuous_actors)
        (expected,) = pullback(inverted)

        loss_fn = make_loss_fn(networks, self.config)
        grads = jax.grad(lambda o: loss_fn(o, params.target, self.batch)[0])(online)
        chex.assert_trees_all_close(grads.continuous_actors, expected, rtol=1e-4, atol=1e-7)
        # Past the bound the inverted cotangent is positive whichever way the critic points: descent lowers a.
        self.assertTrue(bool(jnp.all(inverted[:, 0] > 0.0)))

    def test_an_update_pulls_an_action_past_its_bound_back_toward_it(self):
        new_state, _ = self.agent.pure_update_step(self.state, self.batch)
        before = self.raw_actions(self.state.params.online)[:, 0]
        after = self.raw_actions(new_state.params.online._replace(critic=self.state.params.online.critic))[:, 0]
        self.assertTrue(bool(jnp.all(after < before)))

"""Hybrid SAC's losses on hand-computed cases, its temperatures, update_step and learning on the probe;
and DACAN's exact-expectation discrete actor (lower-variance gradient, learning on the probe)."""

import math

import chex
import jax
import jax.numpy as jnp
import numpy as np

from dacan_jax.agents import DacanConfig, HybridSacConfig, make
from dacan_jax.agents.dacan import (
    discrete_actor_loss,
    discrete_advantage,
    expected_discrete_actor_loss,
)
from dacan_jax.agents.hybrid_sac import (
    continuous_policy_loss,
    discrete_policy_loss,
    soft_target,
    squashed_gaussian_sample,
    temperature_loss,
    twin_critic_loss,
)
from dacan_jax.envs import EnvSpec, HybridProbeEnv, spec_from_env
from dacan_jax.loop import collect_and_learn, evaluate_greedy
from dacan_jax.noise import NoiseConfig
from dacan_jax.replay import Batch, ReplayBuffer

OBS_SHAPE = (36, 36, 2)
SPEC = EnvSpec(OBS_SHAPE, 3, 2)
SMALL = dict(torso_features=32, actor_to_critic=32)


def test_soft_target_by_hand():
    probs = jnp.array([[0.25, 0.75]])
    log_probs = jnp.log(probs)
    q_min = jnp.array([[1.0, 2.0]])
    y = soft_target(jnp.array([0.5]), jnp.array([0.0]), probs, log_probs, q_min, jnp.array([-1.5]), 0.1, 0.2, 0.9)
    value = 0.25 * (1.0 - 0.1 * math.log(0.25)) + 0.75 * (2.0 - 0.1 * math.log(0.75)) - 0.2 * (-1.5)
    chex.assert_trees_all_close(y, jnp.array([0.5 + 0.9 * value]), rtol=1e-6)
    terminal = soft_target(jnp.array([0.5]), jnp.array([1.0]), probs, log_probs, q_min, jnp.array([-1.5]), 0.1, 0.2, 0.9)
    chex.assert_trees_all_close(terminal, jnp.array([0.5]))


def test_twin_critic_loss_sums_both_critics_at_the_taken_action():
    q = jnp.array([[[1.0, 5.0], [0.0, 2.0]], [[2.0, 7.0], [1.0, 3.0]]])  # (2 critics, B=2, k=2)
    loss = twin_critic_loss(q, jnp.array([1, 0]), jnp.array([4.0, 1.0]))
    chex.assert_trees_all_close(loss, ((5 - 4) ** 2 + (0 - 1) ** 2) / 2 + ((7 - 4) ** 2 + (1 - 1) ** 2) / 2)


def test_twin_heads_side_by_side_equal_two_separate_heads():
    """Hybrid SAC's twin critic, ``networks.Critic(heads=2)``, stores both heads' actor-to-critic layers as
    one (2 x width, features + n) weight; head j is relu([f, a] W_j^T + b_j) @ Q_j + q_j with W_j, b_j its
    block of rows."""
    from dacan_jax.networks import Critic as TwinCritic

    critic = TwinCritic(num_discrete=3, num_actions=2, torso_features=16, actor_to_critic=8, heads=2)
    obs = jax.random.randint(jax.random.key(0), (4, *OBS_SHAPE), 0, 256).astype(jnp.uint8)
    actions = jax.random.uniform(jax.random.key(1), (4, 2), minval=-1, maxval=1)
    params = critic.init(jax.random.key(2), obs, actions)
    params = jax.tree.map(lambda x: x + 0.01 * jax.random.normal(jax.random.key(3), x.shape), params)  # nonzero biases
    q = critic.apply(params, obs, actions)
    assert q.shape == (2, 4, 3)
    p = params["params"]
    layer = p["actor_to_critic_layer"]
    features = critic.apply(params, obs, method=TwinCritic.features)
    inputs = jnp.concatenate([features, actions], axis=-1)
    weight = jnp.concatenate([layer["weight_features"], layer["weight_actions"]], axis=1)
    for j in range(2):
        block = slice(8 * j, 8 * (j + 1))
        hidden = jax.nn.relu(inputs @ weight[block].T + layer["bias"][block])
        chex.assert_trees_all_close(q[j], hidden @ p["q_kernel"][j] + p["q_bias"][j], rtol=1e-5, atol=1e-6)
    # Each head is initialised as a layer of its own: its blocks differ.
    initial = critic.init(jax.random.key(2), obs, actions)["params"]["actor_to_critic_layer"]["weight_features"]
    assert not np.allclose(initial[:8], initial[8:])


def test_policy_losses_by_hand():
    logits = jnp.log(jnp.array([[0.5, 0.5]]))
    q_min = jnp.array([[1.0, 3.0]])
    expected = 0.5 * (0.2 * math.log(0.5) - 1.0) + 0.5 * (0.2 * math.log(0.5) - 3.0)
    chex.assert_trees_all_close(discrete_policy_loss(logits, q_min, 0.2), expected, rtol=1e-6)
    # The exact expectation moves probability toward the better action.
    grad = jax.grad(lambda l: discrete_policy_loss(l, q_min, 0.2))(logits)
    assert grad[0, 1] < 0 < grad[0, 0]
    probs = jnp.array([[0.25, 0.75]])
    chex.assert_trees_all_close(continuous_policy_loss(jnp.array([-2.0]), q_min, probs, 0.5),
                                0.5 * -2.0 - (0.25 * 1.0 + 0.75 * 3.0), rtol=1e-6)


def test_squashed_gaussian_log_prob_matches_the_change_of_variables():
    mean, log_std = jnp.array([[0.3, -0.2]]), jnp.array([[-0.5, 0.1]])
    action, log_prob = squashed_gaussian_sample(jax.random.key(0), mean, log_std)
    u = jnp.arctanh(action)
    by_hand = jnp.sum(jax.scipy.stats.norm.logpdf(u, mean, jnp.exp(log_std)) - jnp.log(1 - action**2), axis=-1)
    chex.assert_trees_all_close(log_prob, by_hand, rtol=1e-4)
    assert jnp.all(jnp.abs(action) < 1)


def test_temperature_moves_toward_its_target_entropy():
    above = jax.grad(temperature_loss)(jnp.log(0.1), jnp.array(1.0), 0.5)  # entropy above target
    below = jax.grad(temperature_loss)(jnp.log(0.1), jnp.array(0.2), 0.5)
    assert above > 0 > below  # gradient descent lowers alpha above the target and raises it below


def make_batch(batch_size=8, seed=0, spec=SPEC):
    rng = np.random.default_rng(seed)
    return Batch(
        obs=rng.integers(0, 256, (batch_size, *OBS_SHAPE), dtype=np.uint8),
        action_discrete=rng.integers(0, spec.num_discrete, batch_size).astype(np.int32),
        action_continuous=rng.uniform(-1, 1, (batch_size, spec.num_continuous)).astype(np.float32),
        reward=rng.normal(size=batch_size).astype(np.float32),
        terminated=(rng.uniform(size=batch_size) < 0.3).astype(np.float32),
        next_obs=rng.integers(0, 256, (batch_size, *OBS_SHAPE), dtype=np.uint8),
    )


def test_update_step_shapes_polyak_and_temperatures():
    agent = make("hybrid_sac", SPEC, HybridSacConfig(**SMALL, tau=0.1, alpha_learning_rate=0.05))
    state = agent.init(jax.random.key(0))
    batch = make_batch()
    new_state, metrics = agent.update_step(agent.init(jax.random.key(0)), batch)
    chex.assert_trees_all_equal_shapes_and_dtypes(new_state, state)
    expected, _ = agent.pure_update_step(state, batch)
    chex.assert_trees_all_close(new_state.params, expected.params, rtol=1e-4, atol=1e-5)  # jit == no jit
    target = jax.tree.map(lambda o, t: 0.1 * o + 0.9 * t, new_state.params.online.critic, state.params.target)
    chex.assert_trees_all_close(new_state.params.target, target, rtol=1e-5, atol=1e-7)
    assert all(np.isfinite(float(v)) for v in metrics.values())
    # Each temperature moved opposite to (entropy - target), as its loss says.
    targets = (0.5 * math.log(3), -2.0)
    for i, entropy in enumerate((metrics["entropy"], metrics["entropy_continuous"])):
        moved = float(new_state.params.online.log_alpha[i] - state.params.online.log_alpha[i])
        assert moved != 0 and np.sign(moved) == -np.sign(float(entropy) - targets[i])


def probe_run(agent_name, config, seed=1, steps=2000):
    env = HybridProbeEnv(num_discrete=3, num_continuous=1)
    agent = make(agent_name, spec_from_env(env), config)
    buffer = ReplayBuffer(5000, (36, 36), 1, 1, seed=seed)
    result = collect_and_learn(env, agent, agent.init(jax.random.key(seed)), buffer, seed,
                               total_steps=steps, learning_starts=200, train_freq=1, batch_size=64)
    return evaluate_greedy(env, agent, result.state, episodes=200).mean()


def test_hybrid_sac_solves_the_hybrid_probe():
    config = HybridSacConfig(critic_learning_rate=1e-3, actor_learning_rate=1e-3, tau=0.01, torso_features=64,
                             actor_to_critic=64, initial_alpha=0.05)
    greedy = probe_run("hybrid_sac", config)
    print(f"Hybrid SAC greedy return on the probe: {greedy:.3f} (optimum 1)")
    assert greedy >= 0.85


def test_dacan_expected_discrete_actor_solves_the_probe():
    config = DacanConfig.paper_critic(tau=0.01, critic_learning_rate=1e-3, actor_learning_rate=1e-3, torso_features=64,
                         actor_to_critic=64, noise=NoiseConfig("gaussian", scale=0.3), discrete_actor_loss="expected")
    greedy = probe_run("dacan", config)
    print(f"DACAN (expected discrete actor) greedy return on the probe: {greedy:.3f}")
    assert greedy >= 0.85


def test_expected_discrete_actor_gradient_has_lower_variance_than_sampled():
    """On one fixed state, minibatches whose actions are drawn from the policy: the sampled loss's
    gradient varies with the draws, the exact expectation's does not (it equals their mean)."""
    logits = jnp.array([0.2, -0.4, 0.9])
    q = jnp.array([[1.0, 0.2, -0.5]])
    advantage = discrete_advantage(q, jax.nn.softmax(logits)[None])
    keys = jax.random.split(jax.random.key(0), 400)

    def sampled_grad(key):
        actions = jax.random.categorical(key, logits, shape=(32,))
        return jax.grad(lambda l: discrete_actor_loss(jnp.broadcast_to(l, (32, 3)), actions,
                                                      jnp.broadcast_to(advantage, (32, 3))))(logits)

    sampled = jax.vmap(sampled_grad)(keys)
    expected = jax.grad(lambda l: expected_discrete_actor_loss(l[None], advantage))(logits)
    var_sampled = float(jnp.sum(jnp.var(sampled, axis=0)))
    var_expected = 0.0  # no draw enters it; check that it is the sampled gradients' mean
    chex.assert_trees_all_close(jnp.mean(sampled, axis=0), expected, atol=0.02)
    assert var_sampled > 0 and var_expected / var_sampled < 0.01
    # Through DACAN's own loss (networks, critic, advantage): the discrete actor's gradient per draw.
    from dacan_jax.agents.dacan import make_loss_fn, make_networks

    variances = []
    for mode in ("sampled", "expected"):
        config = DacanConfig.paper_critic(**SMALL, discrete_actor_loss=mode)
        agent = make("dacan", SPEC, config)
        state = agent.init(jax.random.key(0))
        loss_fn = make_loss_fn(make_networks(SPEC, config), config)
        base = make_batch(32, seed=0, spec=SPEC)
        base = base._replace(obs=np.repeat(base.obs[:1], 32, 0), next_obs=np.repeat(base.next_obs[:1], 32, 0),
                             action_continuous=np.repeat(base.action_continuous[:1], 32, 0))
        grad_fn = jax.jit(lambda actions: jax.grad(loss_fn, has_aux=True)(
            state.params.online, state.params.target, base._replace(action_discrete=actions))[0].discrete_actor)
        grads = [np.concatenate([np.ravel(g) for g in jax.tree.leaves(
            grad_fn(np.random.default_rng(draw).integers(0, 3, 32).astype(np.int32)))]) for draw in range(30)]
        variances.append(float(np.var(np.stack(grads), axis=0).sum()))
    print(f"discrete-actor gradient variance over 30 minibatches: sampled {variances[0]:.3g}, expected {variances[1]:.3g}")
    assert variances[0] > 0 and variances[1] < 0.01 * variances[0]

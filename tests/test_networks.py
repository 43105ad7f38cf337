import jax
import jax.numpy as jnp
import numpy as np
import pytest

from dacan_jax.networks import BaseNetwork, HybridNetworks


def test_base_network_is_the_papers():
    params = BaseNetwork().init(jax.random.key(0), jnp.zeros((1, 80, 80, 4), jnp.uint8))["params"]
    kernels = [params[name]["kernel"].shape for name in ("Conv_0", "Conv_1", "Conv_2")] + [params["Dense_0"]["weight"].shape]
    # conv 32 8x8/4 -> 19x19, conv 64 4x4/2 -> 8x8, conv 32 3x3/1 -> 6x6, dense 1568 (weight stored (out, in)).
    assert kernels == [(8, 8, 4, 32), (4, 4, 32, 64), (3, 3, 64, 32), (1568, 6 * 6 * 32)]
    # Xavier (Glorot) uniform: variance 2 / (fan_in + fan_out).
    dense = np.asarray(params["Dense_0"]["weight"])
    np.testing.assert_allclose(dense.var(), 2.0 / (1152 + 1568), rtol=0.05)
    np.testing.assert_array_equal(params["Dense_0"]["bias"], 0.0)


@pytest.mark.parametrize("shared_torso", [True, False])
@pytest.mark.parametrize("num_continuous", [1, 2])
def test_hybrid_networks_outputs(shared_torso, num_continuous):
    networks = HybridNetworks(4, num_continuous, shared_torso)
    params = networks.init(jax.random.key(0), (80, 80, 4))
    obs = jax.random.randint(jax.random.key(1), (5, 80, 80, 4), 0, 256).astype(jnp.uint8)
    features = networks.features(params.critic, obs)
    assert features.shape == (5, 1568)
    actor_input = networks.actor_input(features, obs)
    actions = networks.continuous_actions(params.continuous_actors, actor_input)
    assert actions.shape == (5, num_continuous) and bool(jnp.all(jnp.abs(actions) <= 1.0))
    assert networks.q_values(params.critic, features, actions).shape == (5, 4)
    assert networks.discrete_logits(params.discrete_actor, actor_input).shape == (5, 4)
    # The critic's "actor to critic" layer reads the 1568 features and the n continuous actions.
    layer = params.critic["params"]["actor_to_critic_layer"]
    assert layer["weight_features"].shape == (1568, 1568) and layer["weight_actions"].shape == (1568, num_continuous)
    # Both blocks drawn as columns of one Xavier-uniform (1568, 1568 + n) weight.
    limit = np.sqrt(6 / (1568 + num_continuous + 1568))
    for block in (layer["weight_features"], layer["weight_actions"]):
        assert 0.9 * limit < np.abs(block).max() <= limit + 1e-6
    # Separate torsos give each actor a base network of its own; shared ones make actors heads.
    has_torso = "BaseNetwork_0" in params.discrete_actor["params"]
    assert has_torso == (not shared_torso)
    for leaf in jax.tree.leaves(params.continuous_actors):
        assert leaf.shape[0] == num_continuous
    # The n actors are initialised independently.
    if num_continuous == 2:
        kernel = params.continuous_actors["params"]["Dense_0"]["weight"]
        assert not np.allclose(kernel[0], kernel[1])


@pytest.mark.parametrize("shape", [(1, 7), (5, 7), (2, 3, 7)])  # (1, 7): the matrix-vector path of an act
def test_dense_is_flax_dense_with_the_weight_transposed(shape):
    """networks.Dense stores W as (features, inputs): the numbers of flax's nn.Dense with kernel W^T,
    the same initial values (transposed) from the same key, and the same gradients."""
    import flax.linen as nn

    from dacan_jax.networks import Dense, xavier

    x = jax.random.normal(jax.random.key(0), shape)
    ours = Dense(3).init(jax.random.key(1), x)["params"]
    flax_params = nn.Dense(3, kernel_init=xavier).init(jax.random.key(1), x)["params"]
    assert ours["weight"].shape == (3, 7)
    np.testing.assert_array_equal(ours["weight"], flax_params["kernel"].T)
    params = {"weight": ours["weight"], "bias": jnp.linspace(-1.0, 1.0, 3)}
    as_flax = {"kernel": params["weight"].T, "bias": params["bias"]}

    def loss(p, module):
        return jnp.sum(jnp.tanh(module.apply({"params": p}, x)))

    np.testing.assert_allclose(Dense(3).apply({"params": params}, x),
                               nn.Dense(3).apply({"params": as_flax}, x), rtol=1e-6, atol=1e-6)
    grads, flax_grads = jax.grad(loss)(params, Dense(3)), jax.grad(loss)(as_flax, nn.Dense(3))
    np.testing.assert_allclose(grads["weight"], flax_grads["kernel"].T, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(grads["bias"], flax_grads["bias"], rtol=1e-5, atol=1e-6)


def test_shared_actor_input_blocks_gradient_to_the_critic():
    networks = HybridNetworks(2, 1, shared_torso=True, torso_features=16, actor_to_critic=16)
    params = networks.init(jax.random.key(0), (36, 36, 1))
    obs = jnp.full((2, 36, 36, 1), 100, jnp.uint8)

    def actor_objective(critic_params):
        features = networks.features(critic_params, obs)
        return jnp.sum(networks.continuous_actions(params.continuous_actors, networks.actor_input(features, obs)))

    grads = jax.grad(actor_objective)(params.critic)
    assert all(float(jnp.abs(g).max()) == 0.0 for g in jax.tree.leaves(grads))

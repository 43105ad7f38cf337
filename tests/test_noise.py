import jax
import jax.numpy as jnp
import numpy as np
import pytest

from dacan_jax.noise import NoiseConfig, make_noise, simplex_1d


def rollout(kind, steps=400, n=2, scale=1.0, seed=0):
    noise = make_noise(NoiseConfig(kind, scale=scale))
    state = noise.init(jax.random.key(seed), n)

    def body(state, key):
        value, state = noise.sample(state, key)
        return state, value

    _, values = jax.jit(lambda s: jax.lax.scan(body, s, jax.random.split(jax.random.key(seed + 1), steps)))(state)
    return np.asarray(values)


@pytest.mark.parametrize("kind", ["simplex", "gaussian", "ou"])
def test_noise_shapes_and_determinism(kind):
    a, b = rollout(kind), rollout(kind)
    assert a.shape == (400, 2) and a.dtype == np.float32
    np.testing.assert_array_equal(a, b)  # a pure function of its state and keys
    assert not np.allclose(a, rollout(kind, seed=7))


def test_gaussian_noise_has_the_configured_scale():
    values = rollout("gaussian", steps=4000, scale=0.3)
    assert abs(values.std() - 0.3) < 0.02 and abs(values.mean()) < 0.02
    # Uncorrelated in time.
    assert abs(np.corrcoef(values[:-1, 0], values[1:, 0])[0, 1]) < 0.1


def test_ou_noise_is_correlated_and_mean_reverting():
    values = rollout("ou", steps=4000)
    assert np.corrcoef(values[:-1, 0], values[1:, 0])[0, 1] > 0.7
    assert abs(values[1000:].mean()) < 0.6  # hovers around mu = 0


def test_simplex_noise_is_smooth_bounded_and_independent_per_action():
    values = rollout("simplex", steps=2000, scale=0.5)
    assert np.all(np.abs(values) <= 0.5 + 1e-6)
    assert values.std() > 0.05  # it does move
    steps = np.abs(np.diff(values, axis=0))
    assert steps.max() < 0.25 * (values.max() - values.min())  # smooth, no jumps
    assert np.corrcoef(values[:-1, 0], values[1:, 0])[0, 1] > 0.9
    assert abs(np.corrcoef(values[:, 0], values[:, 1])[0, 1]) < 0.5


def test_simplex_1d_is_zero_on_lattice_points_and_continuous():
    perm = jax.random.permutation(jax.random.key(0), 256).astype(jnp.int32)
    np.testing.assert_allclose(simplex_1d(jnp.arange(10.0), perm), 0.0, atol=1e-7)
    x = jnp.linspace(0.0, 5.0, 5001)
    assert float(jnp.max(jnp.abs(jnp.diff(simplex_1d(x, perm))))) < 0.01


def test_noise_config_rejects_bad_values():
    with pytest.raises(ValueError, match="unknown noise kind 'brown'; valid kinds: simplex, gaussian, ou"):
        make_noise(NoiseConfig("brown"))
    with pytest.raises(ValueError, match="scale=-1"):
        make_noise(NoiseConfig(scale=-1.0))

"""Each DACAN loss on a small hand-computed case, with and without jit (chex.variants)."""

import chex
import jax
import jax.numpy as jnp
import numpy as np
from absl.testing import parameterized

from dacan_jax.agents import dacan


class LossesTest(parameterized.TestCase):
    @chex.variants(with_jit=True, without_jit=True)
    def test_critic_td_target(self):
        reward = jnp.array([1.0, 2.0])
        terminated = jnp.array([0.0, 1.0])
        q_next = jnp.array([[1.0, 3.0], [5.0, 4.0]])
        y = self.variant(dacan.critic_td_target, static_argnums=3)(reward, terminated, q_next, 0.9)
        # y_0 = 1 + 0.9 * max(1, 3); y_1 is terminal: just the reward.
        np.testing.assert_allclose(y, [3.7, 2.0], rtol=1e-6)

    @chex.variants(with_jit=True, without_jit=True)
    def test_critic_loss(self):
        q = jnp.array([[1.0, 2.0], [3.0, 4.0]])
        action = jnp.array([1, 0])
        y = jnp.array([2.5, 2.0])
        loss = self.variant(dacan.critic_loss)(q, action, y)
        np.testing.assert_allclose(loss, ((2.5 - 2.0) ** 2 + (2.0 - 3.0) ** 2) / 2, rtol=1e-6)

    def test_critic_loss_does_not_differentiate_the_target(self):
        q = jnp.array([[1.0, 2.0]])
        grad_y = jax.grad(lambda y: dacan.critic_loss(q, jnp.array([0]), y))(jnp.array([3.0]))
        np.testing.assert_array_equal(grad_y, [0.0])

    @chex.variants(with_jit=True, without_jit=True)
    def test_mixed_continuous_actions(self):
        online = jnp.array([[1.0, 2.0, 3.0]])
        target = jnp.array([[10.0, 20.0, 30.0]])
        mixed = self.variant(dacan.mixed_continuous_actions)(online, target)
        chex.assert_shape(mixed, (3, 1, 3))
        np.testing.assert_array_equal(mixed[:, 0], [[1, 20, 30], [10, 2, 30], [10, 20, 3]])

    def test_mixed_actions_route_gradient_only_to_the_own_column(self):
        target = jnp.zeros((1, 2))
        grad = jax.grad(lambda a: jnp.sum(dacan.mixed_continuous_actions(a, target)[0]))(jnp.ones((1, 2)))
        np.testing.assert_array_equal(grad, [[1.0, 0.0]])

    @chex.variants(with_jit=True, without_jit=True)
    def test_continuous_actor_loss(self):
        q_mixed = jnp.array(
            [
                [[1.0, 3.0], [2.0, 0.0]],  # actor 0: max over a_d -> [3, 2], mean 2.5
                [[0.0, -1.0], [4.0, 1.0]],  # actor 1: -> [0, 4], mean 2
            ]
        )
        loss = self.variant(dacan.continuous_actor_loss)(q_mixed)
        np.testing.assert_allclose(loss, -(2.5 + 2.0), rtol=1e-6)

    @chex.variants(with_jit=True, without_jit=True)
    def test_discrete_advantage(self):
        q = jnp.array([[1.0, 3.0]])
        probs = jnp.array([[0.25, 0.75]])
        advantage = self.variant(dacan.discrete_advantage)(q, probs)
        # V = 0.25 * 1 + 0.75 * 3 = 2.5
        np.testing.assert_allclose(advantage, [[-1.5, 0.5]], rtol=1e-6)

    @chex.variants(with_jit=True, without_jit=True)
    def test_discrete_actor_loss(self):
        logits = jnp.log(jnp.array([[0.25, 0.75], [0.5, 0.5]]))
        action = jnp.array([1, 0])
        advantage = jnp.array([[-1.5, 0.5], [2.0, -2.0]])
        loss = self.variant(dacan.discrete_actor_loss)(logits, action, advantage)
        expected = (-np.log(0.75) * 0.5 + -np.log(0.5) * 2.0) / 2
        np.testing.assert_allclose(loss, expected, rtol=1e-5)

    def test_discrete_actor_loss_does_not_differentiate_the_advantage(self):
        logits = jnp.zeros((1, 2))
        grad = jax.grad(lambda a: dacan.discrete_actor_loss(logits, jnp.array([0]), a))(jnp.ones((1, 2)))
        np.testing.assert_array_equal(grad, np.zeros((1, 2)))

    def test_discrete_actor_gradient_raises_logit_of_positive_advantage(self):
        logits = jnp.zeros((1, 3))
        advantage = jnp.array([[0.0, 1.0, 0.0]])
        grad = jax.grad(dacan.discrete_actor_loss)(logits, jnp.array([1]), advantage)
        # Descending the loss raises logit 1: its gradient is negative, the others positive.
        self.assertLess(float(grad[0, 1]), 0.0)
        self.assertGreater(float(grad[0, 0]), 0.0)

    def test_entropy(self):
        np.testing.assert_allclose(dacan.entropy(jnp.zeros((1, 4))), [np.log(4.0)], rtol=1e-6)
        self.assertLess(float(dacan.entropy(jnp.array([[20.0, 0.0]]))[0]), 1e-6)

    def test_rank_checks(self):
        with self.assertRaises(AssertionError):
            dacan.critic_td_target(jnp.zeros((2, 1)), jnp.zeros(2), jnp.zeros((2, 2)), 0.9)

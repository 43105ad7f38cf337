"""The temporal-difference pieces that every agent's critic shares, written once: the bootstrapped
target and the squared TD error. Each agent's module says what its next-state value is (DACAN: the
max over a_d of the target critic; DDQN: the target network at the online network's argmax; Hybrid
SAC: the soft value) and passes it here.
"""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp


def bootstrapped_target(reward_t: jax.Array, terminated_t: jax.Array, next_value_t: jax.Array, discount) -> jax.Array:
    """y_i = r_i + discount_i (1 - terminal_i) V(s_{i+1}); ``discount``: gamma, or gamma^k per transition
    for n-step batches (``agents.base.bootstrap_discount``). All (B,)."""
    chex.assert_equal_shape([reward_t, terminated_t, next_value_t])
    return reward_t + discount * (1.0 - terminated_t) * next_value_t


def taken(q: jax.Array, action: jax.Array) -> jax.Array:
    """Q at the taken discrete actions: ``q`` (..., B, k), ``action`` (B,) -> (..., B)."""
    return jnp.take_along_axis(q, jnp.broadcast_to(action[:, None], (*q.shape[:-1], 1)), axis=-1)[..., 0]


def squared_td_error(q_taken: jax.Array, td_target: jax.Array) -> jax.Array:
    """mean_i (y_i - Q(s_i, a_i))^2, the target not differentiated; both (B,)."""
    chex.assert_equal_shape([q_taken, td_target])
    return jnp.mean(jnp.square(jax.lax.stop_gradient(td_target) - q_taken))


def q_learning_loss(q: jax.Array, action: jax.Array, td_target: jax.Array) -> jax.Array:
    """J_Q = mean_i (y_i - Q(s_i, .)[a_i])^2 with one Q per discrete action, ``q`` (B, k)."""
    chex.assert_rank([q, action, td_target], [2, 1, 1])
    return squared_td_error(taken(q, action), td_target)

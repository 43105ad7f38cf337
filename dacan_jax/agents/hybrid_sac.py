"""Hybrid SAC (Delalleau, Peter, Alonso, Logut 2019), DACAN's main competitor, on DACAN's networks.

Twin critics Q_1, Q_2 (s, a_c) with one output per discrete action (DACAN's critic shape) and their Polyak
targets; a softmax discrete policy pi_d(k | s) and a tanh-squashed Gaussian continuous policy pi_c(a_c | s),
reparameterised; two temperatures alpha_d, alpha_c tuned toward their own target entropies.
On a batch of N transitions, with a_c' ~ pi_c(s_{i+1}) and pi' = pi_d(s_{i+1}):

- soft target     y_i = r_i + gamma (1 - terminal_i) [ sum_k pi'_k ( min_j Q_j'(s_{i+1}, a_c')_k - alpha_d log pi'_k )
                                                       - alpha_c log pi_c(a_c' | s_{i+1}) ]
- critics         J_Q = sum_j 1/N sum_i (Q_j(s_i, a_{c,i})[a_{d,i}] - y_i)^2
- discrete policy J_d = 1/N sum_i sum_k pi_k(s_i) (alpha_d log pi_k(s_i) - min_j Q_j(s_i, a_c)_k)
                  (the exact expectation over discrete actions; a_c ~ pi_c(s_i), Q held fixed)
- continuous      J_c = 1/N sum_i ( alpha_c log pi_c(a_c | s_i) - sum_k pi_k(s_i) min_j Q_j(s_i, a_c)_k ),
                  a_c = tanh(mu + sigma * eps) (reparameterised; pi_d held fixed)
- temperatures    J(alpha_x) = log alpha_x * (H_x - target_x): entropy above its target lowers alpha_x
                  (H_d = -sum_k pi_k log pi_k, H_c = -E log pi_c(a_c | s))
- targets         theta' <- tau theta + (1 - tau) theta' for both critics

As in DACAN's default, the critics share one base network (twin heads on its features) and the policy is
a head on those features behind a stop-gradient; the README lists every departure from the paper.
"""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

import chex
import flax.linen as nn
import jax
import jax.numpy as jnp
import optax

from dacan_jax.agents import td
from dacan_jax.agents.base import (
    Action,
    ActionSpec,
    Agent,
    OnlineAndTarget,
    bootstrap_discount,
    entropy,
    make_agent,
    make_optimizer,
    make_update_step,
    polyak,
    validate_common,
)
from dacan_jax.networks import Critic, Dense, dummy_obs
from dacan_jax.types import Batch, EnvSpec

LOG_STD_MIN, LOG_STD_MAX = -5.0, 2.0


@dataclasses.dataclass(frozen=True)
class HybridSacConfig:
    """Hybrid SAC's hyperparameters: SAC's (Haarnoja et al. 2018) where the Hybrid SAC paper follows them."""

    gamma: float = 0.99
    tau: float = 0.005
    critic_learning_rate: float = 3e-4
    actor_learning_rate: float = 3e-4
    alpha_learning_rate: float = 3e-4
    max_grad_norm: float | None = 10.0  # as DACAN's default; SAC: none
    initial_alpha: float = 0.1  # both temperatures
    # Target entropies: continuous -n (SAC's -dim A), discrete this fraction of the uniform policy's log k.
    target_entropy_continuous_per_dim: float = -1.0
    target_entropy_discrete_ratio: float = 0.5
    torso_features: int = 1568
    actor_to_critic: int = 1568
    n_step: int = 1  # n-step returns (the replay buffer forms them); paper: 1

    @classmethod
    def paper(cls) -> "HybridSacConfig":
        return cls(max_grad_norm=None)

    def validate(self) -> None:
        validate_common(self)
        if not self.initial_alpha > 0:
            raise ValueError(f"initial_alpha={self.initial_alpha!r}; it must be > 0")
        if not 0.0 <= self.target_entropy_discrete_ratio <= 1.0:
            raise ValueError(f"target_entropy_discrete_ratio={self.target_entropy_discrete_ratio!r}; it must lie in [0, 1]")


# -- networks -----------------------------------------------------------------------------------------


class HybridPolicy(nn.Module):
    """Heads on the critic's (detached) features: discrete logits, Gaussian mean and log std of n actions."""

    num_discrete: int
    num_continuous: int

    @nn.compact
    def __call__(self, features: jax.Array):
        logits = Dense(self.num_discrete)(features)
        mean = Dense(self.num_continuous)(features)
        log_std = jnp.clip(Dense(self.num_continuous)(features), LOG_STD_MIN, LOG_STD_MAX)
        return logits, mean, log_std


class HybridSacParams(NamedTuple):
    critic: dict  # the base network and both Q heads
    policy: dict
    log_alpha: jax.Array  # (2,): log alpha_d, log alpha_c


class HybridSacOptStates(NamedTuple):
    critic: optax.OptState
    policy: optax.OptState
    log_alpha: optax.OptState


class HybridSacState(NamedTuple):
    params: OnlineAndTarget  # online: HybridSacParams; target: the critics' params
    opt_states: HybridSacOptStates
    step: jax.Array
    key: jax.Array


# -- the losses ---------------------------------------------------------------------------------------


def squashed_gaussian_sample(key: jax.Array, mean: jax.Array, log_std: jax.Array) -> tuple[jax.Array, jax.Array]:
    """a = tanh(mean + std * eps), reparameterised, and log pi(a | s) summed over the n dimensions,
    with the tanh change of variables log(1 - tanh(u)^2) = 2 (log 2 - u - softplus(-2 u))."""
    u = mean + jnp.exp(log_std) * jax.random.normal(key, mean.shape)
    gaussian = jax.scipy.stats.norm.logpdf(u, mean, jnp.exp(log_std))
    log_det = 2.0 * (math.log(2.0) - u - jax.nn.softplus(-2.0 * u))
    return jnp.tanh(u), jnp.sum(gaussian - log_det, axis=-1)


def soft_target(reward, terminated, probs_next, log_probs_next, q_next_min, log_prob_c_next, alpha_d, alpha_c, gamma):
    """y_i = r_i + gamma (1 - terminal_i) [sum_k pi'_k (min_j Q_j'_k - alpha_d log pi'_k) - alpha_c log pi_c']."""
    chex.assert_equal_shape([probs_next, log_probs_next, q_next_min])
    chex.assert_equal_shape([reward, terminated, log_prob_c_next])
    soft_value = jnp.sum(probs_next * (q_next_min - alpha_d * log_probs_next), axis=-1) - alpha_c * log_prob_c_next
    return td.bootstrapped_target(reward, terminated, soft_value, gamma)


def twin_critic_loss(q_twin: jax.Array, action_discrete: jax.Array, td_target: jax.Array) -> jax.Array:
    """sum_j mean_i (Q_j(s_i, a_c)[a_d] - y_i)^2; ``q_twin`` (2, B, k), the target not differentiated."""
    chex.assert_rank(q_twin, 3)
    q_taken = td.taken(q_twin, action_discrete)  # (2, B)
    return jnp.sum(jax.vmap(td.squared_td_error, in_axes=(0, None))(q_taken, td_target))


def discrete_policy_loss(logits: jax.Array, q_min: jax.Array, alpha_d: jax.Array) -> jax.Array:
    """mean_i sum_k pi_k (alpha_d log pi_k - Q_k): the exact expectation over discrete actions; Q fixed."""
    chex.assert_equal_shape([logits, q_min])
    log_probs = jax.nn.log_softmax(logits)
    return jnp.mean(jnp.sum(jnp.exp(log_probs) * (alpha_d * log_probs - jax.lax.stop_gradient(q_min)), axis=-1))


def continuous_policy_loss(log_prob_c: jax.Array, q_min: jax.Array, probs: jax.Array, alpha_c: jax.Array) -> jax.Array:
    """mean_i (alpha_c log pi_c(a_c | s_i) - sum_k pi_k Q_k(s_i, a_c)), a_c reparameterised; pi_d fixed."""
    chex.assert_equal_shape([q_min, probs])
    return jnp.mean(alpha_c * log_prob_c - jnp.sum(jax.lax.stop_gradient(probs) * q_min, axis=-1))


def temperature_loss(log_alpha: jax.Array, entropy: jax.Array, target_entropy: float) -> jax.Array:
    """log alpha * (H - target): its gradient H - target lowers alpha while the entropy is above target."""
    return log_alpha * jax.lax.stop_gradient(entropy - target_entropy)


# -- the agent ----------------------------------------------------------------------------------------


def make_hybrid_sac(env_spec: EnvSpec, config: HybridSacConfig = HybridSacConfig()) -> Agent:
    config.validate()
    k, n = env_spec.num_discrete, env_spec.num_continuous
    if n < 1:
        raise ValueError(f"Hybrid SAC needs at least one continuous action; env_spec has num_continuous={n}")
    critic = Critic(k, n, config.torso_features, config.actor_to_critic, heads=2)  # the twin critics, (2, B, k)
    policy = HybridPolicy(k, n)
    critic_opt = make_optimizer(config.critic_learning_rate, config.max_grad_norm)
    policy_opt = make_optimizer(config.actor_learning_rate, config.max_grad_norm)
    alpha_opt = make_optimizer(config.alpha_learning_rate, None)  # the temperatures: not clipped
    target_entropy_d = config.target_entropy_discrete_ratio * math.log(k)
    target_entropy_c = config.target_entropy_continuous_per_dim * n

    def features(critic_params, obs):
        return critic.apply(critic_params, obs, method=Critic.features)

    def project(critic_params, feats):
        return critic.apply(critic_params, feats, method=Critic.project)

    def q_twin(critic_params, projected, actions):
        """(2, B, k) from ``project(features)`` and (B, n) actions."""
        return critic.apply(critic_params, projected, actions, method=Critic.q_from_projection)

    def init(key: jax.Array) -> HybridSacState:
        k_critic, k_policy, k_state = jax.random.split(key, 3)
        obs = dummy_obs(env_spec.obs_shape)
        critic_params = critic.init(k_critic, obs, jnp.zeros((1, n), jnp.float32))
        policy_params = policy.init(k_policy, features(critic_params, obs))
        log_alpha = jnp.full((2,), math.log(config.initial_alpha), jnp.float32)
        online = HybridSacParams(critic_params, policy_params, log_alpha)
        opt_states = HybridSacOptStates(critic_opt.init(critic_params), policy_opt.init(policy_params), alpha_opt.init(log_alpha))
        return HybridSacState(OnlineAndTarget(online, jax.tree.map(jnp.copy, critic_params)), opt_states,
                              jnp.zeros((), jnp.int32), k_state)

    def loss_fn(online: HybridSacParams, target_critic, batch: Batch, key: jax.Array):
        k_next, k_now = jax.random.split(key)
        alpha = jax.lax.stop_gradient(jnp.exp(online.log_alpha))
        feats = features(online.critic, batch.obs)
        feats_next_online = jax.lax.stop_gradient(features(online.critic, batch.next_obs))
        feats_next_target = features(target_critic, batch.next_obs)

        # Soft target from the current policy at s_{i+1} and the target critics.
        logits_next, mean_next, log_std_next = policy.apply(online.policy, feats_next_online)
        a_next, log_prob_c_next = squashed_gaussian_sample(k_next, mean_next, log_std_next)
        q_next_min = jnp.min(q_twin(target_critic, project(target_critic, feats_next_target), a_next), axis=0)
        td_target = jax.lax.stop_gradient(soft_target(
            batch.reward, batch.terminated, jax.nn.softmax(logits_next), jax.nn.log_softmax(logits_next), q_next_min,
            log_prob_c_next, alpha[0], alpha[1], bootstrap_discount(batch, config.gamma)))
        projected = project(online.critic, feats)  # shared by Q at the stored actions and at the policy's
        loss_critic = twin_critic_loss(q_twin(online.critic, projected, batch.action_continuous), batch.action_discrete,
                                       td_target)

        # Policies at s_i, through the critics held fixed.
        frozen_critic, frozen_feats, frozen_projected = jax.lax.stop_gradient((online.critic, feats, projected))
        logits, mean, log_std = policy.apply(online.policy, frozen_feats)
        a_c, log_prob_c = squashed_gaussian_sample(k_now, mean, log_std)
        q_min = jnp.min(q_twin(frozen_critic, frozen_projected, a_c), axis=0)
        probs = jax.nn.softmax(logits)
        loss_discrete = discrete_policy_loss(logits, q_min, alpha[0])
        loss_continuous = continuous_policy_loss(log_prob_c, q_min, probs, alpha[1])

        # Temperatures toward their target entropies.
        entropy_d = jnp.mean(entropy(logits))
        entropy_c = jnp.mean(-log_prob_c)
        loss_alpha = (temperature_loss(online.log_alpha[0], entropy_d, target_entropy_d)
                      + temperature_loss(online.log_alpha[1], entropy_c, target_entropy_c))
        total = loss_critic + loss_discrete + loss_continuous + loss_alpha
        metrics = {"critic_loss": loss_critic, "discrete_actor_loss": loss_discrete, "continuous_actor_loss": loss_continuous,
                   "q_mean": jnp.mean(q_min), "td_target_mean": jnp.mean(td_target), "entropy": entropy_d,
                   "entropy_continuous": entropy_c, "alpha_discrete": alpha[0], "alpha_continuous": alpha[1]}
        return total, metrics

    update_step = make_update_step(
        loss_fn, HybridSacParams(critic_opt, policy_opt, alpha_opt),
        lambda online, target_critic, step, ok: polyak(online.critic, target_critic, config.tau, ok),  # critics only
    )

    def act(state: HybridSacState, obs: jax.Array, noise_state, key: jax.Array, explore) -> tuple[Action, object]:
        online = state.params.online
        logits, mean, log_std = policy.apply(online.policy, features(online.critic, obs[None]))
        k_discrete, k_continuous = jax.random.split(key)
        sampled_c, _ = squashed_gaussian_sample(k_continuous, mean, log_std)
        discrete = jnp.where(explore, jax.random.categorical(k_discrete, logits[0]), jnp.argmax(logits[0]))
        continuous = jnp.where(explore, sampled_c[0], jnp.tanh(mean[0]))
        return Action(discrete.astype(jnp.int32), continuous), noise_state

    return make_agent("hybrid_sac", config, (critic, policy), init, lambda key: (), act, update_step, ActionSpec(k, n))

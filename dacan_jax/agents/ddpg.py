"""DDPG (Lillicrap et al. 2016), one independent actor-critic per action (paper section 6).

Every button (Shoot, Walk, ...) and every continuous action (turn) gets its own DDPG: a critic
Q_j(s, a_j) that sees only its own action and a tanh actor mu_j(s). The m = buttons + n pairs are
one pytree with a leading axis m, initialised with ``vmap`` and applied by ``map_stacked`` (``vmap``,
or a loop over the axis that XLA's CPU backend runs faster). Button values map to the
discrete action by the threshold f(x) = pressed if x > 0 (:class:`~dacan_jax.agents.action_maps.ButtonMapping`).

For pair j, on a batch of N transitions:

- critic target  y_i = r_i + gamma (1 - terminal_i) Q_j'(s_{i+1}, mu_j'(s_{i+1}))
- critic loss    J_{Q_j} = 1/N sum_i (y_i - Q_j(s_i, a_{j,i}))^2
- actor loss     J_{mu_j} = -1/N sum_i Q_j(s_i, mu_j(s_i))   (the critic held fixed)
- targets        theta' <- tau theta + (1 - tau) theta'
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import chex
import jax
import jax.numpy as jnp
import optax

from dacan_jax.agents import td
from dacan_jax.agents.action_maps import ButtonMapping
from dacan_jax.agents.base import (
    Action,
    ActionSpec,
    Agent,
    OnlineAndTarget,
    Stacked,
    bootstrap_discount,
    explore_continuous,
    make_agent,
    make_optimizer,
    make_update_step,
    polyak,
    validate_common,
)
from dacan_jax.networks import ActorCriticNetworks, ActorCriticParams
from dacan_jax.noise import NoiseConfig, make_noise
from dacan_jax.types import Batch, EnvSpec


@dataclasses.dataclass(frozen=True)
class DdpgConfig:
    """DDPG's (and MADDPG's) hyperparameters. Section 10: lr 2.5e-4, simplex noise, tau 0.001."""

    gamma: float = 0.99
    tau: float = 0.005  # paper: 0.001 (the default takes DACAN's, so both are tuned alike)
    critic_learning_rate: float = 2.5e-4
    actor_learning_rate: float = 2.5e-4
    max_grad_norm: float | None = 10.0  # paper: none
    shared_torso: bool = True  # each actor a head on its critic's features, as DACAN's default
    torso_features: int = 1568
    actor_to_critic: int = 1568
    noise: NoiseConfig = NoiseConfig()
    # How the m stacked pairs are applied: "vmap", or "unroll" (a traced loop over the leading axis,
    # the same numbers). XLA's CPU backend runs vmapped convolutions as grouped convolutions, about 3x
    # slower than m separate ones (``python -m dacan_jax.benchmark``), so the default unrolls.
    stacked_apply: str = "unroll"
    n_step: int = 1  # n-step returns (the replay buffer forms them); paper: 1

    @classmethod
    def paper(cls) -> "DdpgConfig":
        return cls(tau=0.001, max_grad_norm=None)

    def validate(self) -> None:
        validate_common(self)
        if self.stacked_apply not in ("vmap", "unroll"):
            raise ValueError(f"stacked_apply={self.stacked_apply!r}; valid: vmap, unroll")
        self.noise.validate()


class ActorCriticOptStates(NamedTuple):
    critic: optax.OptState
    actors: optax.OptState


class DdpgState(NamedTuple):
    params: OnlineAndTarget  # OnlineAndTarget[ActorCriticParams], every leaf with a leading axis m
    opt_states: ActorCriticOptStates  # one Adam per network, also stacked along m
    step: jax.Array
    key: jax.Array


# -- the losses (shared with MADDPG and NNC) ----------------------------------------------------------


def ddpg_td_target(reward: jax.Array, terminated: jax.Array, q_next_target: jax.Array, gamma) -> jax.Array:
    """y_i = r_i + gamma (1 - terminal_i) Q'(s_{i+1}, mu'(s_{i+1})); all (B,)."""
    chex.assert_rank([reward, terminated, q_next_target], 1)
    return td.bootstrapped_target(reward, terminated, q_next_target, gamma)


squared_td_loss = td.squared_td_error  # J_Q = mean_i (y_i - Q(s_i, a_i))^2


def deterministic_policy_loss(q_at_policy: jax.Array) -> jax.Array:
    """J_mu = -mean_i Q(s_i, mu(s_i)): gradient ascent on Q through the actor."""
    return -jnp.mean(q_at_policy)


def actor_critic_losses(networks: ActorCriticNetworks, online: ActorCriticParams, target: ActorCriticParams,
                        batch: Batch, actions: jax.Array, gamma: float):
    """DDPG's critic and actor losses for one actor-critic over its own (B, m) ``actions``."""
    features = networks.features(online.critic, batch.obs)
    features_next = networks.features(target.critic, batch.next_obs)
    next_actions = networks.actions(target.actors, networks.actor_input(features_next, batch.next_obs))
    td_target = jax.lax.stop_gradient(
        ddpg_td_target(batch.reward, batch.terminated, networks.q_value(target.critic, features_next, next_actions), gamma)
    )
    projected = networks.project(online.critic, features)  # shared by Q at the stored and the policy actions
    q = networks.q_from_projection(online.critic, projected, actions)
    loss_critic = squared_td_loss(q, td_target)
    policy_actions = networks.actions(online.actors, networks.actor_input(features, batch.obs))
    frozen_critic, frozen_projected = jax.lax.stop_gradient((online.critic, projected))
    loss_actor = deterministic_policy_loss(networks.q_from_projection(frozen_critic, frozen_projected, policy_actions))
    metrics = {"critic_loss": loss_critic, "continuous_actor_loss": loss_actor, "q_mean": jnp.mean(q),
               "td_target_mean": jnp.mean(td_target)}
    return loss_critic + loss_actor, metrics


def map_stacked(fn, stacked, mapped, shared, mode: str):
    """``jax.vmap(fn, in_axes=(0, .., 0, None))``: ``fn(*stacked_j, *mapped_j, *shared)`` for every j of the
    leading axis of ``stacked`` (and of ``mapped``), outputs stacked on a leading axis. ``mode="unroll"``
    traces one call per j instead of a batched one; the results are the same."""
    if mode == "vmap":
        in_axes = (0,) * (len(stacked) + len(mapped)) + (None,) * len(shared)
        return jax.vmap(fn, in_axes=in_axes)(*stacked, *mapped, *shared)
    size = jax.tree.leaves(stacked)[0].shape[0]
    outputs = [fn(*jax.tree.map(lambda x: x[j], (*stacked, *mapped)), *shared) for j in range(size)]
    return jax.tree.map(lambda *xs: jnp.stack(xs), *outputs)


def continuous_action_dims(env_spec: EnvSpec) -> tuple[ButtonMapping, int]:
    """The threshold mapping and m = buttons + continuous actions."""
    buttons = ButtonMapping(env_spec.discrete_action_names, env_spec.num_discrete)
    return buttons, len(buttons) + env_spec.num_continuous


# -- the agent ----------------------------------------------------------------------------------------


def make_ddpg(env_spec: EnvSpec, config: DdpgConfig = DdpgConfig()) -> Agent:
    config.validate()
    buttons, m = continuous_action_dims(env_spec)
    networks = ActorCriticNetworks(1, config.shared_torso, config.torso_features, config.actor_to_critic)
    critic_opt = make_optimizer(config.critic_learning_rate, config.max_grad_norm)
    actor_opt = make_optimizer(config.actor_learning_rate, config.max_grad_norm)
    noise = make_noise(config.noise)

    def pair_loss(online: ActorCriticParams, target: ActorCriticParams, own_action: jax.Array, batch: Batch):
        return actor_critic_losses(networks, online, target, batch, own_action[:, None], bootstrap_discount(batch, config.gamma))

    # m independent pairs: mapped over the stacked params and the action columns, batch shared.
    # Each pair's loss depends only on its own params, so the gradient of the sum is per pair.
    def loss_fn(online, target, batch: Batch, key: jax.Array):
        losses, metrics = map_stacked(pair_loss, (online, target), (batch.action_continuous.T,), (batch,),
                                      config.stacked_apply)
        return jnp.sum(losses), jax.tree.map(jnp.mean, metrics)

    def init(key: jax.Array) -> DdpgState:
        k_params, k_state = jax.random.split(key)
        online = jax.vmap(networks.init, in_axes=(0, None))(jax.random.split(k_params, m), env_spec.obs_shape)
        opt_states = ActorCriticOptStates(jax.vmap(critic_opt.init)(online.critic), jax.vmap(actor_opt.init)(online.actors))
        return DdpgState(OnlineAndTarget(online, jax.tree.map(jnp.copy, online)), opt_states, jnp.zeros((), jnp.int32), k_state)

    def init_noise(key: jax.Array):
        return noise.init(key, m)

    # One optimizer per network of every pair (vmapped), so gradient clipping is per network too; any
    # pair's non-finite update skips all of them.
    update_step = make_update_step(loss_fn, ActorCriticParams(Stacked(critic_opt), Stacked(actor_opt)),
                                   lambda online, target, step, ok: polyak(online, target, config.tau, ok))

    def policy(online: ActorCriticParams, obs: jax.Array) -> jax.Array:
        """(m,) every pair's mu_j(s)."""
        def one(params):
            features = networks.features(params.critic, obs[None])
            return networks.actions(params.actors, networks.actor_input(features, obs[None]))[0, 0]
        return map_stacked(one, (online,), (), (), config.stacked_apply)

    def act(state: DdpgState, obs: jax.Array, noise_state, key: jax.Array, explore) -> tuple[Action, object]:
        mean_action = policy(state.params.online, obs)
        continuous, noise_state = explore_continuous(noise, noise_state, key, mean_action, explore)
        return Action(jnp.zeros((), jnp.int32), continuous), noise_state

    return make_agent("ddpg", config, networks, init, init_noise,
                      act, update_step, ActionSpec(1, m), buttons.to_env_action)

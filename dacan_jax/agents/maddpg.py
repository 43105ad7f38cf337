"""MADDPG (Lowe et al. 2017) with one actor per action and a central critic (paper sections 4, 6).

The m actions (one per button, then the continuous ones; the threshold mapping of DDPG turns the
buttons into the discrete action) each have a tanh actor mu_j(s); one critic Q(s, a_1..a_m) sees
them all. As in MADDPG, actor j's gradient holds the other actions at the values stored in the
replay buffer, and the critic's target uses every target actor:

- critic target  y_i = r_i + gamma (1 - terminal_i) Q'(s_{i+1}, mu_1'(s_{i+1}), .., mu_m'(s_{i+1}))
- critic loss    J_Q = 1/N sum_i (y_i - Q(s_i, a_{1,i}, .., a_{m,i}))^2
- actor j        J_{mu_j} = -1/N sum_i Q(s_i, a_{1,i}, .., mu_j(s_i), .., a_{m,i})   (critic held fixed)
- targets        theta' <- tau theta + (1 - tau) theta'

This differs from DACAN's continuous actors, which fill the other actions from their target
actors (not the buffer) and max over a discrete action the critic scores separately.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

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
)
from dacan_jax.agents.dacan import mixed_continuous_actions
from dacan_jax.agents.ddpg import (
    ActorCriticOptStates,
    DdpgConfig,
    DdpgState,
    continuous_action_dims,
    ddpg_td_target,
    squared_td_loss,
)
from dacan_jax.networks import ActorCriticNetworks, ActorCriticParams
from dacan_jax.noise import make_noise
from dacan_jax.types import Batch, EnvSpec


class MaddpgConfig(DdpgConfig):
    """The same fields and section-10 values as DDPG's (lr 2.5e-4, simplex noise, tau 0.001)."""


MaddpgState = DdpgState  # params: OnlineAndTarget[ActorCriticParams] with one critic and m stacked actors


def maddpg_actor_loss(q_mixed: jax.Array) -> jax.Array:
    """sum_j J_{mu_j} = -sum_j mean_i Q(s_i, .., mu_j(s_i), ..); ``q_mixed``: (m, B)."""
    return -jnp.sum(jnp.mean(q_mixed, axis=-1))


def make_maddpg(env_spec: EnvSpec, config: MaddpgConfig = MaddpgConfig()) -> Agent:
    config.validate()
    buttons, m = continuous_action_dims(env_spec)
    networks = ActorCriticNetworks(m, config.shared_torso, config.torso_features, config.actor_to_critic)
    critic_opt = make_optimizer(config.critic_learning_rate, config.max_grad_norm)
    actor_opt = make_optimizer(config.actor_learning_rate, config.max_grad_norm)
    noise = make_noise(config.noise)

    def loss_fn(online: ActorCriticParams, target: ActorCriticParams, batch: Batch):
        features = networks.features(online.critic, batch.obs)
        features_next = networks.features(target.critic, batch.next_obs)
        next_actions = networks.actions(target.actors, networks.actor_input(features_next, batch.next_obs))
        q_next = networks.q_value(target.critic, features_next, next_actions)
        td_target = jax.lax.stop_gradient(ddpg_td_target(batch.reward, batch.terminated, q_next, bootstrap_discount(batch, config.gamma)))
        projected = networks.project(online.critic, features)  # shared by Q at the stored and the mixed actions
        q = networks.q_from_projection(online.critic, projected, batch.action_continuous)
        loss_critic = squared_td_loss(q, td_target)

        # Row j: actor j's online action, every other action as stored in the buffer.
        policy_actions = networks.actions(online.actors, networks.actor_input(features, batch.obs))
        mixed = mixed_continuous_actions(policy_actions, batch.action_continuous)  # (m, B, m)
        frozen_critic, frozen_projected = jax.lax.stop_gradient((online.critic, projected))
        q_mixed = jax.vmap(lambda actions: networks.q_from_projection(frozen_critic, frozen_projected, actions))(mixed)
        loss_actors = maddpg_actor_loss(q_mixed)
        metrics = {"critic_loss": loss_critic, "continuous_actor_loss": loss_actors / m, "q_mean": jnp.mean(q),
                   "td_target_mean": jnp.mean(td_target)}
        return loss_critic + loss_actors, metrics

    def init(key: jax.Array) -> MaddpgState:
        k_params, k_state = jax.random.split(key)
        online = networks.init(k_params, env_spec.obs_shape)
        opt_states = ActorCriticOptStates(critic_opt.init(online.critic), jax.vmap(actor_opt.init)(online.actors))
        return DdpgState(OnlineAndTarget(online, jax.tree.map(jnp.copy, online)), opt_states, jnp.zeros((), jnp.int32), k_state)

    def init_noise(key: jax.Array):
        return noise.init(key, m)

    # One optimizer per actor (vmapped), so each actor's gradient is clipped on its own.
    update_step = make_update_step(lambda online, target, batch, key: loss_fn(online, target, batch),
                                   ActorCriticParams(critic_opt, Stacked(actor_opt)),
                                   lambda online, target, step, ok: polyak(online, target, config.tau, ok))

    def act(state: MaddpgState, obs: jax.Array, noise_state, key: jax.Array, explore) -> tuple[Action, object]:
        online = state.params.online
        features = networks.features(online.critic, obs[None])
        mean_action = networks.actions(online.actors, networks.actor_input(features, obs[None]))[0]
        continuous, noise_state = explore_continuous(noise, noise_state, key, mean_action, explore)
        return Action(jnp.zeros((), jnp.int32), continuous), noise_state

    return make_agent("maddpg", config, networks, init, init_noise,
                      act, update_step, ActionSpec(1, m), buttons.to_env_action)

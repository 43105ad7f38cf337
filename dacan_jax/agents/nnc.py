"""NNC, the naive network combination (paper section 5): an independent DDQN picks the discrete
action and an independent DDPG the continuous ones, each learning only from its own view.

- DDQN  Q_d(s)[a_d]: y_i = r_i + gamma (1 - terminal_i) Q_d'(s_{i+1}, argmax_a Q_d(s_{i+1}, a)),
        J = 1/N sum_i (y_i - Q_d(s_i, a_{d,i}))^2; hard target copy every ``target_update_period``;
        epsilon-greedy. It never sees a_c.
- DDPG  Q_c(s, a_c), mu_c(s): y_i = r_i + gamma (1 - terminal_i) Q_c'(s_{i+1}, mu_c'(s_{i+1})),
        J_Q = 1/N sum_i (y_i - Q_c(s_i, a_{c,i}))^2, J_mu = -1/N sum_i Q_c(s_i, mu_c(s_i)); Polyak
        targets; simplex noise. It never sees a_d.

Both come from one batch in one jitted ``update_step``; the discrete actions are the environment's
own (no turn table: turning is the DDPG's job), so ``to_env_action`` is the identity.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import optax

from dacan_jax.agents.base import (
    Action,
    ActionSpec,
    Agent,
    OnlineAndTarget,
    bootstrap_discount,
    explore_continuous,
    make_agent,
    make_optimizer,
    make_update_step,
    polyak,
)
from dacan_jax.agents.ddpg import ActorCriticOptStates, actor_critic_losses
from dacan_jax.agents.ddqn import (
    double_q_target,
    epsilon_greedy,
    linear_epsilon,
    q_learning_loss,
)
from dacan_jax.networks import ActorCriticNetworks, ActorCriticParams, QNetwork, dummy_obs
from dacan_jax.noise import NoiseConfig, make_noise
from dacan_jax.types import Batch, EnvSpec


@dataclasses.dataclass(frozen=True)
class NncConfig:
    """Section 10: lr 2.5e-4, simplex noise, tau 0.001; the DDQN half takes DDQN's target period and epsilon."""

    gamma: float = 0.99
    tau: float = 0.005  # paper: 0.001 (as DACAN's default)
    learning_rate: float = 2.5e-4  # every network
    max_grad_norm: float | None = 10.0  # paper: none
    target_update_period: int = 1000
    epsilon_start: float = 1.0
    epsilon_end: float = 0.1
    epsilon_decay_updates: int = 12_500
    shared_torso: bool = True  # the DDPG's actor on its critic's features
    torso_features: int = 1568
    actor_to_critic: int = 1568
    noise: NoiseConfig = NoiseConfig()
    n_step: int = 1  # n-step returns (the replay buffer forms them); paper: 1

    @classmethod
    def paper(cls) -> "NncConfig":
        return cls(tau=0.001, max_grad_norm=None)

    def validate(self) -> None:
        from dacan_jax.agents.base import validate_common
        from dacan_jax.agents.ddpg import DdpgConfig
        from dacan_jax.agents.ddqn import DdqnConfig

        DdqnConfig(self.gamma, self.learning_rate, self.max_grad_norm, self.target_update_period, self.epsilon_start,
                   self.epsilon_end, self.epsilon_decay_updates, self.torso_features).validate()
        DdpgConfig(self.gamma, self.tau, self.learning_rate, self.learning_rate, self.max_grad_norm, self.shared_torso,
                   self.torso_features, self.actor_to_critic, self.noise).validate()
        validate_common(self)


class NncParams(NamedTuple):
    q: dict  # the DDQN's Q network
    actor_critic: ActorCriticParams  # the DDPG's critic and n stacked actors


class NncOptStates(NamedTuple):
    q: optax.OptState
    actor_critic: ActorCriticOptStates


class NncState(NamedTuple):
    params: OnlineAndTarget  # OnlineAndTarget[NncParams]
    opt_states: NncOptStates
    step: jax.Array
    key: jax.Array


def make_nnc(env_spec: EnvSpec, config: NncConfig = NncConfig()) -> Agent:
    config.validate()
    if env_spec.num_continuous < 1:
        raise ValueError(f"NNC needs at least one continuous action; env_spec has num_continuous={env_spec.num_continuous}")
    q_network = QNetwork(env_spec.num_discrete, config.torso_features)
    actor_critic = ActorCriticNetworks(env_spec.num_continuous, config.shared_torso, config.torso_features, config.actor_to_critic)
    q_opt, critic_opt, actor_opt = (make_optimizer(config.learning_rate, config.max_grad_norm) for _ in range(3))
    noise = make_noise(config.noise)

    def epsilon(step):
        return linear_epsilon(step, config.epsilon_start, config.epsilon_end, config.epsilon_decay_updates)

    def loss_fn(online: NncParams, target: NncParams, batch: Batch):
        # The DDQN's view: (s, a_d, r, s').
        q = q_network.apply(online.q, batch.obs)
        q_next_online = jax.lax.stop_gradient(q_network.apply(online.q, batch.next_obs))
        y = double_q_target(batch.reward, batch.terminated, q_next_online, q_network.apply(target.q, batch.next_obs),
                            bootstrap_discount(batch, config.gamma))
        loss_q = q_learning_loss(q, batch.action_discrete, y)
        # The DDPG's view: (s, a_c, r, s').
        loss_ac, ac_metrics = actor_critic_losses(actor_critic, online.actor_critic, target.actor_critic, batch,
                                                  batch.action_continuous, bootstrap_discount(batch, config.gamma))
        q_taken = jnp.take_along_axis(q, batch.action_discrete[:, None], axis=-1)[:, 0]
        metrics = {"discrete_q_loss": loss_q, "discrete_q_mean": jnp.mean(q_taken), **ac_metrics}
        return loss_q + loss_ac, metrics

    def init(key: jax.Array) -> NncState:
        k_q, k_ac, k_state = jax.random.split(key, 3)
        online = NncParams(q_network.init(k_q, dummy_obs(env_spec.obs_shape)),
                           actor_critic.init(k_ac, env_spec.obs_shape))
        opt_states = NncOptStates(q_opt.init(online.q), ActorCriticOptStates(critic_opt.init(online.actor_critic.critic),
                                                                             actor_opt.init(online.actor_critic.actors)))
        return NncState(OnlineAndTarget(online, jax.tree.map(jnp.copy, online)), opt_states, jnp.zeros((), jnp.int32), k_state)

    def init_noise(key: jax.Array):
        return noise.init(key, env_spec.num_continuous)

    def move_targets(online: NncParams, target: NncParams, step, ok) -> NncParams:  # DDQN's hard copy, DDPG's Polyak
        return NncParams(optax.periodic_update(online.q, target.q, step, config.target_update_period),
                         polyak(online.actor_critic, target.actor_critic, config.tau, ok))

    learn = make_update_step(lambda online, target, batch, key: loss_fn(online, target, batch),
                             NncParams(q_opt, ActorCriticParams(critic_opt, actor_opt)), move_targets,
                             critic_grads=lambda grads: grads.actor_critic.critic)

    def update_step(state: NncState, batch: Batch) -> tuple[NncState, dict]:
        state, metrics = learn(state, batch)
        metrics["epsilon"] = epsilon(state.step)
        return state, metrics

    def act(state: NncState, obs: jax.Array, noise_state, key: jax.Array, explore) -> tuple[Action, object]:
        online = state.params.online
        k_discrete, k_noise = jax.random.split(key)
        q = q_network.apply(online.q, obs[None])[0]
        discrete = jnp.where(explore, epsilon_greedy(k_discrete, q, epsilon(state.step)), jnp.argmax(q))
        features = actor_critic.features(online.actor_critic.critic, obs[None])
        mean_action = actor_critic.actions(online.actor_critic.actors, actor_critic.actor_input(features, obs[None]))[0]
        continuous, noise_state = explore_continuous(noise, noise_state, k_noise, mean_action, explore)
        return Action(discrete.astype(jnp.int32), continuous), noise_state

    return make_agent("nnc", config, (q_network, actor_critic), init, init_noise,
                      act, update_step, ActionSpec(env_spec.num_discrete, env_spec.num_continuous))

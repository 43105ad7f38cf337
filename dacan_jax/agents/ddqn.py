"""Double DQN (paper section 4; van Hasselt et al. 2016) with turning discretised (section 6).

- target      y_i = r_i + gamma (1 - terminal_i) Q'(s_{i+1}, argmax_a Q(s_{i+1}, a))
              (the online network picks the action, the target network evaluates it)
- loss        J = 1/N sum_i (y_i - Q(s_i, a_i))^2
- target net  theta' <- theta every ``target_update_period`` updates (hard, section 10: 1000)
- acting      epsilon-greedy, epsilon linear from 1 to 0.1 (section 10) over ``epsilon_decay_updates``

The flat discrete actions are the experiment's discrete actions combined with its turn offsets
(:class:`~dacan_jax.agents.action_maps.TurnTable`); ``to_env_action`` maps an index back.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import chex
import jax
import jax.numpy as jnp
import optax

from dacan_jax.agents import td
from dacan_jax.agents.action_maps import TurnTable
from dacan_jax.agents.base import (
    Action,
    ActionSpec,
    Agent,
    OnlineAndTarget,
    bootstrap_discount,
    make_agent,
    make_optimizer,
    make_update_step,
    validate_common,
)
from dacan_jax.networks import QNetwork, dummy_obs
from dacan_jax.types import Batch, EnvSpec


@dataclasses.dataclass(frozen=True)
class DdqnConfig:
    """DDQN's hyperparameters; section 10 gives the learning rate, epsilon range and target period."""

    gamma: float = 0.99
    learning_rate: float = 2.5e-4
    max_grad_norm: float | None = 10.0  # paper: none
    target_update_period: int = 1000  # updates between hard copies
    epsilon_start: float = 1.0
    epsilon_end: float = 0.1
    epsilon_decay_updates: int = 12_500  # paper: not given (12,500 updates = 50,000 steps at train_freq 4)
    torso_features: int = 1568
    n_step: int = 1  # n-step returns (the replay buffer forms them); paper: 1

    @classmethod
    def paper(cls) -> "DdqnConfig":
        return cls(max_grad_norm=None)

    def validate(self) -> None:
        validate_common(self)
        for name in ("target_update_period", "epsilon_decay_updates"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name}={getattr(self, name)!r}; it must be a positive integer")
        for name in ("epsilon_start", "epsilon_end"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name}={getattr(self, name)!r}; it must lie in [0, 1]")


class DdqnState(NamedTuple):
    params: OnlineAndTarget  # OnlineAndTarget[QNetwork params]
    opt_states: optax.OptState  # the Q network's Adam
    step: jax.Array  # () int32, updates done
    key: jax.Array


# -- the losses ---------------------------------------------------------------------------------------


def double_q_target(reward: jax.Array, terminated: jax.Array, q_next_online: jax.Array, q_next_target: jax.Array,
                    gamma: float) -> jax.Array:
    """y_i = r_i + gamma (1 - terminal_i) Q'(s_{i+1}, argmax_a Q(s_{i+1}, a)); Q values (B, K)."""
    chex.assert_rank([reward, terminated, q_next_online, q_next_target], [1, 1, 2, 2])
    return td.bootstrapped_target(reward, terminated, td.taken(q_next_target, jnp.argmax(q_next_online, axis=-1)), gamma)


q_learning_loss = td.q_learning_loss  # J = mean_i (y_i - Q(s_i, a_i))^2


def linear_epsilon(step: jax.Array, start: float, end: float, decay_steps: int) -> jax.Array:
    """epsilon from ``start`` to ``end`` linearly over ``decay_steps``, then ``end``."""
    return start + (end - start) * jnp.clip(step / decay_steps, 0.0, 1.0)


def epsilon_greedy(key: jax.Array, q: jax.Array, epsilon: jax.Array) -> jax.Array:
    """argmax of ``q`` (K,), or a uniform action with probability ``epsilon``."""
    k_explore, k_action = jax.random.split(key)
    uniform = jax.random.randint(k_action, (), 0, q.shape[-1])
    return jnp.where(jax.random.uniform(k_explore) < epsilon, uniform, jnp.argmax(q, axis=-1))


# -- the agent ----------------------------------------------------------------------------------------


def make_ddqn(env_spec: EnvSpec, config: DdqnConfig = DdqnConfig()) -> Agent:
    config.validate()
    table = TurnTable(env_spec)
    network = QNetwork(len(table), config.torso_features)
    optimizer = make_optimizer(config.learning_rate, config.max_grad_norm)

    def init(key: jax.Array) -> DdqnState:
        k_params, k_state = jax.random.split(key)
        online = network.init(k_params, dummy_obs(env_spec.obs_shape))
        return DdqnState(OnlineAndTarget(online, jax.tree.map(jnp.copy, online)), optimizer.init(online),
                         jnp.zeros((), jnp.int32), k_state)

    def loss_fn(online, target, batch: Batch, key: jax.Array):
        q = network.apply(online, batch.obs)
        # One pass of each network over s_{i+1}: the online one to choose, the target one to evaluate.
        q_next_online = jax.lax.stop_gradient(network.apply(online, batch.next_obs))
        q_next_target = network.apply(target, batch.next_obs)
        y = double_q_target(batch.reward, batch.terminated, q_next_online, q_next_target, bootstrap_discount(batch, config.gamma))
        loss = q_learning_loss(q, batch.action_discrete, y)
        return loss, {"critic_loss": loss, "q_mean": jnp.mean(td.taken(q, batch.action_discrete)), "td_target_mean": jnp.mean(y)}

    learn = make_update_step(
        loss_fn, optimizer,
        lambda online, target, step, ok: optax.periodic_update(online, target, step, config.target_update_period),  # hard copy every N
        critic_grads=lambda grads: grads,
    )

    def update_step(state: DdqnState, batch: Batch) -> tuple[DdqnState, dict]:
        state, metrics = learn(state, batch)
        metrics["epsilon"] = linear_epsilon(state.step, config.epsilon_start, config.epsilon_end, config.epsilon_decay_updates)
        return state, metrics

    def act(state: DdqnState, obs: jax.Array, noise_state, key: jax.Array, explore) -> tuple[Action, object]:
        q = network.apply(state.params.online, obs[None])[0]
        epsilon = linear_epsilon(state.step, config.epsilon_start, config.epsilon_end, config.epsilon_decay_updates)
        index = jnp.where(explore, epsilon_greedy(key, q, epsilon), jnp.argmax(q))
        return Action(index.astype(jnp.int32), jnp.zeros((0,), jnp.float32)), noise_state

    return make_agent("ddqn", config, network, init, lambda key: (),
                      act, update_step, ActionSpec(len(table), 0), table.to_env_action)

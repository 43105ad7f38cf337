"""P-DQN (Xiong et al. 2018, "Parametrized Deep Q-Networks Learning") and MP-DQN (Bester, James and
Konidaris 2019, "Multi-Pass Q-Networks for Deep Reinforcement Learning with Parameterised Action Spaces"),
for parameterised actions: discrete action k takes its own block x_k of continuous parameters.

Two networks: a parameter network x(s; theta_x) = (x_1(s), ..., x_K(s)), all K blocks at once, and a
Q network Q(s, k, x; theta_Q) over the state and all the parameters, one output per discrete action.

- acting      k = argmax_k Q(s, k, x(s)), executed with x_k(s); while exploring, with probability epsilon
              (linear from 1 to 0.01) a uniform k and uniform parameters, else x(s) + N (OU noise)
- Q target    y_i = r_i + gamma (1 - terminal_i) max_k Q'(s_{i+1}, k, x'(s_{i+1}))  (both targets)
- Q loss      J_Q = 1/N sum_i (y_i - Q(s_i, k_i, x_i))^2, at the stored k_i and parameters x_i
- x loss      J_x = -1/N sum_i sum_k Q(s_i, k, x(s_i)), Q held fixed (P-DQN's eq. for theta_x), its
              gradient at x passed through inverting gradients (Hausknecht and Stone 2016):
              dQ/dx <- dQ/dx (1 - x) / 2 where it would increase x, dQ/dx (x + 1) / 2 where it would
              decrease it, for parameters in [-1, 1]: a bound is approached ever more slowly
- targets     theta_Q' <- tau_Q theta_Q + (1 - tau_Q) theta_Q' (0.1), theta_x' likewise with tau_x (0.001)

MP-DQN's multi-pass (``multipass=True``): P-DQN's Q(s, k, x) reads every block, so the value of action k
moves when the parameters of the other actions move, which the gradient of J_x then follows. MP-DQN runs
K passes of the Q network, pass k seeing only block k (the others zeroed), and takes Q_k from pass k:
Q_k(s, x) = Q(s, x * e_k)[k]. Where the environment has no blocks (``EnvSpec.parameter_blocks`` None,
ViZDoom's turn shared by every discrete action) every action reads all n parameters and the two agents
are the same.

Settings: those of the MP-DQN authors' Platform runs (gamma 0.9, Adam 1e-3 for Q and 1e-4 for x, tau
0.1 and 0.001, gradient clipping 10, epsilon 1 -> 0.01, the parameters' initial values as the parameter
network's output bias); the differences are in the README's Faithfulness section.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import flax.linen as nn
import jax
import jax.numpy as jnp

from dacan_jax.agents import td
from dacan_jax.agents.base import (
    Action,
    ActionSpec,
    Agent,
    OnlineAndTarget,
    block_masks,
    bootstrap_discount,
    inverting_gradients,
    linear_schedule,
    make_agent,
    make_optimizer,
    make_update_step,
    multipass_q,
    polyak,
    validate_common,
)
from dacan_jax.networks import BaseNetwork, Critic, dummy_obs
from dacan_jax.noise import NoiseConfig, make_noise
from dacan_jax.types import Batch, EnvSpec


@dataclasses.dataclass(frozen=True)
class PdqnConfig:
    """P-DQN's hyperparameters, the MP-DQN authors' Platform values by default."""

    multipass: bool = False  # True: MP-DQN
    gamma: float = 0.9
    learning_rate: float = 1e-3  # the Q network's Adam
    parameter_learning_rate: float = 1e-4  # the parameter network's Adam
    tau: float = 0.1  # the Q target's Polyak step
    parameter_tau: float = 0.001  # the parameter target's Polyak step
    max_grad_norm: float | None = 10.0
    epsilon_start: float = 1.0
    epsilon_end: float = 0.01
    epsilon_decay_updates: int = 5_000  # MP-DQN: 1,000 episodes (~5,000 steps on Platform)
    torso_features: int = 128  # the Q network's state layer (MLP width on state vectors)
    actor_to_critic: int = 128  # the Q network's layer over [state features, parameters]
    parameter_features: int = 128  # the parameter network's hidden layer
    # The parameters the network starts from, in [-1, 1], one per continuous entry (its output bias);
    # () starts them at 0. MP-DQN's Platform runs start run, hop and leap at 3, 10 and 400.
    initial_parameters: tuple[float, ...] = ()
    noise: NoiseConfig = NoiseConfig(kind="ou", scale=0.1)  # on x(s) while exploring greedily
    n_step: int = 1

    @classmethod
    def paper(cls) -> "PdqnConfig":
        return cls()

    def validate(self) -> None:
        validate_common(self)
        if not 0.0 < self.parameter_tau <= 1.0:
            raise ValueError(f"parameter_tau={self.parameter_tau!r}; it must lie in (0, 1]")
        if self.parameter_features < 1:
            raise ValueError(f"parameter_features={self.parameter_features!r}; it must be an integer >= 1")
        if self.epsilon_decay_updates < 1:
            raise ValueError(f"epsilon_decay_updates={self.epsilon_decay_updates!r}; it must be a positive integer")
        for name in ("epsilon_start", "epsilon_end"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name}={getattr(self, name)!r}; it must lie in [0, 1]")
        for value in self.initial_parameters:
            if not -1.0 <= value <= 1.0:
                raise ValueError(f"initial_parameters has {value!r}; each must lie in [-1, 1]")
        self.noise.validate()


@dataclasses.dataclass(frozen=True)
class MpdqnConfig(PdqnConfig):
    """MP-DQN: P-DQN with the multi-pass Q network."""

    multipass: bool = True

    @classmethod
    def paper(cls) -> "MpdqnConfig":
        return cls()


class PdqnParams(NamedTuple):
    q: dict  # the Q network
    parameters: dict  # the parameter network


class PdqnState(NamedTuple):
    params: OnlineAndTarget  # OnlineAndTarget[PdqnParams]
    opt_states: PdqnParams  # one Adam state per network
    step: jax.Array  # () int32, updates done
    key: jax.Array


class ParameterNetwork(nn.Module):
    """x(s): the torso, then a linear layer to all n parameters, started near ``initial`` (small
    weights, the initial values as the bias)."""

    num_parameters: int
    features: int
    initial: tuple[float, ...]

    @nn.compact
    def __call__(self, obs: jax.Array) -> jax.Array:
        h = BaseNetwork(self.features)(obs)
        weight = self.param("weight", nn.initializers.normal(1e-2), (self.num_parameters, h.shape[-1]))
        initial = jnp.asarray(self.initial or (0.0,) * self.num_parameters, jnp.float32)
        bias = self.param("bias", lambda key: initial)
        return h @ weight.T + bias


# -- the pieces of the equations ----------------------------------------------------------------------


def max_q_target(reward: jax.Array, terminated: jax.Array, q_next_target: jax.Array, discount) -> jax.Array:
    """y_i = r_i + gamma (1 - terminal_i) max_k Q'(s_{i+1}, k, x'(s_{i+1})); ``q_next_target`` (B, K)."""
    return td.bootstrapped_target(reward, terminated, jnp.max(q_next_target, axis=-1), discount)


# -- the agent ----------------------------------------------------------------------------------------


def make_pdqn(env_spec: EnvSpec, config: PdqnConfig = PdqnConfig()) -> Agent:
    config.validate()
    k, n = env_spec.num_discrete, env_spec.num_continuous
    if n < 1:
        raise ValueError(f"P-DQN needs at least one continuous parameter; env_spec has num_continuous={n}")
    if config.initial_parameters and len(config.initial_parameters) != n:
        raise ValueError(f"initial_parameters has {len(config.initial_parameters)} values for {n} continuous parameters")
    q_network = Critic(k, n, config.torso_features, config.actor_to_critic)
    parameter_network = ParameterNetwork(n, config.parameter_features, tuple(config.initial_parameters))
    multipass = config.multipass and env_spec.parameter_blocks is not None
    masks = block_masks(env_spec.parameter_blocks, k, n) if multipass else None
    q_opt = make_optimizer(config.learning_rate, config.max_grad_norm)
    x_opt = make_optimizer(config.parameter_learning_rate, config.max_grad_norm)
    noise = make_noise(config.noise)

    def one_pass(q_params, projected: jax.Array, parameters: jax.Array) -> jax.Array:
        return q_network.apply(q_params, projected, parameters, method=Critic.q_from_projection)

    q_from_projection = multipass_q(one_pass, masks) if multipass else one_pass

    def q_values(q_params, obs: jax.Array, parameters: jax.Array) -> jax.Array:
        """(B, K): Q(s, k, x) for every k, P-DQN's one pass or MP-DQN's K passes (pass k sees block k)."""
        features = q_network.apply(q_params, obs, method=Critic.features)
        projected = q_network.apply(q_params, features, method=Critic.project)  # the state's half, once
        return q_from_projection(q_params, projected, parameters)

    def init(key: jax.Array) -> PdqnState:
        k_q, k_x, k_state = jax.random.split(key, 3)
        obs = dummy_obs(env_spec.obs_shape)
        online = PdqnParams(q_network.init(k_q, obs, jnp.zeros((1, n), jnp.float32)), parameter_network.init(k_x, obs))
        return PdqnState(OnlineAndTarget(online, jax.tree.map(jnp.copy, online)),
                         PdqnParams(q_opt.init(online.q), x_opt.init(online.parameters)),
                         jnp.zeros((), jnp.int32), k_state)

    def loss_fn(online: PdqnParams, target: PdqnParams, batch: Batch, key: jax.Array):
        del key
        q = q_values(online.q, batch.obs, batch.action_continuous)
        next_parameters = parameter_network.apply(target.parameters, batch.next_obs)
        y = max_q_target(batch.reward, batch.terminated, q_values(target.q, batch.next_obs, next_parameters),
                         bootstrap_discount(batch, config.gamma))
        q_loss = td.q_learning_loss(q, batch.action_discrete, y)
        # J_x: Q's parameters held fixed, so only the parameter network moves, through inverting gradients.
        parameters = inverting_gradients(parameter_network.apply(online.parameters, batch.obs))
        x_loss = -jnp.mean(jnp.sum(q_values(jax.lax.stop_gradient(online.q), batch.obs, parameters), axis=-1))
        metrics = {"critic_loss": q_loss, "actor_loss": x_loss, "q_mean": jnp.mean(td.taken(q, batch.action_discrete)),
                   "td_target_mean": jnp.mean(y), "parameter_mean": jnp.mean(parameters)}
        return q_loss + x_loss, metrics

    def move_targets(online, target, step, ok):
        return PdqnParams(polyak(online.q, target.q, config.tau, ok),
                          polyak(online.parameters, target.parameters, config.parameter_tau, ok))

    learn = make_update_step(loss_fn, PdqnParams(q_opt, x_opt), move_targets, critic_grads=lambda grads: grads.q)

    def epsilon(step):
        return linear_schedule(step, config.epsilon_start, config.epsilon_end, config.epsilon_decay_updates)

    def update_step(state: PdqnState, batch: Batch) -> tuple[PdqnState, dict]:
        state, metrics = learn(state, batch)
        metrics["epsilon"] = epsilon(state.step)
        return state, metrics

    def init_noise(key: jax.Array):
        return noise.init(key, n)

    def act(state: PdqnState, obs: jax.Array, noise_state, key: jax.Array, explore) -> tuple[Action, object]:
        online = state.params.online
        obs = obs[None]
        parameters = jnp.clip(parameter_network.apply(online.parameters, obs), -1.0, 1.0)
        q = q_values(online.q, obs, parameters)[0]
        k_explore, k_action, k_uniform, k_noise = jax.random.split(key, 4)
        # With probability epsilon a uniform action and uniform parameters, else argmax_k and x(s) + N.
        random = jnp.logical_and(explore, jax.random.uniform(k_explore) < epsilon(state.step))
        discrete = jnp.where(random, jax.random.randint(k_action, (), 0, k), jnp.argmax(q))
        perturbation, noise_state = noise.sample(noise_state, k_noise)
        uniform = jax.random.uniform(k_uniform, (n,), minval=-1.0, maxval=1.0)
        explored = jnp.where(random, uniform, jnp.clip(parameters[0] + perturbation, -1.0, 1.0))
        continuous = jnp.where(explore, explored, parameters[0])
        return Action(discrete.astype(jnp.int32), continuous), noise_state

    def q_taken(state: PdqnState, batch: Batch) -> jax.Array:
        """(B,) Q(s_i, k_i, x_i) at the stored actions, for diagnostics."""
        return td.taken(q_values(state.params.online.q, batch.obs, batch.action_continuous), batch.action_discrete)

    networks = {"q": q_network, "parameters": parameter_network, "q_values": q_values}
    name = "mpdqn" if config.multipass else "pdqn"
    return make_agent(name, config, networks, init, init_noise, act, update_step, ActionSpec(k, n), q_taken=q_taken)


make_mpdqn = make_pdqn  # MpdqnConfig sets multipass

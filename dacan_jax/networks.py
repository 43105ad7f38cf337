"""Flax modules of the paper's networks (section 5, "Network architecture", and section 10).

- ``BaseNetwork``: conv 32 8x8/4, conv 64 4x4/2, conv 32 3x3/1, dense 1568, all ReLU, Xavier init.
  The dense layers (``Dense``) store their weights (features, inputs), PyTorch's layout, for speed.
- ``Critic``: base network, then the "actor to critic" layer (1568, ReLU) over the base features
  concatenated with the n continuous actions, then one linear Q output per discrete action:
  ``Q(s, a_c^1..n)[a_d]``. The layer's state half is exposed (``project``) so that the losses that
  score several action sets in one state compute it once.
- ``DiscreteActor``: logits over the k discrete actions; the policy is their softmax.
- ``ContinuousActor``: one tanh output in [-1, 1] (``squash=False``: the linear output, for inverting
  gradients, which keep it near [-1, 1] instead); n of them are stacked and vmapped.

``HybridNetworks(critic_trunk=W)`` replaces the actor-to-critic layer by DrQ-v2's critic
(Yarats et al. 2021): the features go through a trunk Linear(W) -> LayerNorm -> tanh before the
continuous actions join, then two hidden ReLU layers of ``actor_to_critic`` units. With
``critic_heads=2`` the critic has two such heads on one base network (clipped double Q, TD3); the
head functions then return a leading head axis.

With ``shared_torso`` the actors are heads on the critic's base features, with a stop-gradient so
only the critic's TD loss shapes the features (as in SAC-AE / DrQ, Yarats et al.). Without it each
actor has a base network of its own. :class:`HybridNetworks` hides that choice from the losses.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import flax.linen as nn
import jax
import jax.numpy as jnp

xavier = nn.initializers.xavier_uniform()


def linear(x: jax.Array, weight: jax.Array) -> jax.Array:
    """x W^T for a weight stored (outputs, inputs). One row (an act) as W x, the matrix-vector product
    XLA's CPU emitter wants: written as x W^T it first copies W transposed."""
    if x.ndim == 2 and x.shape[0] == 1:
        return (weight @ x[0])[None]
    return x @ weight.T


class Dense(nn.Module):
    """A dense layer y = x W^T + b with W stored (features, inputs), as PyTorch's ``nn.Linear`` stores it.

    The numbers are flax's ``nn.Dense`` with kernel W^T, initialised alike (Xavier-uniform over
    (inputs, features), then transposed). Stored this way for speed alone: at batch 32, XLA's CPU
    matmul reads a weight whose contracted axis is contiguous faster (docs/performance.md)."""

    features: int

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        weight = self.param("weight", lambda key: xavier(key, (x.shape[-1], self.features)).T)
        bias = self.param("bias", nn.initializers.zeros_init(), (self.features,))
        return linear(x, weight) + bias


def is_vector(obs_shape: tuple[int, ...]) -> bool:
    """Whether observations of this (unbatched) shape are state vectors (an MLP torso), not frame stacks."""
    return len(obs_shape) == 1


def dummy_obs(obs_shape: tuple[int, ...]) -> jax.Array:
    """A batch of one zero observation, of the dtype the torso takes (uint8 frames, float32 vectors)."""
    return jnp.zeros((1, *obs_shape), jnp.float32 if is_vector(obs_shape) else jnp.uint8)


class BaseNetwork(nn.Module):
    """The torso, chosen here from the observation's rank and nowhere else (no agent learns which it got):

    - frames (B, H, W, S) uint8: the paper's base layers 1-4 (section 10), conv 32 8x8/4, conv 64 4x4/2,
      conv 32 3x3/1, dense ``features``, all ReLU;
    - state vectors (B, d) float32 (Platform, any gymnasium Box observation): ``vector_layers`` dense
      ReLU layers of ``features`` units (an MLP)."""

    features: int = 1568
    vector_layers: int = 1

    @nn.compact
    def __call__(self, obs: jax.Array) -> jax.Array:
        if obs.ndim == 2:
            x = obs.astype(jnp.float32)
            for _ in range(self.vector_layers):
                x = nn.relu(Dense(self.features)(x))
            return x
        x = obs.astype(jnp.float32) / 255.0  # sigma: pixels in [0, 1]
        x = nn.relu(nn.Conv(32, (8, 8), (4, 4), padding="VALID", kernel_init=xavier)(x))
        x = nn.relu(nn.Conv(64, (4, 4), (2, 2), padding="VALID", kernel_init=xavier)(x))
        x = nn.relu(nn.Conv(32, (3, 3), (1, 1), padding="VALID", kernel_init=xavier)(x))
        x = x.reshape(x.shape[:-3] + (-1,))
        return nn.relu(Dense(self.features)(x))


class ActorToCritic(nn.Module):
    """The paper's "actor to critic" layer, relu([features, actions] W^T + b), with W kept as its two
    column blocks W_f (features) and W_a (actions): relu(features W_f^T + b + actions W_a^T), the same
    numbers as one dense layer over the concatenation. The weights are stored (width, inputs), as
    :class:`Dense` stores them. The state's half ``project`` (1568 x 1568 of the layer's work) is
    computed once per state and reused for every set of actions the losses score there."""

    width: int
    num_features: int
    num_actions: int
    # Several critics' layers side by side (``Critic.heads``): ``copies`` blocks of ``width`` units
    # (rows of the weights), each initialised as a layer of its own; one matmul computes them all.
    copies: int = 1

    def setup(self):
        # Each block initialised as its columns of one Xavier-uniform (width, features + actions) weight,
        # drawn as flax's nn.Dense draws its (features + actions, width) kernel.
        full = (self.num_features + self.num_actions, self.width)

        def init(key):
            keys = [key] if self.copies == 1 else jax.random.split(key, self.copies)
            return jnp.concatenate([xavier(k, full).T for k in keys], axis=0)

        self.weight_features = self.param("weight_features", lambda key: init(key)[:, : self.num_features])
        self.weight_actions = self.param("weight_actions", lambda key: init(key)[:, self.num_features :])
        self.bias = self.param("bias", nn.initializers.zeros_init(), (self.copies * self.width,))

    def project(self, features: jax.Array) -> jax.Array:
        return linear(features, self.weight_features) + self.bias

    def __call__(self, projected: jax.Array, actions: jax.Array) -> jax.Array:
        return nn.relu(projected + linear(actions, self.weight_actions))


class Critic(nn.Module):
    """The paper's critic: the base network, the actor-to-critic layer over [features, a_c], one Q per
    discrete action: (B, k). ``heads = H > 1`` (Hybrid SAC's twins): H such heads on one base network,
    (H, B, k), their actor-to-critic layers stored side by side as one layer of H blocks of rows (one
    matmul computes them all; vmapped heads were slower) and their Q layers stacked."""

    num_discrete: int
    num_actions: int  # the continuous actions it scores
    torso_features: int = 1568
    actor_to_critic: int = 1568
    heads: int = 1

    def setup(self):
        self.torso = BaseNetwork(self.torso_features)
        self.actor_to_critic_layer = ActorToCritic(self.actor_to_critic, self.torso_features, self.num_actions, copies=self.heads)
        if self.heads == 1:
            self.q_layer = Dense(self.num_discrete)
        else:
            self.q_kernel = self.param("q_kernel", lambda key: jnp.stack(
                [xavier(k, (self.actor_to_critic, self.num_discrete)) for k in jax.random.split(key, self.heads)]))
            self.q_bias = self.param("q_bias", nn.initializers.zeros_init(), (self.heads, self.num_discrete))

    def features(self, obs: jax.Array) -> jax.Array:
        return self.torso(obs)

    def project(self, features: jax.Array) -> jax.Array:
        return self.actor_to_critic_layer.project(features)

    def q_from_projection(self, projected: jax.Array, continuous_actions: jax.Array) -> jax.Array:
        hidden = self.actor_to_critic_layer(projected, continuous_actions)
        if self.heads == 1:
            return self.q_layer(hidden)  # one Q per discrete action
        hidden = hidden.reshape(*hidden.shape[:-1], self.heads, self.actor_to_critic)  # head j's units in block j
        return jnp.einsum("...jh,jhk->j...k", hidden, self.q_kernel) + self.q_bias[:, None, :]

    def q_from_features(self, features: jax.Array, continuous_actions: jax.Array) -> jax.Array:
        return self.q_from_projection(self.project(features), continuous_actions)

    def __call__(self, obs: jax.Array, continuous_actions: jax.Array) -> jax.Array:
        return self.q_from_features(self.features(obs), continuous_actions)


class CriticHead(nn.Module):
    """What follows the base network in a critic, as two steps that losses can share:
    ``project(features)`` (the state's half) and ``q(projected, actions)`` (one Q per discrete action).

    ``trunk = 0``: the paper's actor-to-critic layer (:class:`ActorToCritic`) and a linear Q layer.
    ``trunk = W``: DrQ-v2's critic, tanh(LayerNorm(features W_t^T)) of width W, concatenated with
    the actions, two ReLU layers of ``width`` and the linear Q layer. The trunk gives the continuous
    actions n of W + n inputs where the paper's layer gives them n of 1568 + n."""

    num_discrete: int
    num_actions: int
    num_features: int
    width: int
    trunk: int = 0

    def setup(self):
        if self.trunk:
            self.trunk_layer = Dense(self.trunk)
            self.trunk_norm = nn.LayerNorm()
            self.hidden = [Dense(self.width), Dense(self.width)]
        else:
            self.actor_to_critic_layer = ActorToCritic(self.width, self.num_features, self.num_actions)
        self.q_layer = Dense(self.num_discrete)

    def project(self, features: jax.Array) -> jax.Array:
        if self.trunk:
            return jnp.tanh(self.trunk_norm(self.trunk_layer(features)))
        return self.actor_to_critic_layer.project(features)

    def q(self, projected: jax.Array, actions: jax.Array) -> jax.Array:
        if self.trunk:
            x = jnp.concatenate([projected, actions.astype(projected.dtype)], axis=-1)
            for layer in self.hidden:
                x = nn.relu(layer(x))
        else:
            x = self.actor_to_critic_layer(projected, actions)
        return self.q_layer(x)

    def __call__(self, features: jax.Array, actions: jax.Array) -> jax.Array:
        return self.q(self.project(features), actions)


class DiscreteActor(nn.Module):
    num_discrete: int
    with_torso: bool
    torso_features: int = 1568

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        if self.with_torso:
            x = BaseNetwork(self.torso_features)(x)
        return Dense(self.num_discrete)(x)  # logits; pi = softmax(logits)


class ContinuousActor(nn.Module):
    with_torso: bool
    torso_features: int = 1568
    squash: bool = True  # tanh; False: the linear output

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        if self.with_torso:
            x = BaseNetwork(self.torso_features)(x)
        output = Dense(1)(x)[..., 0]
        return jnp.tanh(output) if self.squash else output


class HybridParams(NamedTuple):
    critic: dict
    discrete_actor: dict
    continuous_actors: dict  # every leaf has a leading axis of size n


@dataclasses.dataclass(frozen=True)
class HybridNetworks:
    """The critic, the discrete actor and n stacked continuous actors, as pure functions of params."""

    num_discrete: int
    num_continuous: int
    shared_torso: bool = True
    torso_features: int = 1568
    actor_to_critic: int = 1568
    critic_trunk: int = 0  # 0: the paper's actor-to-critic layer; W: DrQ-v2's trunk of width W
    critic_heads: int = 1  # 2: clipped double Q
    squash_continuous: bool = True  # False: linear continuous actors (unbounded; the agent bounds them)

    @property
    def head_axis(self) -> bool:
        """Whether the critic is a base network and stacked heads, whose Q values carry a leading head
        axis (H, B, k); else it is the paper's :class:`Critic` (one flax module) and they are (B, k)."""
        return self.critic_trunk > 0 or self.critic_heads > 1

    @property
    def critic(self) -> Critic:
        return Critic(self.num_discrete, self.num_continuous, self.torso_features, self.actor_to_critic)

    @property
    def torso(self) -> BaseNetwork:
        return BaseNetwork(self.torso_features)

    @property
    def critic_head(self) -> CriticHead:
        return CriticHead(self.num_discrete, self.num_continuous, self.torso_features, self.actor_to_critic,
                          self.critic_trunk)

    def init_critic(self, key: jax.Array, obs: jax.Array, actions: jax.Array):
        if not self.head_axis:
            return self.critic.init(key, obs, actions)
        k_torso, k_heads = jax.random.split(key)
        torso = self.torso.init(k_torso, obs)
        features = self.torso.apply(torso, obs)
        heads = jax.vmap(self.critic_head.init, in_axes=(0, None, None))(
            jax.random.split(k_heads, self.critic_heads), features, actions)
        return {"torso": torso, "heads": heads}

    @property
    def discrete_actor(self) -> DiscreteActor:
        return DiscreteActor(self.num_discrete, not self.shared_torso, self.torso_features)

    @property
    def continuous_actor(self) -> ContinuousActor:
        return ContinuousActor(not self.shared_torso, self.torso_features, self.squash_continuous)

    def init(self, key: jax.Array, obs_shape: tuple[int, ...]) -> HybridParams:
        k_critic, k_discrete, k_continuous = jax.random.split(key, 3)
        obs = dummy_obs(obs_shape)
        actions = jnp.zeros((1, self.num_continuous), jnp.float32)
        critic = self.init_critic(k_critic, obs, actions)
        actor_input = self.features(critic, obs) if self.shared_torso else obs
        discrete = self.discrete_actor.init(k_discrete, actor_input)
        # One init per continuous actor, vmapped: every leaf gets a leading axis of size n.
        continuous = jax.vmap(self.continuous_actor.init, in_axes=(0, None))(
            jax.random.split(k_continuous, self.num_continuous), actor_input
        )
        return HybridParams(critic, discrete, continuous)

    def features(self, critic_params, obs: jax.Array) -> jax.Array:
        if self.head_axis:
            return self.torso.apply(critic_params["torso"], obs)
        return self.critic.apply(critic_params, obs, method=Critic.features)

    def q_values(self, critic_params, features: jax.Array, continuous_actions: jax.Array) -> jax.Array:
        """(B, k) Q values from the critic's base features and (B, n) continuous actions ((H, B, k) with
        :attr:`head_axis`)."""
        return self.q_from_projection(critic_params, self.project(critic_params, features), continuous_actions)

    def project(self, critic_params, features: jax.Array) -> jax.Array:
        """(B, width): the state's half of the critic head, shared by every ``q_from_projection``
        ((H, B, width) with :attr:`head_axis`)."""
        if self.head_axis:
            return jax.vmap(lambda p: self.critic_head.apply(p, features, method=CriticHead.project))(critic_params["heads"])
        return self.critic.apply(critic_params, features, method=Critic.project)

    def q_from_projection(self, critic_params, projected: jax.Array, continuous_actions: jax.Array) -> jax.Array:
        """(B, k) Q values from ``project(features)`` and (B, n) continuous actions ((H, B, k) with
        :attr:`head_axis`)."""
        if self.head_axis:
            return jax.vmap(lambda p, x: self.critic_head.apply(p, x, continuous_actions, method=CriticHead.q))(
                critic_params["heads"], projected)
        return self.critic.apply(critic_params, projected, continuous_actions, method=Critic.q_from_projection)

    def actor_input(self, features: jax.Array, obs: jax.Array) -> jax.Array:
        """What the actors read: the critic's features (no gradient) when shared, else the frames."""
        return jax.lax.stop_gradient(features) if self.shared_torso else obs

    def discrete_logits(self, discrete_params, actor_input: jax.Array) -> jax.Array:
        return self.discrete_actor.apply(discrete_params, actor_input)

    def continuous_actions(self, continuous_params, actor_input: jax.Array) -> jax.Array:
        """(B, n): actor j's output in column j (tanh, or linear without ``squash_continuous``)."""
        per_actor = jax.vmap(self.continuous_actor.apply, in_axes=(0, None))(continuous_params, actor_input)
        return jnp.moveaxis(per_actor, 0, -1)


class QNetwork(nn.Module):
    """DQN's network: the base network, then one linear Q value per discrete action."""

    num_actions: int
    torso_features: int = 1568

    @nn.compact
    def __call__(self, obs: jax.Array) -> jax.Array:
        return Dense(self.num_actions)(BaseNetwork(self.torso_features)(obs))


class ActorCriticParams(NamedTuple):
    critic: dict
    actors: dict  # every leaf has a leading axis of size m, one per actor


@dataclasses.dataclass(frozen=True)
class ActorCriticNetworks:
    """A critic Q(s, a) over m continuous actions (one scalar) and m stacked tanh actors: DDPG's
    networks for m = 1, MADDPG's for m actions. ``shared_torso`` as in :class:`HybridNetworks`."""

    num_actions: int
    shared_torso: bool = True
    torso_features: int = 1568
    actor_to_critic: int = 1568

    @property
    def critic(self) -> Critic:
        return Critic(1, self.num_actions, self.torso_features, self.actor_to_critic)

    @property
    def actor(self) -> ContinuousActor:
        return ContinuousActor(not self.shared_torso, self.torso_features)

    def init(self, key: jax.Array, obs_shape: tuple[int, ...]) -> ActorCriticParams:
        k_critic, k_actors = jax.random.split(key)
        obs = dummy_obs(obs_shape)
        critic = self.critic.init(k_critic, obs, jnp.zeros((1, self.num_actions), jnp.float32))
        actor_input = self.critic.apply(critic, obs, method=Critic.features) if self.shared_torso else obs
        actors = jax.vmap(self.actor.init, in_axes=(0, None))(jax.random.split(k_actors, self.num_actions), actor_input)
        return ActorCriticParams(critic, actors)

    def features(self, critic_params, obs: jax.Array) -> jax.Array:
        return self.critic.apply(critic_params, obs, method=Critic.features)

    def q_value(self, critic_params, features: jax.Array, actions: jax.Array) -> jax.Array:
        """(B,) Q(s, a) from the critic's features and (B, m) actions."""
        return self.critic.apply(critic_params, features, actions, method=Critic.q_from_features)[..., 0]

    def project(self, critic_params, features: jax.Array) -> jax.Array:
        return self.critic.apply(critic_params, features, method=Critic.project)

    def q_from_projection(self, critic_params, projected: jax.Array, actions: jax.Array) -> jax.Array:
        """(B,) Q(s, a) from ``project(features)`` and (B, m) actions."""
        return self.critic.apply(critic_params, projected, actions, method=Critic.q_from_projection)[..., 0]

    def actor_input(self, features: jax.Array, obs: jax.Array) -> jax.Array:
        return jax.lax.stop_gradient(features) if self.shared_torso else obs

    def actions(self, actor_params, actor_input: jax.Array) -> jax.Array:
        """(B, m): actor j's tanh output in column j."""
        per_actor = jax.vmap(self.actor.apply, in_axes=(0, None))(actor_params, actor_input)
        return jnp.moveaxis(per_actor, 0, -1)

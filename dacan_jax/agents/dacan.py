"""DACAN: a central critic, a softmax discrete actor and n tanh continuous actors (paper section 5).

The losses, one function each, in the paper's notation (batch of N transitions, index i):

- critic target  y_i = r_i + gamma * (1 - terminal_i) * max_{a_d} Q'(s_{i+1}, mu_c^1'(s_{i+1}), .., mu_c^n'(s_{i+1}), a_d)
                 (n-step: r_i the discounted sum of n rewards and gamma^n; two heads: min_j Q_j' inside the max)
- critic loss    J_Q = 1/N sum_i (y_i - Q(s_i, a_c^1, .., a_c^n, a_d))^2
- actor j        J_{mu_c^j} = -1/N sum_i max_{a_d} Q(s_i, mu_c^1'(s_i), .., mu_c^j(s_i), .., mu_c^n'(s_i), a_d)
                 (the paper's objective, maximised; the other actors' actions come from their targets)
- discrete actor J_{mu_d} = 1/N sum_i -log mu_d(a_i | s_i) * A(s_i, a_i),  A = Q - V,
                 V(s) = sum_a mu_d(a | s) Q(s, a_c, a)  (the policy-weighted mean; A is not differentiated)
                 or, with ``discrete_actor_loss="expected"``, 1/N sum_i -sum_k mu_d(k | s_i) A(s_i, k)
- targets        theta' <- tau * theta + (1 - tau) * theta'  for every network (Polyak, DDPG's tau)

With ``continuous_bound="inverting_gradients"`` the continuous actors are linear in place of tanh, their actions
are clipped to [-1, 1] wherever they are played or enter a target, and the actor objective's gradient at actor j's
unclipped output a passes through inverting gradients (Hausknecht and Stone 2016):
dJ/da <- dJ/da (1 - a) / 2 where descent would raise a, dJ/da (a + 1) / 2 where it would lower it. A bound is
approached ever more slowly and an action past it is pushed back, but an action at the bound is moved at full
speed by a gradient that points inside, where tanh's 1 - a^2 all but stops it.

With ``multipass=True`` on a parameterised action space (block k of a_c belongs to discrete action k), Q(s, a_c)[k]
is computed from block k alone, one pass per k (Bester, James and Konidaris 2019, eq. 6: Q_k(s, x_k 1_k)), and the
continuous actors' objective becomes J = -1/N sum_i sum_{a_d} Q(s_i, .., mu_c^j(s_i), .., a_d) (P-DQN's, Xiong et
al. 2018): with the max, block j would be trained only where its own action is the best one.

``update_step`` computes all of them from one batch and the same parameters, takes one gradient
of their sum (each network's gradient only reaches it: the others' outputs are stop-gradients),
steps three Adam optimizers and moves every target by tau.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import chex
import jax
import jax.numpy as jnp
import optax

from dacan_jax.agents import td
from dacan_jax.agents.base import (
    Action,
    ActionSpec,
    Agent,
    OnlineAndTarget,
    augment_batch,
    block_masks,
    bootstrap_discount,
    entropy,
    explore_continuous,
    inverting_gradients,
    linear_schedule,
    make_agent,
    make_optimizer,
    make_update_step,
    multipass_q,
    polyak,
    validate_augmentation,
    validate_common,
)
from dacan_jax.networks import HybridNetworks, HybridParams
from dacan_jax.noise import NoiseConfig, make_noise
from dacan_jax.types import Batch, EnvSpec

DISCRETE_ACTOR_LOSSES = ("sampled", "expected")
CONTINUOUS_BOUNDS = ("tanh", "inverting_gradients")


@dataclasses.dataclass(frozen=True)
class DacanConfig:
    """DACAN's hyperparameters. Defaults are the ones that learn; ``paper()`` is section 10."""

    gamma: float = 0.99
    tau: float = 0.005  # paper: 0.001
    critic_learning_rate: float = 2.5e-4  # paper: 1e-7 for every network
    actor_learning_rate: float = 2.5e-4
    max_grad_norm: float | None = 10.0  # paper: none
    entropy_coef: float = 0.01  # bonus on the discrete policy's entropy; paper: none
    # While exploring, a_d is uniform with this probability, else drawn from mu_d; paper: 0.
    # The critic's target maxes over every discrete action and the sampled -log pi * A loss
    # never raises an action that is never taken: epsilon keeps all of them in the data.
    discrete_epsilon: float = 0.1
    shared_torso: bool = True
    # "sampled": the paper's -log pi(a_i|s_i) A(s_i, a_i) at the stored action; "expected": the exact
    # expectation -sum_k pi_k(s_i) A(s_i, k) over every discrete action (the critic scores them all).
    discrete_actor_loss: str = "expected"  # paper: "sampled"
    torso_features: int = 1568
    actor_to_critic: int = 1024  # the critic's layer after the features (with critic_trunk: its hidden width); paper: 1568
    noise: NoiseConfig = NoiseConfig()
    n_step: int = 3  # n-step returns (the replay buffer forms them); paper: 1
    # 0: the paper's critic; W > 0: DrQ-v2's trunk Linear(W) -> LayerNorm -> tanh before a_c joins.
    critic_trunk: int = 50
    # 2: clipped double Q, two critic heads on one base network, the minimum in the target and for
    # the actors (TD3; DrQ-v2); paper: 1.
    critic_heads: int = 2
    # The continuous noise's scale falls linearly from 1x to noise_final_fraction x over this many
    # updates (0: constant, the paper's).
    noise_decay_updates: int = 0
    noise_final_fraction: float = 0.1
    # "shift": DrQ's random shift (pad 4, per sample) of s and s' inside update_step; paper: "none".
    augmentation: str = "none"
    # On a parameterised action space (a parameter block per discrete action, e.g. Platform): True makes
    # Q(s, a_c)[k] read only block k of a_c (MP-DQN's multi-pass, one pass per k) and the continuous
    # actors maximise sum_k Q_k, P-DQN's objective, in place of max_k Q_k. Ignored without blocks
    # (ViZDoom's Box(n)), as in P-DQN. Paper: False.
    multipass: bool = False
    # How the continuous actors keep a_c in [-1, 1]: "tanh", the paper's squashing, or "inverting_gradients",
    # linear actors clipped where they act and bounded by inverting gradients in their objective's gradient
    # (Hausknecht and Stone 2016, P-DQN's and MP-DQN's bound). Paper: "tanh".
    continuous_bound: str = "tanh"

    @classmethod
    def paper(cls) -> "DacanConfig":
        """Faithful to the paper's section 10 (learning rate 1e-7, tau 0.001, simplex noise)."""
        return cls.paper_critic(
            tau=0.001, critic_learning_rate=1e-7, actor_learning_rate=1e-7, max_grad_norm=None, discrete_epsilon=0.0
        )

    @classmethod
    def paper_critic(cls, **overrides) -> "DacanConfig":
        """The paper's critic, one-step targets and sampled discrete loss with the learning rate, tau,
        clipping and epsilon of the default (the trainer's default before the learning issue)."""
        paper_networks_and_losses = dict(critic_trunk=0, actor_to_critic=1568, critic_heads=1, n_step=1,
                                         discrete_actor_loss="sampled", entropy_coef=0.0)
        return cls(**{**paper_networks_and_losses, **overrides})

    def validate(self) -> None:
        validate_common(self)
        if self.discrete_actor_loss not in DISCRETE_ACTOR_LOSSES:
            raise ValueError(f"discrete_actor_loss={self.discrete_actor_loss!r}; valid: {', '.join(DISCRETE_ACTOR_LOSSES)}")
        if self.continuous_bound not in CONTINUOUS_BOUNDS:
            raise ValueError(f"continuous_bound={self.continuous_bound!r}; valid: {', '.join(CONTINUOUS_BOUNDS)}")
        if not 0.0 <= self.discrete_epsilon <= 1.0:
            raise ValueError(f"discrete_epsilon={self.discrete_epsilon!r}; it must lie in [0, 1]")
        if self.critic_trunk < 0:
            raise ValueError(f"critic_trunk={self.critic_trunk!r}; it must be 0 (the paper's critic) or a width >= 1")
        if self.critic_heads not in (1, 2):
            raise ValueError(f"critic_heads={self.critic_heads!r}; valid: 1, 2 (clipped double Q)")
        if self.noise_decay_updates < 0:
            raise ValueError(f"noise_decay_updates={self.noise_decay_updates!r}; it must be >= 0 (0: no decay)")
        if not 0.0 <= self.noise_final_fraction <= 1.0:
            raise ValueError(f"noise_final_fraction={self.noise_final_fraction!r}; it must lie in [0, 1]")
        validate_augmentation(self.augmentation)
        self.noise.validate()


class DacanOptStates(NamedTuple):
    critic: optax.OptState
    discrete_actor: optax.OptState
    continuous_actors: optax.OptState


class DacanState(NamedTuple):
    params: OnlineAndTarget  # OnlineAndTarget[HybridParams]
    opt_states: DacanOptStates
    step: jax.Array  # () int32, updates done
    key: jax.Array  # the learner's PRNG key, split once per update


# -- the losses (pure, per batch) -------------------------------------------------------------------


def critic_td_target(reward_t: jax.Array, terminated_t: jax.Array, q_next_target: jax.Array, gamma: float) -> jax.Array:
    """y_i = r_i + gamma (1 - terminal) max_{a_d} Q'(s_{i+1}, mu_c'(s_{i+1}), a_d). ``q_next_target``: (B, k)."""
    chex.assert_rank([reward_t, terminated_t, q_next_target], [1, 1, 2])
    return td.bootstrapped_target(reward_t, terminated_t, jnp.max(q_next_target, axis=-1), gamma)


# J_Q = mean_i (y_i - Q(s_i, a_c, a_d))^2, with Q (B, k) at the taken continuous actions: DDQN's loss too.
critic_loss = td.q_learning_loss


def mixed_continuous_actions(online: jax.Array, target: jax.Array) -> jax.Array:
    """(n, B, n): row j holds actor j's online action and every other actor's target action."""
    chex.assert_equal_shape([online, target])
    n = online.shape[-1]
    own = jnp.eye(n, dtype=bool)[:, None, :]  # (n, 1, n)
    return jnp.where(own, online[None], jax.lax.stop_gradient(target)[None])


def continuous_actor_loss(q_mixed: jax.Array) -> jax.Array:
    """sum_j J_{mu_c^j} = sum_j -mean_i max_{a_d} Q(s_i, .., mu_c^j(s_i), .., a_d); ``q_mixed``: (n, B, k)."""
    chex.assert_rank(q_mixed, 3)
    return -jnp.sum(jnp.mean(jnp.max(q_mixed, axis=-1), axis=-1))


def multipass_continuous_actor_loss(q_mixed: jax.Array) -> jax.Array:
    """sum_j -mean_i sum_{a_d} Q(s_i, .., mu_c^j(s_i), .., a_d), with ``multipass``; ``q_mixed``: (n, B, k)."""
    chex.assert_rank(q_mixed, 3)
    return -jnp.sum(jnp.mean(jnp.sum(q_mixed, axis=-1), axis=-1))


def discrete_advantage(q: jax.Array, probs: jax.Array) -> jax.Array:
    """A(s, a) = Q(s, a) - V(s), V(s) = sum_a pi(a|s) Q(s, a). (B, k) -> (B, k), no gradient."""
    chex.assert_equal_shape([q, probs])
    q, probs = jax.lax.stop_gradient(q), jax.lax.stop_gradient(probs)
    return q - jnp.sum(probs * q, axis=-1, keepdims=True)


def discrete_actor_loss(logits: jax.Array, action_discrete: jax.Array, advantage: jax.Array) -> jax.Array:
    """J_{mu_d} = mean_i -log mu_d(a_i | s_i) * A(s_i, a_i); ``logits`` and ``advantage``: (B, k)."""
    chex.assert_rank([logits, action_discrete, advantage], [2, 1, 2])
    log_probs = jax.nn.log_softmax(logits)
    log_prob_taken = jnp.take_along_axis(log_probs, action_discrete[:, None], axis=-1)[:, 0]
    adv_taken = jnp.take_along_axis(advantage, action_discrete[:, None], axis=-1)[:, 0]
    return jnp.mean(-log_prob_taken * jax.lax.stop_gradient(adv_taken))


def expected_discrete_actor_loss(logits: jax.Array, advantage: jax.Array) -> jax.Array:
    """J_{mu_d} = mean_i -sum_k mu_d(k | s_i) A(s_i, k): the expectation of the sampled loss's policy
    gradient over a_d ~ mu_d, computed exactly (a departure from the paper, ``discrete_actor_loss``)."""
    chex.assert_equal_shape([logits, advantage])
    return jnp.mean(-jnp.sum(jax.nn.softmax(logits) * jax.lax.stop_gradient(advantage), axis=-1))


# -- the agent --------------------------------------------------------------------------------------


def make_networks(env_spec: EnvSpec, config: DacanConfig) -> HybridNetworks:
    return HybridNetworks(
        env_spec.num_discrete, env_spec.num_continuous, config.shared_torso, config.torso_features, config.actor_to_critic,
        config.critic_trunk, config.critic_heads, squash_continuous=config.continuous_bound == "tanh",
    )


def with_head_axis(networks: HybridNetworks, q: jax.Array) -> jax.Array:
    """Q values with a leading head axis, (H, ..., k), whichever critic ``networks`` has."""
    return q if networks.head_axis else q[None]


def uses_multipass(config: DacanConfig, parameter_blocks) -> bool:
    """``multipass`` acts only on a parameterised action space (a parameter block per discrete action)."""
    return config.multipass and parameter_blocks is not None


def critic_q_function(networks: HybridNetworks, config: DacanConfig, parameter_blocks=None):
    """``q(critic_params, projected, a_c)``: the critic's Q from its projected state half, in one pass, or one
    pass per discrete action with ``multipass`` on a parameterised space."""
    if not uses_multipass(config, parameter_blocks):
        return networks.q_from_projection
    masks = block_masks(parameter_blocks, networks.num_discrete, networks.num_continuous)
    return multipass_q(networks.q_from_projection, masks)


def bounded_actions(config: DacanConfig, actions: jax.Array) -> jax.Array:
    """a_c in [-1, 1] as played and as targets read it: tanh's outputs as they are, linear ones clipped."""
    return actions if config.continuous_bound == "tanh" else jnp.clip(actions, -1.0, 1.0)


def trained_actions(config: DacanConfig, actions: jax.Array) -> jax.Array:
    """Actor j's own output in its objective: tanh's as it is, linear ones through inverting gradients."""
    return actions if config.continuous_bound == "tanh" else inverting_gradients(actions)


def make_loss_fn(networks: HybridNetworks, config: DacanConfig, parameter_blocks=None):
    """The sum of DACAN's losses as a function of the online params, and its metrics. ``parameter_blocks``
    (the env spec's) is what ``multipass`` needs."""
    q_from_projection = critic_q_function(networks, config, parameter_blocks)
    actor_objective = (multipass_continuous_actor_loss if uses_multipass(config, parameter_blocks)
                       else continuous_actor_loss)

    def continuous_actions(params, actor_input):
        return bounded_actions(config, networks.continuous_actions(params, actor_input))

    def loss_fn(online: HybridParams, target: HybridParams, batch: Batch):
        # Base features of s_i (online critic) and s_{i+1} (target critic).
        features = networks.features(online.critic, batch.obs)
        features_next = networks.features(target.critic, batch.next_obs)
        actor_input = networks.actor_input(features, batch.obs)
        actor_input_next = networks.actor_input(features_next, batch.next_obs)

        # Critic: y_i from the target networks (the minimum over the heads with critic_heads=2),
        # J_Q at the taken actions, summed over the heads.
        next_actions = continuous_actions(target.continuous_actors, actor_input_next)
        q_next = jnp.min(with_head_axis(networks, q_from_projection(
            target.critic, networks.project(target.critic, features_next), next_actions)), axis=0)
        td_target = jax.lax.stop_gradient(
            critic_td_target(batch.reward, batch.terminated, q_next, bootstrap_discount(batch, config.gamma)))
        # The critic head's state half, shared by Q at the taken actions and at the actors' ones.
        projected = networks.project(online.critic, features)
        q_heads = with_head_axis(networks, q_from_projection(online.critic, projected, batch.action_continuous))
        if batch.weight is None:
            loss_critic = jnp.sum(jax.vmap(critic_loss, in_axes=(0, None, None))(q_heads, batch.action_discrete, td_target))
        else:  # prioritized replay: each squared TD error weighed by its importance-sampling weight
            td_errors = td_target[None] - td.taken(q_heads, batch.action_discrete)  # (H, B)
            loss_critic = jnp.sum(jnp.mean(batch.weight[None] * jnp.square(td_errors), axis=-1))
        q = jnp.min(q_heads, axis=0)  # (B, k)

        # Continuous actors: actor j with its online output, the others from their targets; the
        # critic is held fixed (stop-gradient on its params and features).
        online_actions = trained_actions(config, networks.continuous_actions(online.continuous_actors, actor_input))
        target_actions = continuous_actions(target.continuous_actors, actor_input)
        mixed = mixed_continuous_actions(online_actions, target_actions)
        frozen_critic, frozen_projected = jax.lax.stop_gradient((online.critic, projected))
        q_mixed = jax.vmap(lambda actions: jnp.min(with_head_axis(
            networks, q_from_projection(frozen_critic, frozen_projected, actions)), axis=0))(mixed)
        loss_continuous = actor_objective(q_mixed)

        # Discrete actor: -log pi(a_i|s_i) A(s_i, a_i), A from the critic at the taken continuous actions.
        logits = networks.discrete_logits(online.discrete_actor, actor_input)
        probs = jax.nn.softmax(logits)
        advantage = discrete_advantage(q, probs)
        policy_entropy = entropy(logits)
        if config.discrete_actor_loss == "expected":
            loss_discrete = expected_discrete_actor_loss(logits, advantage)
        else:
            loss_discrete = discrete_actor_loss(logits, batch.action_discrete, advantage)
        loss_discrete = loss_discrete - config.entropy_coef * jnp.mean(policy_entropy)

        total = loss_critic + loss_continuous + loss_discrete
        q_taken = jnp.take_along_axis(q, batch.action_discrete[:, None], axis=-1)[:, 0]
        adv_taken = jnp.take_along_axis(advantage, batch.action_discrete[:, None], axis=-1)[:, 0]
        metrics = {
            "critic_loss": loss_critic,
            "continuous_actor_loss": loss_continuous / networks.num_continuous,
            "discrete_actor_loss": loss_discrete,
            "q_mean": jnp.mean(q_taken),
            "td_target_mean": jnp.mean(td_target),
            "advantage_mean": jnp.mean(adv_taken),
            "entropy": jnp.mean(policy_entropy),
        }
        if batch.weight is not None:  # (B,) |delta_i| averaged over the heads: the transitions' new priorities
            metrics["td_error"] = jax.lax.stop_gradient(jnp.mean(jnp.abs(td_errors), axis=0))
        return total, metrics

    return loss_fn


def make_dacan(env_spec: EnvSpec, config: DacanConfig = DacanConfig()) -> Agent:
    config.validate()
    if env_spec.num_continuous < 1:
        raise ValueError(f"DACAN needs at least one continuous action; env_spec has num_continuous={env_spec.num_continuous}")
    networks = make_networks(env_spec, config)
    critic_opt = make_optimizer(config.critic_learning_rate, config.max_grad_norm)
    discrete_opt = make_optimizer(config.actor_learning_rate, config.max_grad_norm)
    continuous_opt = make_optimizer(config.actor_learning_rate, config.max_grad_norm)
    noise = make_noise(config.noise)
    q_from_projection = critic_q_function(networks, config, env_spec.parameter_blocks)
    loss_fn = make_loss_fn(networks, config, env_spec.parameter_blocks)

    def init(key: jax.Array) -> DacanState:
        k_params, k_state = jax.random.split(key)
        online = networks.init(k_params, env_spec.obs_shape)
        target = jax.tree.map(jnp.copy, online)  # theta' <- theta (Algorithm 1)
        opt_states = DacanOptStates(
            critic_opt.init(online.critic),
            discrete_opt.init(online.discrete_actor),
            continuous_opt.init(online.continuous_actors),
        )
        return DacanState(OnlineAndTarget(online, target), opt_states, jnp.zeros((), jnp.int32), k_state)

    def init_noise(key: jax.Array):
        return noise.init(key, env_spec.num_continuous)

    def augmented_loss(online: HybridParams, target: HybridParams, batch: Batch, key: jax.Array):
        return loss_fn(online, target, augment_batch(config.augmentation, key, batch))

    update_step = make_update_step(
        augmented_loss,
        HybridParams(critic_opt, discrete_opt, continuous_opt),  # one Adam per network
        lambda online, target, step, ok: polyak(online, target, config.tau, ok),  # all three targets at once
    )

    def act(state: DacanState, obs: jax.Array, noise_state, key: jax.Array, explore) -> tuple[Action, object]:
        online = state.params.online
        obs = obs[None]
        features = networks.features(online.critic, obs)
        actor_input = networks.actor_input(features, obs)
        logits = networks.discrete_logits(online.discrete_actor, actor_input)[0]
        mean_action = bounded_actions(config, networks.continuous_actions(online.continuous_actors, actor_input))[0]
        k_discrete, k_uniform, k_epsilon, k_noise = jax.random.split(key, 4)
        # a_d ~ mu_d(s) (or uniform, with probability epsilon) while exploring, its argmax when not;
        # a_c = mu_c(s) + N, clipped to [-1, 1].
        sampled = jax.random.categorical(k_discrete, logits)
        uniform = jax.random.randint(k_uniform, (), 0, env_spec.num_discrete)
        sampled = jnp.where(jax.random.uniform(k_epsilon) < config.discrete_epsilon, uniform, sampled)
        discrete = jnp.where(explore, sampled, jnp.argmax(logits))
        noise_scale = linear_schedule(state.step, 1.0, config.noise_final_fraction, config.noise_decay_updates)
        continuous, noise_state = explore_continuous(noise, noise_state, k_noise, mean_action, explore, noise_scale)
        return Action(discrete.astype(jnp.int32), continuous), noise_state

    def q_taken(state: DacanState, batch: Batch) -> jax.Array:
        """(B,) Q(s_i, a_c, a_d) at the stored actions (the minimum over the heads), for diagnostics."""
        critic = state.params.online.critic
        q = q_from_projection(critic, networks.project(critic, networks.features(critic, batch.obs)), batch.action_continuous)
        q = jnp.min(with_head_axis(networks, q), axis=0)
        return jnp.take_along_axis(q, batch.action_discrete[:, None], axis=-1)[:, 0]

    return make_agent("dacan", config, networks, init, init_noise, act, update_step,
                      ActionSpec(env_spec.num_discrete, env_spec.num_continuous), q_taken=q_taken)

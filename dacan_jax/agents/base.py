"""The interface every agent shares: ``init``, ``act``, ``update_step`` and its exploration noise."""

from __future__ import annotations

import dataclasses
import functools
import math
import warnings
from typing import Any, Callable, Generic, NamedTuple, TypeVar

import jax
import jax.numpy as jnp
import numpy as np
import optax

from dacan_jax.types import Action

T = TypeVar("T")


class OnlineAndTarget(NamedTuple, Generic[T]):
    online: T
    target: T


class ActionSpec(NamedTuple):
    """The action an agent emits and learns from, which is what the replay buffer stores."""

    num_discrete: int  # its discrete index lies in 0..num_discrete-1 (1 when it has none)
    num_continuous: int  # its continuous vector's length (0 when it has none)


def identity_env_action(discrete: int, continuous: np.ndarray) -> tuple[int, np.ndarray]:
    return discrete, continuous


class Agent(NamedTuple):
    """What ``dacan_jax.agents.make`` returns.

    - ``init(key) -> state``: the full training state, a pytree of typed NamedTuples.
    - ``init_noise(key) -> noise_state``: a fresh exploration process, one per episode.
    - ``act(state, obs, noise_state, key, explore) -> (Action, noise_state)``, jitted; ``obs`` is one
      unbatched observation; ``explore=False`` is the greedy policy.
    - ``update_step(state, batch) -> (state, metrics)``, jitted, with the state donated.
    - ``pure_act`` and ``pure_update_step``: the same functions before ``jax.jit``, for tests and for
      composing inside a jit of your own (``act`` and ``update_step`` carry XLA compiler options on
      the CPU, see :func:`jit`, and JAX accepts those on a top-level jit only).
    - ``q_taken(state, batch)``: Q at the batch's stored actions, for diagnostics (None if no critic).
    - ``action_spec``: the shape of the agent's own action (what the replay buffer stores), and
      ``to_env_action(discrete, continuous) -> (a_d, a_c)`` maps it, on the host, to the hybrid
      environment's action: the identity for DACAN, a table of discretised turns for DDQN, the
      threshold mapping of buttons for DDPG and MADDPG.
    """

    name: str
    config: Any
    networks: Any  # the Flax modules, as pure functions of params (for analysis and tests)
    init: Callable[[jax.Array], Any]
    init_noise: Callable[[jax.Array], Any]
    act: Callable[..., tuple[Action, Any]]
    update_step: Callable[[Any, Any], tuple[Any, dict]]
    pure_act: Callable[..., tuple[Action, Any]]
    pure_update_step: Callable[[Any, Any], tuple[Any, dict]]
    action_spec: ActionSpec
    to_env_action: Callable[[int, np.ndarray], tuple[int, np.ndarray]] = identity_env_action
    # ``q_taken(state, batch) -> (B,)``, jitted: the online critic's Q at the stored actions (the
    # minimum over twin critics), for the trainer's over-estimation diagnostic; None where there is none.
    q_taken: Callable[[Any, Any], jax.Array] | None = None


def polyak(online: T, target: T, tau: float, apply=None) -> T:
    """theta' <- tau * theta + (1 - tau) * theta' (DDPG's convention; the paper's eq. swaps tau).
    ``apply`` (a traced bool): False leaves theta' as it is (a skipped, non-finite update)."""
    step_size = tau if apply is None else jnp.where(apply, tau, 0.0)
    return optax.incremental_update(online, target, step_size=step_size)


def update_is_finite(metrics: dict, *grads) -> jax.Array:
    """() bool: every scalar in ``metrics`` (the losses among them) and every gradient is finite.

    A gradient tree is judged by its global norm, the same expression the optimizer's clipping
    computes, so XLA computes it once. An update for which this is False is not applied:
    :meth:`Adam.step` and :func:`polyak` take it as ``apply``, and ``metrics["update_ok"]`` reports it
    (``dacan_jax.faults.NonFiniteWatch`` counts them on the host).
    """
    checks = [jnp.isfinite(v) for v in metrics.values() if jnp.ndim(v) == 0]
    checks += [jnp.isfinite(optax.tree.norm(g)) for g in grads]
    return jnp.all(jnp.stack(checks))


@dataclasses.dataclass(frozen=True)
class Adam:
    """Adam (section 10; Kingma and Ba 2015, with optax's b1, b2, eps) after optional global-norm clipping.

    ``init`` is optax's ``chain(clip_by_global_norm, adam)`` init, so the state and the checkpoints are
    optax's. ``step`` returns what that chain's ``update`` followed by ``optax.apply_updates`` returns
    (equal within float rounding, tested), written as one function per parameter array: XLA then emits
    one elementwise loop per array where the chain gives it one per stage (clip, mu, nu, update, apply),
    and the optimizer is memory-bound on CPU (docs/performance.md).
    """

    learning_rate: float
    max_grad_norm: float | None = None
    b1: float = 0.9
    b2: float = 0.999
    eps: float = 1e-8

    @property
    def reference(self) -> optax.GradientTransformation:
        adam = optax.adam(self.learning_rate, self.b1, self.b2, self.eps)
        return adam if self.max_grad_norm is None else optax.chain(optax.clip_by_global_norm(self.max_grad_norm), adam)

    def init(self, params) -> optax.OptState:
        return self.reference.init(params)

    def step(self, grads, state: optax.OptState, params, apply=None):
        """(new params, new state) from the gradients; with ``apply`` False (a traced bool, see
        :func:`update_is_finite`) the params and the state as they were."""
        clipped = self.max_grad_norm is not None
        adam_chain = state[1] if clipped else state  # (ScaleByAdamState, EmptyState of the learning rate)
        moments = adam_chain[0]
        scale = 1.0
        if clipped:  # g <- g * min(1, max_norm / ||g||)
            norm = optax.tree.norm(grads)
            scale = jnp.where(norm < self.max_grad_norm, 1.0, self.max_grad_norm / norm)
        count = optax.safe_increment(moments.count)  # >= 1 in the corrections even for a skipped update
        correction1 = 1 - self.b1 ** count.astype(jnp.float32)
        correction2 = 1 - self.b2 ** count.astype(jnp.float32)
        if apply is not None:
            count = jnp.where(apply, count, moments.count)

        # A skipped update as arithmetic, not as a select between the old and new arrays: with
        # ``keep`` = 0 every new value equals the old one exactly (the gradient zeroed first, so no NaN
        # reaches the moments), and the loop still updates the donated arrays in place.
        keep = 1.0 if apply is None else apply.astype(jnp.float32)

        def one_array(g, m, v, p):
            g = g * scale
            if apply is None:
                m = self.b1 * m + (1 - self.b1) * g
                v = self.b2 * v + (1 - self.b2) * jnp.square(g)
                return m, v, p - self.learning_rate * (m / correction1) / (jnp.sqrt(v / correction2) + self.eps)
            g = jnp.where(apply, g, 0.0)
            m = m + keep * (1 - self.b1) * (g - m)
            v = v + keep * (1 - self.b2) * (jnp.square(g) - v)
            return m, v, p - keep * self.learning_rate * (m / correction1) / (jnp.sqrt(v / correction2) + self.eps)

        out = jax.tree.map(one_array, grads, moments.mu, moments.nu, params)
        mu, nu, params = jax.tree.transpose(jax.tree.structure(grads), jax.tree.structure((0, 0, 0)), out)
        adam_chain = (moments._replace(count=count, mu=mu, nu=nu), *adam_chain[1:])
        return params, ((state[0], adam_chain) if clipped else adam_chain)


def make_optimizer(learning_rate: float, max_grad_norm: float | None) -> Adam:
    """Adam (section 10), with optional global-norm gradient clipping."""
    return Adam(learning_rate, max_grad_norm)


@dataclasses.dataclass(frozen=True)
class Stacked:
    """One optimizer per network of a stack (every leaf with a leading axis m: DDPG's pairs, the
    actors of MADDPG), vmapped, so that each network's gradient is clipped on its own."""

    optimizer: Adam

    def init(self, params) -> optax.OptState:
        return jax.vmap(self.optimizer.init)(params)

    def step(self, grads, state, params, apply=None):
        return jax.vmap(self.optimizer.step, in_axes=(0, 0, 0, None))(grads, state, params, apply)


# -- the one update skeleton --------------------------------------------------------------------------
#
# Every agent's state is ``(params: OnlineAndTarget, opt_states, step, key)``, and every agent's
# update is: gradients of its loss, each network's optimizer, its targets moved, step + 1, key split.
# The agent modules give the loss, the optimizers and how their targets move; :func:`make_update_step`
# does the rest.


def _gradient_parts(optimizers, grads) -> list:
    """The gradient trees that the optimizers step, one per optimizer."""
    if hasattr(optimizers, "step"):
        return [grads]
    return [part for o, g in zip(optimizers, grads) for part in _gradient_parts(o, g)]


def step_optimizers(optimizers, grads, opt_states, params, apply=None):
    """Each part of ``params`` moved by its own optimizer: ``optimizers`` is one optimizer for the whole
    tree, or a tuple of optimizers (or of such tuples) in the order of the fields of ``params``,
    ``grads`` and ``opt_states``. Returns the new params and optimizer states, of their own types."""
    if hasattr(optimizers, "step"):
        return optimizers.step(grads, opt_states, params, apply)
    moved = [step_optimizers(o, g, s, p, apply) for o, g, s, p in zip(optimizers, grads, opt_states, params)]
    return type(params)(*(p for p, _ in moved)), type(opt_states)(*(s for _, s in moved))


def make_update_step(loss_fn: Callable, optimizers, move_targets: Callable, critic_grads: Callable = lambda g: g.critic):
    """``update_step(state, batch) -> (state, metrics)``, the same for every agent:

    1. ``key, k = split(state.key)``; ``grads, metrics = grad(loss_fn)(online, target, batch, k)``
       (``loss_fn`` returns the summed loss and its metrics; each network's gradient only reaches it);
    2. every optimizer steps its part (:func:`step_optimizers`), unless a loss or gradient is not
       finite (:func:`update_is_finite`: then nothing moves and ``metrics["update_ok"]`` is False);
    3. ``target = move_targets(online, target, step + 1, ok)`` (Polyak, hard copies, or both);
    4. the new state, with ``step + 1`` and the new key; ``grad_norm_critic`` from ``critic_grads(grads)``.
    """

    def update_step(state, batch):
        online, target = state.params
        key, k_loss = jax.random.split(state.key)
        grads, metrics = jax.grad(loss_fn, has_aux=True)(online, target, batch, k_loss)
        ok = update_is_finite(metrics, *_gradient_parts(optimizers, grads))
        online, opt_states = step_optimizers(optimizers, grads, state.opt_states, online, ok)
        step = state.step + 1
        target = move_targets(online, target, step, ok)
        metrics["update_ok"] = ok
        metrics["grad_norm_critic"] = optax.tree.norm(critic_grads(grads))
        return state._replace(params=OnlineAndTarget(online, target), opt_states=opt_states, step=step, key=key), metrics

    return update_step


def validate_common(config) -> None:
    """The checks every agent config shares, for the fields it has: every float finite, widths and
    periods >= 1, ``*_updates`` >= 0, ``entropy_coef`` >= 0, gamma in [0, 1], tau in (0, 1], every
    ``*learning_rate`` > 0, ``max_grad_norm`` > 0 or None; a ``ValueError`` naming the value."""
    fields = {f.name for f in dataclasses.fields(config)}
    for name in sorted(fields):  # NaN and infinity pass every range check below: refuse them first
        value = getattr(config, name)
        if isinstance(value, float) and not math.isfinite(value):
            raise ValueError(f"{name}={value!r}; it must be a finite number")
    for name in sorted(fields & {"torso_features", "actor_to_critic", "critic_heads", "target_update_period"}):
        if not getattr(config, name) >= 1:
            raise ValueError(f"{name}={getattr(config, name)!r}; it must be an integer >= 1")
    for name in sorted(f for f in fields if f.endswith("_updates")):
        if not getattr(config, name) >= 0:
            raise ValueError(f"{name}={getattr(config, name)!r}; it must be >= 0")
    if "entropy_coef" in fields and not config.entropy_coef >= 0:
        raise ValueError(f"entropy_coef={config.entropy_coef!r}; it must be >= 0")
    if "gamma" in fields and not 0.0 <= config.gamma <= 1.0:
        raise ValueError(f"gamma={config.gamma!r}; it must lie in [0, 1]")
    if "tau" in fields and not 0.0 < config.tau <= 1.0:
        raise ValueError(f"tau={config.tau!r}; it must lie in (0, 1]")
    for name in sorted(f for f in fields if f.endswith("learning_rate")):
        if not getattr(config, name) > 0:
            raise ValueError(f"{name}={getattr(config, name)!r}; it must be > 0")
    if "n_step" in fields and (not isinstance(config.n_step, int) or config.n_step < 1):
        raise ValueError(f"n_step={config.n_step!r}; it must be an integer >= 1")
    if "max_grad_norm" in fields and config.max_grad_norm is not None and not config.max_grad_norm > 0:
        raise ValueError(f"max_grad_norm={config.max_grad_norm!r}; it must be > 0 or None")


def bootstrap_discount(batch, gamma: float):
    """The factor of the bootstrapped value in a TD target: gamma for a one-step batch, the batch's
    gamma^k per transition for an n-step one (``types.Batch.discount``)."""
    return gamma if batch.discount is None else batch.discount


def entropy(logits: jax.Array) -> jax.Array:
    """(B,) entropy of softmax(logits)."""
    log_probs = jax.nn.log_softmax(logits)
    return -jnp.sum(jnp.exp(log_probs) * log_probs, axis=-1)


def explore_continuous(noise, noise_state, key: jax.Array, mean_action: jax.Array, explore,
                       scale=1.0) -> tuple[jax.Array, object]:
    """a_c = mu_c(s) + scale N while exploring (mu_c(s) when not), clipped to [-1, 1]; the noise's next state."""
    perturbation, noise_state = noise.sample(noise_state, key)
    return jnp.clip(mean_action + jnp.where(explore, scale * perturbation, 0.0), -1.0, 1.0), noise_state


@jax.custom_vjp
def inverting_gradients(x: jax.Array) -> jax.Array:
    """The identity on actions or parameters in [-1, 1], whose backward pass inverts the gradients (Hausknecht
    and Stone 2016): a cotangent c = dJ/dx of a loss J = -Q becomes c (1 - x) / 2 where c < 0 (descent
    increases x) and c (x + 1) / 2 where c >= 0."""
    return x


def _inverting_forward(x):
    return x, x


def _inverting_backward(x, c):
    return (jnp.where(c < 0, c * (1.0 - x) / 2.0, c * (x + 1.0) / 2.0),)


inverting_gradients.defvjp(_inverting_forward, _inverting_backward)


def linear_schedule(step: jax.Array, start: float, end: float, duration: int) -> jax.Array:
    """``start`` at step 0, linearly to ``end`` at ``duration``, then ``end``; ``start`` when duration is 0."""
    if duration <= 0:
        return jnp.asarray(start, jnp.float32)
    fraction = jnp.clip(step.astype(jnp.float32) / duration, 0.0, 1.0)
    return start + fraction * (end - start)


AUGMENTATIONS = ("none", "shift")
SHIFT_PAD = 4  # DrQ's pad for 84x84 frames (Kostrikov, Yarats and Fergus 2020)


def validate_augmentation(name: str) -> None:
    if name not in AUGMENTATIONS:
        raise ValueError(f"augmentation={name!r}; valid: {', '.join(AUGMENTATIONS)}")


def random_shift(key: jax.Array, obs: jax.Array, pad: int = SHIFT_PAD) -> jax.Array:
    """DrQ's random shift: each (H, W, S) frame stack of the batch padded by ``pad`` pixels (edge
    replicated) and cropped back to (H, W) at a random offset in [0, 2 pad]^2 of its own; same dtype."""
    batch, height, width, _ = obs.shape
    padded = jnp.pad(obs, ((0, 0), (pad, pad), (pad, pad), (0, 0)), mode="edge")
    offsets = jax.random.randint(key, (batch, 2), 0, 2 * pad + 1)

    def crop(frame, offset):
        return jax.lax.dynamic_slice(frame, (offset[0], offset[1], 0), (height, width, frame.shape[-1]))

    return jax.vmap(crop)(padded, offsets)


def augment_batch(name: str, key: jax.Array, batch):
    """The batch with ``obs`` and ``next_obs`` augmented (independent shifts), or unchanged for "none"."""
    if name == "none":
        return batch
    k_obs, k_next = jax.random.split(key)
    return batch._replace(obs=random_shift(k_obs, batch.obs), next_obs=random_shift(k_next, batch.next_obs))


# XLA:CPU gives dots, convolutions, reductions and elementwise ops to YNNPACK by default. On these
# networks at batch 32 its convolutions run at 0.4-0.6x the speed of XLA's own (Eigen) ones and its
# elementwise fusions are slower than XLA's loops, while its dots and reductions are the faster ones;
# so the agents' functions give YNNPACK the dots and the reductions only (docs/performance.md).
XLA_CPU_OPTIONS = {
    "xla_cpu_experimental_ynn_fusion_type": "LIBRARY_FUSION_TYPE_INDIVIDUAL_DOT,LIBRARY_FUSION_TYPE_REDUCE",
}


@functools.cache
def compiler_options() -> dict | None:
    """``XLA_CPU_OPTIONS`` where the default backend is the CPU and this XLA accepts them, else None
    (XLA's defaults). Checked once per process by compiling a one-line function."""
    if jax.default_backend() != "cpu":
        return None
    try:
        jax.jit(lambda x: x + 1).lower(1.0).compile(compiler_options=XLA_CPU_OPTIONS)
    except Exception as error:  # an XLA without these options: keep its defaults
        warnings.warn(f"XLA rejected {XLA_CPU_OPTIONS}; using its defaults ({str(error).splitlines()[0]})")
        return None
    return XLA_CPU_OPTIONS


def jit(fn: Callable, **kwargs) -> Callable:
    """``jax.jit`` with :func:`compiler_options`; every jitted function of the hot path goes through it.
    JAX takes compiler options on a top-level jit only: compose the pure functions inside it."""
    return jax.jit(fn, compiler_options=compiler_options(), **kwargs)


def make_agent(name: str, config: Any, networks: Any, init, init_noise, act, update_step, action_spec: ActionSpec,
               to_env_action=identity_env_action, q_taken=None) -> Agent:
    """The :class:`Agent` of pure ``act`` and ``update_step``: both jitted (:func:`jit`), the training
    state donated."""
    return Agent(name=name, config=config, networks=networks, init=init, init_noise=init_noise, act=jit(act),
                 update_step=jit(update_step, donate_argnums=0), pure_act=act, pure_update_step=update_step,
                 action_spec=action_spec, to_env_action=to_env_action,
                 q_taken=None if q_taken is None else jax.jit(q_taken))


def block_masks(parameter_blocks: tuple[tuple[int, ...], ...] | None, num_discrete: int, num_parameters: int) -> jax.Array:
    """(K, n) float32: row k is 1 on the parameters of discrete action k (all ones without blocks)."""
    if parameter_blocks is None:
        return jnp.ones((num_discrete, num_parameters), jnp.float32)
    masks = jnp.zeros((num_discrete, num_parameters), jnp.float32)
    for k, block in enumerate(parameter_blocks):
        masks = masks.at[k, jnp.asarray(block, jnp.int32)].set(1.0)
    return masks


def multipass_q(q_from_projection, masks: jax.Array):
    """MP-DQN's multi-pass (Bester, James and Konidaris 2019): pass k sees the parameters times ``masks[k]``
    and Q[k] is read from pass k. ``q_from_projection(params, projected, parameters)`` gives ([H,] B, K);
    the passes, (K, [H,] B, K), become ([H,] B, K)."""

    def q(params, projected: jax.Array, parameters: jax.Array) -> jax.Array:
        passes = jax.vmap(lambda m: q_from_projection(params, projected, parameters * m))(masks)
        return jnp.diagonal(passes, axis1=0, axis2=-1)

    return q

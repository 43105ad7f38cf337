"""Exploration noise for the continuous actions: ``a_c = mu_c(s) + N`` (paper section 4, Algorithm 1).

Each process is a pair of pure functions over an explicit state and key:
``init(key, n) -> state`` at the start of an episode ("Initialize a random process N") and
``sample(state, key) -> (noise, state)`` once per step. They run inside the jitted ``act``.

- ``simplex``: the paper's choice. Smooth, temporally correlated 1-D simplex noise along time,
  one independent stream per continuous action (Perlin 2001; the 1-D kernel
  ``(1 - x^2)^4 * grad`` is the one described in Gustavson, "Simplex noise demystified", 2005).
- ``gaussian``: uncorrelated N(0, sigma^2) (Matheron et al. 2019 find it enough for DDPG).
- ``ou``: Ornstein-Uhlenbeck, as in the DDPG paper (Lillicrap et al.).
"""

from __future__ import annotations

import dataclasses
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp

NOISE_KINDS = ("simplex", "gaussian", "ou")


@dataclasses.dataclass(frozen=True)
class NoiseConfig:
    kind: str = "simplex"
    scale: float = 0.2  # multiplies the unit-amplitude process
    simplex_frequency: float = 0.1  # lattice cells per environment step: ~10 steps per wiggle
    ou_theta: float = 0.15
    ou_dt: float = 1.0

    def validate(self) -> None:
        if self.kind not in NOISE_KINDS:
            raise ValueError(f"unknown noise kind {self.kind!r}; valid kinds: {', '.join(NOISE_KINDS)}")
        finite = lambda value: value == value and abs(value) != float("inf")  # noqa: E731
        if not (finite(self.scale) and self.scale >= 0):
            raise ValueError(f"noise scale={self.scale!r}; it must be a finite number >= 0")
        if not (finite(self.simplex_frequency) and self.simplex_frequency > 0):
            raise ValueError(f"simplex_frequency={self.simplex_frequency!r}; it must be a finite number > 0")
        if not (finite(self.ou_theta) and self.ou_theta >= 0):
            raise ValueError(f"ou_theta={self.ou_theta!r}; it must be a finite number >= 0")
        if not (finite(self.ou_dt) and self.ou_dt > 0):
            raise ValueError(f"ou_dt={self.ou_dt!r}; it must be a finite number > 0")


class SimplexState(NamedTuple):
    t: jax.Array  # () float32, steps since the episode began
    perm: jax.Array  # (256,) int32 random permutation: the lattice's hash
    offsets: jax.Array  # (n,) float32, where each action's stream starts on the lattice


class OUState(NamedTuple):
    x: jax.Array  # (n,) float32


class GaussianState(NamedTuple):
    shape_ref: jax.Array  # (n,) zeros: carries n


class Noise(NamedTuple):
    init: Callable[[jax.Array, int], NamedTuple]
    sample: Callable[[NamedTuple, jax.Array], tuple[jax.Array, NamedTuple]]


def simplex_1d(x: jax.Array, perm: jax.Array) -> jax.Array:
    """1-D simplex noise in about [-1, 1] at points ``x`` on a lattice hashed by ``perm``."""
    i0 = jnp.floor(x)
    x0 = x - i0
    x1 = x0 - 1.0
    i0 = i0.astype(jnp.int32)

    def corner(i, d):
        h = perm[i & 255]
        gradient = (1 + (h & 7)).astype(x.dtype)  # a slope in 1..8, with a random sign
        gradient = jnp.where((h & 8) != 0, -gradient, gradient)
        falloff = jnp.square(jnp.square(1.0 - d * d))  # (1 - d^2)^4, zero at |d| = 1
        return falloff * gradient * d

    # 0.395 scales the sum of the two corner contributions into [-1, 1].
    return jnp.clip(0.395 * (corner(i0, x0) + corner(i0 + 1, x1)), -1.0, 1.0)


def make_noise(config: NoiseConfig) -> Noise:
    config.validate()
    scale = config.scale

    if config.kind == "simplex":

        def init(key, n):
            k_perm, k_off = jax.random.split(key)
            perm = jax.random.permutation(k_perm, 256).astype(jnp.int32)
            offsets = jax.random.uniform(k_off, (n,), minval=0.0, maxval=256.0)
            return SimplexState(jnp.zeros((), jnp.float32), perm, offsets)

        def sample(state, key):
            del key  # deterministic given the state; the randomness is drawn in init
            x = state.offsets + state.t * config.simplex_frequency
            return scale * simplex_1d(x, state.perm), state._replace(t=state.t + 1.0)

    elif config.kind == "gaussian":

        def init(key, n):
            del key
            return GaussianState(jnp.zeros((n,), jnp.float32))

        def sample(state, key):
            return scale * jax.random.normal(key, state.shape_ref.shape), state

    else:  # ou

        def init(key, n):
            del key
            return OUState(jnp.zeros((n,), jnp.float32))

        def sample(state, key):
            theta, dt = config.ou_theta, config.ou_dt
            x = state.x - theta * state.x * dt + jnp.sqrt(dt) * jax.random.normal(key, state.x.shape)
            return scale * x, OUState(x)

    return Noise(init, sample)

"""Every random stream of a training run, derived from its one root ``seed``.

Version 2 (runs started since it exists): each stream is a child of ``numpy.random.SeedSequence(seed)``
(its ``spawn_key``), so no stream of one seed is a stream of another: the parameter init, the acting
keys, the exploration noise, the engine's own seed, the engine's seed for every episode, replay
sampling and the trainer's diagnostics. Version 1, which runs saved before it keep when they resume
(their checkpoint's ``meta`` has no ``seeding``), used ``key(seed)``, ``key(seed + 1)`` and
``key(seed + 2)`` and reset episode k with ``seed + k``, so seed 1's streams overlapped seed 0's.
"""

from __future__ import annotations

import jax
import numpy as np

VERSION = 2
INIT, ACT, NOISE, ENGINE, EPISODE, REPLAY, DIAGNOSTICS = range(7)


class SeedStreams:
    def __init__(self, seed: int, version: int = VERSION):
        if version not in (1, 2):
            raise ValueError(f"seeding version {version!r}; valid: 1, 2")
        self.seed, self.version = int(seed), version

    def _child(self, *spawn_key: int) -> np.random.SeedSequence:
        return np.random.SeedSequence(self.seed, spawn_key=spawn_key)

    def _key(self, stream: int, legacy_offset: int) -> jax.Array:
        if self.version == 1:
            return jax.random.key(self.seed + legacy_offset)
        return jax.random.wrap_key_data(self._child(stream).generate_state(2, np.uint32))

    def init_key(self) -> jax.Array:
        """The key ``agent.init`` takes (parameters, and the state's own key)."""
        return self._key(INIT, 0)

    def act_key(self) -> jax.Array:
        """The root of the acting keys (folded with the step counter)."""
        return self._key(ACT, 1)

    def noise_key(self) -> jax.Array:
        """The root of the exploration-noise keys (folded with the episode number)."""
        return self._key(NOISE, 2)

    def engine_seed(self, engine: int) -> int:
        """Engine ``engine``'s own seed when it starts."""
        if self.version == 1:
            return self.seed + 1000 * engine
        return int(self._child(ENGINE, engine).generate_state(1)[0] % 2**31)

    def episode_seed(self, episode: int) -> int:
        """The engine's seed for episode number ``episode`` (counted over the run, from 0)."""
        if self.version == 1:
            return self.seed + episode
        return int(self._child(EPISODE, episode).generate_state(1)[0] % 2**31)

    def replay_seed(self) -> int:
        if self.version == 1:
            return self.seed
        return int(self._child(REPLAY).generate_state(1)[0])

    def diagnostics_seed(self):
        if self.version == 1:
            return [self.seed, 0x0D1A6]
        return self._child(DIAGNOSTICS)

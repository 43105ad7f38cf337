"""One root seed, independent streams: no stream of one seed is a stream of another."""

import jax
import numpy as np
import pytest

from dacan_jax.seeding import SeedStreams


def key_bits(key):
    return tuple(np.asarray(jax.random.key_data(key)).ravel().tolist())


def test_the_streams_of_different_seeds_and_kinds_never_coincide():
    keys = {}
    for seed in range(4):
        streams = SeedStreams(seed)
        for name in ("init_key", "act_key", "noise_key"):
            keys[(seed, name)] = key_bits(getattr(streams, name)())
    assert len(set(keys.values())) == len(keys)
    episodes = [set(SeedStreams(seed).episode_seed(k) for k in range(1000)) for seed in (0, 1)]
    assert len(episodes[0]) == 1000 and not episodes[0] & episodes[1]  # seed 1's episode k is not seed 0's k + 1
    engines = {SeedStreams(seed).engine_seed(i) for seed in range(4) for i in range(4)}
    assert len(engines) == 16 and all(0 <= s < 2**31 for s in engines)
    assert len({SeedStreams(seed).replay_seed() for seed in range(100)}) == 100


def test_the_streams_are_a_function_of_the_seed():
    a, b = SeedStreams(7), SeedStreams(7)
    assert key_bits(a.act_key()) == key_bits(b.act_key())
    assert [a.episode_seed(k) for k in range(5)] == [b.episode_seed(k) for k in range(5)]
    same = np.random.default_rng(a.diagnostics_seed()).integers(0, 2**31, 4)
    np.testing.assert_array_equal(same, np.random.default_rng(b.diagnostics_seed()).integers(0, 2**31, 4))


def test_version_1_is_what_runs_saved_before_it_used():
    """Checkpoints without a ``seeding`` entry resume with these streams (dacan_jax.checkpointing.saved_seeding)."""
    old = SeedStreams(3, version=1)
    assert key_bits(old.init_key()) == key_bits(jax.random.key(3))
    assert key_bits(old.act_key()) == key_bits(jax.random.key(4))
    assert key_bits(old.noise_key()) == key_bits(jax.random.key(5))
    assert [old.episode_seed(k) for k in range(3)] == [3, 4, 5]
    assert old.engine_seed(2) == 2003 and old.replay_seed() == 3
    with pytest.raises(ValueError, match="seeding version 3"):
        SeedStreams(0, version=3)

"""The frame-sharing ring buffer against a naive buffer that stores whole stacks."""

import numpy as np
import pytest

from dacan_jax.replay import ReplayBuffer

FRAME = (5, 6)


class NaiveStackBuffer:
    """Stores (obs, a_d, a_c, r, terminated, next_obs) stacks per transition: the reference."""

    def __init__(self):
        self.transitions = []

    def add(self, obs, a_d, a_c, r, terminated, next_obs):
        self.transitions.append((obs.copy(), a_d, np.array(a_c, np.float32), np.float32(r), float(terminated), next_obs.copy()))


def stack_like_the_env(frames_so_far, stack):
    """The env's stack: the last `stack` frames of the episode, padded with its first frame."""
    padded = [frames_so_far[0]] * max(0, stack - len(frames_so_far)) + frames_so_far[-stack:]
    return np.stack(padded, axis=-1)


def fill(buffer, reference, rng, transitions, stack, max_len=12):
    """Random episodes; returns slot -> transition id (None for an episode's final-frame slot)."""
    slot_to_transition = []
    t = 0
    while t < transitions:
        length = int(rng.integers(1, max_len + 1))
        frames = [rng.integers(0, 256, FRAME, dtype=np.uint8)]
        for step in range(length):
            frames.append(rng.integers(0, 256, FRAME, dtype=np.uint8))
            obs = stack_like_the_env(frames[:-1], stack)
            next_obs = stack_like_the_env(frames, stack)
            last = step == length - 1
            terminated = last and rng.uniform() < 0.5
            truncated = last and not terminated
            a_d, a_c, r = int(rng.integers(4)), rng.uniform(-1, 1, buffer.num_continuous), float(rng.normal())
            buffer.add(obs[..., -1], a_d, a_c, r, terminated, truncated, next_obs[..., -1])
            reference.add(obs, a_d, a_c, r, terminated, next_obs)
            slot_to_transition.append(t)
            t += 1
            if last:
                slot_to_transition.append(None)
    return slot_to_transition


@pytest.mark.parametrize("stack", [1, 4])
def test_identical_batches_to_the_naive_buffer_with_wraparound(stack):
    rng = np.random.default_rng(0)
    buffer = ReplayBuffer(capacity=61, frame_shape=FRAME, frame_stack=stack, num_continuous=2, seed=3)
    reference = NaiveStackBuffer()
    slot_to_transition = fill(buffer, reference, rng, transitions=400, stack=stack)
    assert buffer.total > 5 * buffer.capacity  # wrapped around several times

    seen = set()
    for _ in range(200):
        indices = buffer.sample_indices(16)
        batch = buffer.gather(indices)
        ids = [slot_to_transition[i] for i in indices]
        assert None not in ids  # never a final-frame slot
        seen.update(ids)
        expected = [reference.transitions[i] for i in ids]
        np.testing.assert_array_equal(batch.obs, np.stack([e[0] for e in expected]))
        np.testing.assert_array_equal(batch.action_discrete, [e[1] for e in expected])
        np.testing.assert_array_equal(batch.action_continuous, np.stack([e[2] for e in expected]))
        np.testing.assert_array_equal(batch.reward, [e[3] for e in expected])
        np.testing.assert_array_equal(batch.terminated, [e[4] for e in expected])
        np.testing.assert_array_equal(batch.next_obs, np.stack([e[5] for e in expected]))
        assert batch.obs.dtype == np.uint8 and batch.obs.shape == (16, *FRAME, stack)
        assert batch.action_discrete.dtype == np.int32 and batch.reward.dtype == np.float32

    # Only transitions still held are sampled, and every one of them is reachable.
    oldest_slot = buffer.total - buffer.capacity + stack - 1
    held = {slot_to_transition[i] for i in range(oldest_slot, buffer.total - 1)} - {None}
    assert seen <= held
    assert len(seen) >= 0.95 * len(held)
    assert len(buffer) == len(held)


def test_sampling_is_seeded_and_uniform():
    def make(seed):
        buffer = ReplayBuffer(200, FRAME, 4, 1, seed=seed)
        fill(buffer, NaiveStackBuffer(), np.random.default_rng(1), transitions=150, stack=4)
        return buffer

    np.testing.assert_array_equal(make(7).sample_indices(64), make(7).sample_indices(64))
    assert not np.array_equal(make(7).sample_indices(64), make(8).sample_indices(64))
    counts = np.bincount(make(9).sample_indices(60_000), minlength=200)
    held = counts[counts > 0]
    assert held.size > 100 and held.min() > 0.6 * held.mean()


def test_bytes_per_transition_at_100k_80x80():
    buffer = ReplayBuffer(100_000, (80, 80), 4, 1)
    per_transition = buffer.nbytes / buffer.capacity
    print(f"replay: {per_transition:.0f} bytes per stored transition, {buffer.nbytes / 2**30:.3f} GiB at 100,000")
    assert per_transition <= 6500  # one 6,400-byte frame and a few scalars
    assert buffer.nbytes <= 0.7e9
    naive = 2 * 80 * 80 * 4  # obs and next_obs stacks
    assert naive / per_transition > 7.5


def test_bad_use_raises():
    buffer = ReplayBuffer(20, FRAME, 4, 1)
    with pytest.raises(ValueError, match="holds no complete transition"):
        buffer.sample(4)
    with pytest.raises(ValueError, match=r"expected \(5, 6\)"):
        buffer.add(np.zeros((3, 3), np.uint8), 0, [0.0], 0.0, False, False, np.zeros((3, 3), np.uint8))
    with pytest.raises(ValueError, match="capacity=3"):
        ReplayBuffer(3, FRAME, 4, 1)


def test_can_sample_agrees_with_len_at_every_step():
    rng = np.random.default_rng(4)
    buffer = ReplayBuffer(capacity=23, frame_shape=FRAME, frame_stack=4, num_continuous=1, seed=0)
    assert not buffer.can_sample()
    for _ in range(120):
        frame = rng.integers(0, 256, FRAME, dtype=np.uint8)
        end = rng.uniform() < 0.3
        buffer.add(frame, 0, [0.0], 0.0, end, False, frame)
        assert buffer.can_sample() == (len(buffer) > 0)


def test_replay_pool_samples_from_every_engine_and_round_trips():
    from dacan_jax.replay import ReplayPool

    pool = ReplayPool(3, 300, FRAME, 2, 1, seed=0)
    for t in range(120):
        for i in range(3):
            frame = np.full(FRAME, 10 * i + 1, np.uint8)  # engine i's frames are all 10 i + 1
            pool.add(i, frame, 0, np.zeros(1, np.float32), float(i), False, t % 30 == 29, frame)
    assert pool.transitions_added == 360 and pool.can_sample()
    batch = pool.sample(600)
    assert batch.obs.shape == (600, *FRAME, 2)
    counts = np.bincount(batch.reward.astype(int), minlength=3)
    assert counts.min() > 150  # every engine's buffer is drawn from, about evenly
    np.testing.assert_array_equal(batch.obs[..., 0][:, 0, 0], 10 * batch.reward.astype(int) + 1)  # stacks stay per engine
    state = pool.state_dict()
    fresh = ReplayPool(3, 300, FRAME, 2, 1, seed=9)
    fresh.load_state_dict(state)
    np.testing.assert_array_equal(fresh.sample(50).obs, pool.sample(50).obs)
    with pytest.raises(ValueError, match="env.num_envs=2"):
        ReplayPool(2, 300, FRAME, 2, 1).load_state_dict(state)

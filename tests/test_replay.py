"""The frame-sharing ring buffer against a naive buffer that stores whole stacks."""

import os
import signal

import gymnasium as gym
import numpy as np
import pytest

from dacan_jax.replay import ReplayBuffer, ReplayPool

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


class EpisodeIdEnv(gym.Env):
    """Frames that carry their episode's number (every pixel of episode e is e), episodes of 2-6 steps,
    a reward of 1 a step: a sampled stack or n-step window that mixes two episodes shows two numbers."""

    observation_space = gym.spaces.Box(0, 255, (36, 36, 4), dtype=np.uint8)
    action_space = gym.spaces.Tuple((gym.spaces.Discrete(2), gym.spaces.Box(-1.0, 1.0, (1,), dtype=np.float32)))

    def __init__(self):
        self.episode, self.t, self.length = 0, 0, 0
        self.rng = np.random.default_rng(0)

    def reset(self, seed=None, options=None):
        self.episode += 1
        self.t, self.length = 0, int(self.rng.integers(2, 7))
        return np.full((36, 36, 4), self.episode, np.uint8), {}

    def step(self, action):
        self.t += 1
        return np.full((36, 36, 4), self.episode, np.uint8), 1.0, self.t == self.length, False, {}


def all_transitions(buffer):
    lo, hi = buffer._sampleable_range()
    absolute = np.arange(lo, hi)
    return buffer.gather(absolute[buffer.has_transition[absolute % buffer.capacity]])


def test_a_second_loop_on_the_same_buffer_never_joins_two_episodes():
    """``collect_and_learn`` twice on one buffer (a notebook's "train more" cell): the first call stops
    inside an episode, the second resets the engine; nothing sampled may read across the two."""
    import jax

    from dacan_jax.agents import DacanConfig, make
    from dacan_jax.envs import spec_from_env
    from dacan_jax.loop import collect_and_learn

    env = EpisodeIdEnv()
    agent = make("dacan", spec_from_env(env), DacanConfig(torso_features=32, actor_to_critic=32, critic_trunk=0))
    state = agent.init(jax.random.key(0))
    buffer = ReplayBuffer(500, (36, 36), 4, 1, seed=0, n_step=3, gamma=0.9)
    first = collect_and_learn(env, agent, state, buffer, seed=0, total_steps=7, learning_starts=10_000, train_freq=4,
                              batch_size=4)
    assert buffer.in_episode  # the first call stopped inside an episode
    collect_and_learn(env, agent, first.state, buffer, seed=0, total_steps=40, learning_starts=10_000, train_freq=4,
                      batch_size=4)
    batch = all_transitions(buffer)
    ids = batch.obs.reshape(len(batch.obs), -1)
    next_ids = batch.next_obs.reshape(len(batch.next_obs), -1)
    assert (ids == ids[:, :1]).all() and (next_ids == next_ids[:, :1]).all()  # one episode per stack
    assert (ids[:, 0] == next_ids[:, 0]).all()  # and per n-step window
    assert buffer.transitions_stored == 47 - 1  # every step but the cut episode's last transition
    assert len(batch.obs) == 46 - int(buffer.in_episode)  # and the newest, if its next frame is not written yet


def test_a_pool_samples_every_transition_alike_whatever_its_engine_s_episode_lengths():
    """Engine 0: 100 one-step episodes (100 transitions in 200 slots); engine 1: one 199-step episode (199 in 200):
    engine 0 holds a third of the transitions, and gets a third of every batch, not half."""
    pool = ReplayPool(2, 1000, FRAME, 1, 1, seed=0)
    one, two = np.full(FRAME, 1, np.uint8), np.full(FRAME, 2, np.uint8)
    for _ in range(100):
        pool.add(0, one, 0, [0.0], 0.0, True, False, one)
    for t in range(199):
        pool.add(1, two, 0, [0.0], 0.0, t == 198, False, two)
    assert [b.transitions_stored for b in pool.buffers] == [100, 199]
    frames = np.concatenate([pool.sample(256).obs[..., -1] for _ in range(200)])[:, 0, 0]
    share = float(np.mean(frames == 1))
    assert abs(share - 100 / 299) < 0.02, share


def test_an_engine_restart_step_is_not_stored_and_nothing_bootstraps_through_it():
    """A killed engine ends its episode with a placeholder step (the old observation, reward 0, truncated):
    the loop stores no transition for it, and the episode's last real transition bootstraps from the last
    real observation, not across the restart."""
    import jax

    from dacan_jax.agents import DacanConfig, make
    from dacan_jax.envs import DoomEnvConfig, HybridDoomEnv, spec_from_env
    from dacan_jax.loop import Callbacks, collect_and_learn

    env = HybridDoomEnv(DoomEnvConfig(scenario="defend_the_center", seed=0))
    try:
        agent = make("dacan", spec_from_env(env), DacanConfig(torso_features=32, actor_to_critic=32, critic_trunk=0))
        buffer = ReplayBuffer(500, (80, 80), 4, 1, seed=0)
        killed = {}

        def on_step(step):
            if step == 20 and not killed:  # mid-episode: Defend The Center's first episode lasts far longer
                killed["pid"] = next(iter(env.engine_pids))
                os.kill(killed["pid"], signal.SIGKILL)

        result = collect_and_learn(env, agent, agent.init(jax.random.key(0)), buffer, seed=0, total_steps=30,
                                   learning_starts=10_000, train_freq=4, batch_size=4,
                                   callbacks=Callbacks(on_step=on_step))
        assert env.engine_restarts == 1 and result.episode_lengths[0] == 21  # 20 real steps and the placeholder
    finally:
        env.close()
    assert buffer.transitions_added == 30 - 1  # the placeholder is not a transition
    # Slots 0-19: the first episode's 20 transitions; slot 20: its final frame; slot 21 on: the next episode.
    assert buffer.has_transition[:20].all() and not buffer.has_transition[20]
    assert (buffer.episode_start[:21] == 0).all() and (buffer.episode_start[21:30] == 21).all()
    assert not buffer.terminated[19]  # cut, not ended: it bootstraps, from the last real frame

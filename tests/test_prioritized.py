"""Prioritized replay (Schaul et al. 2016, proportional): what it samples, the importance weights it
attaches, the priorities the learner sends back, its checkpoints, and DACAN's weighted critic loss."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from dacan_jax.agents import DacanConfig, make
from dacan_jax.agents.dacan import make_loss_fn, make_networks
from dacan_jax.checkpointing import Checkpointer
from dacan_jax.envs import EnvSpec, HybridProbeEnv, spec_from_env
from dacan_jax.loop import collect_and_learn
from dacan_jax.replay import PrioritizedReplayBuffer, ReplayBuffer, make_buffer
from test_replay import FRAME, NaiveStackBuffer, fill


def prioritized(capacity=61, stack=4, **options):
    return PrioritizedReplayBuffer(capacity, FRAME, stack, 2, seed=3, **options)


def random_episodes(buffer, transitions, seed):
    """Episodes of random frames (the buffer's shape), 1-20 steps each, ending by termination or truncation."""
    rng = np.random.default_rng(seed)
    frame = rng.integers(0, 256, buffer.frame_shape, dtype=np.uint8)
    for t in range(transitions):
        nxt = rng.integers(0, 256, buffer.frame_shape, dtype=np.uint8)
        end = rng.uniform() < 0.1
        buffer.add(frame, int(rng.integers(3)), rng.uniform(-1, 1, buffer.num_continuous).astype(np.float32),
                   float(rng.normal()), end and t % 2 == 0, end and t % 2 == 1, nxt)
        frame = rng.integers(0, 256, buffer.frame_shape, dtype=np.uint8) if end else nxt


def held_slots(buffer):
    """Slots that hold a transition that can be sampled now."""
    lo, hi = buffer._sampleable_range()
    absolute = np.arange(lo, hi)
    return absolute[buffer.has_transition[absolute % buffer.capacity]] % buffer.capacity


def test_batches_match_the_naive_buffer_and_equal_priorities_sample_uniformly_with_unit_weights():
    """Before any TD error comes back every transition holds the same priority: the draws are uniform over
    the held transitions (never a final-frame slot, never a stack cut by the ring), the weights all 1."""
    buffer, reference = prioritized(), NaiveStackBuffer()
    slot_to_transition = fill(buffer, reference, np.random.default_rng(0), transitions=400, stack=4)
    assert buffer.total > 5 * buffer.capacity
    for _ in range(50):
        batch = buffer.sample(16)
        ids = [slot_to_transition[i] for i in buffer.last_sampled]
        assert None not in ids
        np.testing.assert_array_equal(batch.obs, np.stack([reference.transitions[i][0] for i in ids]))
        np.testing.assert_array_equal(batch.next_obs, np.stack([reference.transitions[i][5] for i in ids]))
        np.testing.assert_array_equal(batch.weight, np.ones(16, np.float32))
    counts = np.bincount(buffer.sample_indices(40_000) % buffer.capacity, minlength=buffer.capacity)
    held = held_slots(buffer)
    assert set(np.flatnonzero(counts)) == set(held)
    assert counts[held].min() > 0.7 * counts[held].mean()


def test_draws_follow_p_to_the_alpha_and_weights_correct_them():
    buffer = prioritized(capacity=200, alpha=0.5, beta=1.0)
    fill(buffer, NaiveStackBuffer(), np.random.default_rng(1), transitions=150, stack=4)
    held = held_slots(buffer)
    td = np.full(held.size, 0.25)
    td[0] = 9.0  # one transition's |delta| 36x the others': 6x at alpha 0.5
    buffer.update_priorities(held, td)
    expected = np.sqrt(td + buffer.epsilon) / np.sqrt(td + buffer.epsilon).sum()
    counts = np.bincount(buffer.sample_indices(100_000) % buffer.capacity, minlength=buffer.capacity)[held]
    np.testing.assert_allclose(counts / counts.sum(), expected, atol=0.003)
    # beta = 1: w_i = (N P_i)^-1 / max w, so P_i w_i is the same for every transition of the batch
    batch = buffer.sample(64)
    slot_p = {s: e for s, e in zip(held, expected)}
    p = np.array([slot_p[s] for s in buffer.last_sampled % buffer.capacity])
    np.testing.assert_allclose(batch.weight * p, (batch.weight * p)[0], rtol=1e-5)
    assert batch.weight.max() == 1.0 and batch.weight.dtype == np.float32


def test_alpha_zero_is_uniform_whatever_the_td_errors():
    buffer = prioritized(capacity=200, alpha=0.0)
    fill(buffer, NaiveStackBuffer(), np.random.default_rng(2), transitions=150, stack=4)
    held = held_slots(buffer)
    buffer.update_priorities(held, np.random.default_rng(3).uniform(0, 10, held.size))
    batch = buffer.sample(32)
    np.testing.assert_array_equal(batch.weight, np.ones(32, np.float32))


def test_new_transitions_enter_at_the_largest_priority_and_stale_updates_are_dropped():
    buffer = prioritized(capacity=40, stack=2)
    rng = np.random.default_rng(4)
    fill(buffer, NaiveStackBuffer(), rng, transitions=30, stack=2)
    held = held_slots(buffer)
    buffer.update_priorities(held, np.full(held.size, 0.01))
    buffer.update_priorities(held[:1], [3.0])
    assert buffer.max_priority == pytest.approx(3.0 + buffer.epsilon)
    sampled = buffer.sample_indices(8)
    frame = np.zeros(FRAME, np.uint8)
    for _ in range(buffer.capacity):  # every slot written over since those were drawn
        buffer.add(frame, 0, [0.0, 0.0], 0.0, False, False, frame)
    newest_slot = (buffer.total - 2) % buffer.capacity
    assert buffer.priority[newest_slot] == pytest.approx((3.0 + buffer.epsilon) ** buffer.alpha)
    before = buffer.priority.copy()
    buffer.update_priorities(sampled, np.full(8, 100.0))
    np.testing.assert_array_equal(buffer.priority, before)
    assert buffer.max_priority == pytest.approx(3.0 + buffer.epsilon)


def test_beta_rises_to_one_over_its_steps():
    buffer = prioritized(capacity=100, stack=1, beta=0.4, beta_steps=50)
    frame = np.zeros(FRAME, np.uint8)
    assert buffer.beta == pytest.approx(0.4)
    for _ in range(25):
        buffer.add(frame, 0, [0.0, 0.0], 0.0, False, False, frame)
    assert buffer.beta == pytest.approx(0.7)
    for _ in range(40):
        buffer.add(frame, 0, [0.0, 0.0], 0.0, False, False, frame)
    assert buffer.beta == 1.0


@pytest.mark.parametrize("options, message", [
    (dict(alpha=-0.1), "buffer.priority_alpha=-0.1"), (dict(beta=1.5), "buffer.priority_beta=1.5; it must lie in [0, 1]"),
    (dict(epsilon=0.0), "buffer.priority_epsilon=0.0"), (dict(beta_steps=0), "beta_steps=0"),
])
def test_bad_options_name_the_value(options, message):
    with pytest.raises(ValueError, match=message.replace("[", r"\[").replace("]", r"\]")):
        prioritized(**options)


def test_make_buffer_builds_it_for_one_engine_and_refuses_several():
    options = dict(alpha=0.6, beta=0.4, beta_steps=10, epsilon=1e-6)
    assert isinstance(make_buffer(1, 50, FRAME, 2, 1, prioritized=options), PrioritizedReplayBuffer)
    assert not make_buffer(1, 50, FRAME, 2, 1).prioritized
    with pytest.raises(ValueError, match="needs one engine; got env.num_envs=2"):
        make_buffer(2, 50, FRAME, 2, 1, prioritized=options)
    with pytest.raises(ValueError, match="gives state vectors"):
        make_buffer(1, 50, (4,), 1, 1, vector=True, prioritized=options)


def test_priorities_survive_a_real_checkpoint_and_a_uniform_checkpoint_restores_at_priority_one(tmp_path):
    frame, stack = (36, 36), 4
    agent = make("dacan", EnvSpec((*frame, stack), 3, 2), DacanConfig(torso_features=32, actor_to_critic=32))
    init = jax.jit(agent.init)
    state = init(jax.random.key(0))
    buffer = PrioritizedReplayBuffer(200, frame, stack, 2, seed=3)
    random_episodes(buffer, 250, seed=5)
    held = held_slots(buffer)
    buffer.update_priorities(held, np.random.default_rng(6).uniform(0, 2, held.size))
    meta = {"env_step": 250, "episodes": 3, "wall_time": 1.0}
    Checkpointer(tmp_path / "a", keep=1, save_buffer=True).save(250, state, buffer, meta)
    fresh = PrioritizedReplayBuffer(200, frame, stack, 2, seed=3)
    Checkpointer(tmp_path / "a", keep=1, save_buffer=True).restore(init(jax.random.key(1)), fresh)
    expected = buffer.priority.copy()
    expected[~fresh.has_transition] = 0.0  # a transition cut by the save is never sampled
    np.testing.assert_array_equal(fresh.priority, expected)
    assert fresh.max_priority == buffer.max_priority > 1.0
    buffer.priority[...] = expected  # what the restored run samples from
    np.testing.assert_array_equal(fresh.sample_indices(32), buffer.sample_indices(32))

    uniform = ReplayBuffer(200, frame, stack, 2, seed=3)
    random_episodes(uniform, 250, seed=5)
    Checkpointer(tmp_path / "b", keep=1, save_buffer=True).save(250, state, uniform, meta)
    fresh = PrioritizedReplayBuffer(200, frame, stack, 2, seed=3)
    Checkpointer(tmp_path / "b", keep=1, save_buffer=True).restore(init(jax.random.key(1)), fresh)
    np.testing.assert_array_equal(fresh.priority, fresh.has_transition.astype(np.float64))
    assert fresh.max_priority == 1.0


def test_dacan_weighs_each_squared_td_error_and_returns_them():
    """Unit weights leave the loss as uniform replay's; weight 2 on the first half of a batch and 0 on the
    other is the loss of the first half alone; ``td_error`` is |y - Q| at the taken actions per transition."""
    spec = EnvSpec((36, 36, 4), 3, 2)
    config = DacanConfig(torso_features=32, actor_to_critic=32, critic_heads=1)
    networks = make_networks(spec, config)
    loss_fn = jax.jit(make_loss_fn(networks, config))
    agent = make("dacan", spec, config)
    params = jax.jit(agent.init)(jax.random.key(0)).params
    buffer = ReplayBuffer(200, (36, 36), 4, 2, seed=3, n_step=3)
    random_episodes(buffer, 150, seed=7)
    batch = buffer.sample(16)
    _, uniform = loss_fn(params.online, params.target, batch)
    _, ones = loss_fn(params.online, params.target, batch._replace(weight=np.ones(16, np.float32)))
    assert "td_error" not in uniform and ones["td_error"].shape == (16,)
    np.testing.assert_allclose(ones["critic_loss"], uniform["critic_loss"], rtol=1e-6)
    np.testing.assert_allclose(jnp.mean(jnp.square(ones["td_error"])), uniform["critic_loss"], rtol=1e-5)
    half = jax.tree.map(lambda x: None if x is None else x[:8], batch)
    _, first_half = loss_fn(params.online, params.target, half)
    weight = np.r_[np.full(8, 2.0), np.zeros(8)].astype(np.float32)
    _, weighted = loss_fn(params.online, params.target, batch._replace(weight=weight))
    np.testing.assert_allclose(weighted["critic_loss"], first_half["critic_loss"], rtol=1e-5)
    np.testing.assert_allclose(weighted["td_error"][:8], ones["td_error"][:8], rtol=1e-6)


def test_the_loop_sends_every_update_s_td_errors_back():
    """On the hybrid probe: each update's TD errors become its transitions' priorities, the last one's too
    (flushed when the loop ends), and the priorities part from the entry value."""
    env = HybridProbeEnv(num_discrete=3, num_continuous=1)
    config = dataclasses.replace(DacanConfig(torso_features=32, actor_to_critic=32), n_step=1)
    agent = make("dacan", spec_from_env(env), config)
    buffer = PrioritizedReplayBuffer(2000, (36, 36), 1, 1, seed=1, beta_steps=400, n_step=1)
    sent = []
    original = buffer.update_priorities
    buffer.update_priorities = lambda absolute, td: (sent.append((absolute.copy(), np.asarray(td))), original(absolute, td))
    result = collect_and_learn(env, agent, agent.init(jax.random.key(1)), buffer, 1, total_steps=400,
                               learning_starts=100, train_freq=2, batch_size=32)
    updates = int(result.state.step)
    assert len(sent) == updates > 100
    assert all(a.shape == (32,) and t.shape == (32,) and np.isfinite(t).all() for a, t in sent)
    last_absolute, last_td = sent[-1]
    np.testing.assert_allclose(buffer.priority[last_absolute % buffer.capacity],
                               (np.abs(last_td) + buffer.epsilon) ** buffer.alpha, rtol=1e-6)
    held = held_slots(buffer)
    assert np.unique(np.round(buffer.priority[held], 6)).size > 50

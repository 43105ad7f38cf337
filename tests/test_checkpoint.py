"""The trainer's orbax checkpoints, in process on real files: what is restored is what was saved."""

import chex
import jax
import numpy as np

from dacan_jax.agents import DacanConfig, make
from dacan_jax.checkpointing import Checkpointer, checkpoint_steps
from dacan_jax.envs import EnvSpec
from dacan_jax.replay import ReplayBuffer

FRAME, STACK, N = (36, 36), 2, 2


def filled_buffer(seed, transitions=300):
    rng = np.random.default_rng(seed)
    buffer = ReplayBuffer(200, FRAME, STACK, N, seed=seed)  # wraps around
    frame = rng.integers(0, 256, FRAME, dtype=np.uint8)
    for t in range(transitions):
        nxt = rng.integers(0, 256, FRAME, dtype=np.uint8)
        end = t % 37 == 36
        buffer.add(frame, int(rng.integers(3)), rng.uniform(-1, 1, N).astype(np.float32), float(rng.normal()),
                   end and t % 2 == 0, end and t % 2 == 1, nxt)
        frame = rng.integers(0, 256, FRAME, dtype=np.uint8) if end else nxt
    return buffer


def trained_state(agent, buffer, updates=3):
    state = agent.init(jax.random.key(0))
    for _ in range(updates):  # moves params, targets, Adam moments, step and key off their initial values
        state, _ = agent.update_step(state, buffer.sample(8))
    return state


def as_data(state):
    return state._replace(key=jax.random.key_data(state.key))


def test_restored_state_and_buffer_equal_the_saved_ones_leaf_by_leaf(tmp_path):
    agent = make("dacan", EnvSpec((*FRAME, STACK), 3, N), DacanConfig.paper_critic(torso_features=32, actor_to_critic=32))
    buffer = filled_buffer(seed=0)
    state = trained_state(agent, buffer)
    meta = {"env_step": 300, "episodes": 8, "wall_time": 12.5}
    Checkpointer(tmp_path / "checkpoints", keep=2, save_buffer=True).save(300, state, buffer, meta)

    template = agent.init(jax.random.key(99))  # different values, same structure
    fresh = ReplayBuffer(200, FRAME, STACK, N, seed=123)
    restored, restored_meta = Checkpointer(tmp_path / "checkpoints", keep=2, save_buffer=True).restore(template, fresh)

    chex.assert_trees_all_equal(as_data(restored), as_data(state))  # every param, target, moment, counter, key
    chex.assert_trees_all_equal_dtypes(as_data(restored), as_data(state))
    assert {k: restored_meta[k] for k in meta} == meta
    saved = buffer.state_dict()
    assert saved["counters"]["in_episode"]  # saved mid-episode: the resumed run starts a new one, so
    expected = dict(saved["arrays"], has_transition=saved["arrays"]["has_transition"].copy())
    expected["has_transition"][(buffer.total - 1) % buffer.capacity] = False  # the cut transition is dropped
    for name, array in expected.items():
        np.testing.assert_array_equal(fresh.state_dict()["arrays"][name], array, err_msg=name)
    assert fresh.state_dict()["counters"] == dict(saved["counters"], in_episode=False)
    chex.assert_trees_all_equal(fresh.sample(16)._asdict(), buffer.sample(16)._asdict())  # same sampling stream
    # The restored state trains on exactly like the saved one.
    batch = buffer.sample(8)
    state_a, _ = agent.pure_update_step(restored, batch)
    state_b, _ = agent.pure_update_step(state, batch)
    chex.assert_trees_all_close(as_data(state_a), as_data(state_b), rtol=0, atol=0)


def test_small_checkpoint_without_buffer_and_keep_last_k(tmp_path):
    agent = make("dacan", EnvSpec((*FRAME, STACK), 3, N), DacanConfig.paper_critic(torso_features=32, actor_to_critic=32))
    buffer = filled_buffer(seed=1)
    state = trained_state(agent, buffer, updates=1)
    checkpointer = Checkpointer(tmp_path / "checkpoints", keep=2, save_buffer=False)
    for step in (100, 200, 300):
        checkpointer.save(step, state, buffer, {"env_step": step, "episodes": 0, "wall_time": 0.0})
    assert checkpoint_steps(tmp_path) == [200, 300]
    assert not (tmp_path / "checkpoints" / "300" / "buffer").exists()
    fresh = ReplayBuffer(200, FRAME, STACK, N, seed=5)
    restored, meta = checkpointer.restore(agent.init(jax.random.key(1)), fresh)
    assert meta["env_step"] == 300 and fresh.total == 0  # the buffer stays empty
    chex.assert_trees_all_equal(as_data(restored), as_data(state))


def test_an_unfinished_write_leaves_the_previous_checkpoint_restorable(tmp_path):
    agent = make("dacan", EnvSpec((*FRAME, STACK), 3, N), DacanConfig.paper_critic(torso_features=32, actor_to_critic=32))
    buffer = filled_buffer(seed=2)
    state = trained_state(agent, buffer, updates=1)
    Checkpointer(tmp_path / "checkpoints", keep=2, save_buffer=True).save(100, state, buffer, {"env_step": 100, "episodes": 0, "wall_time": 0.0})
    # What a process killed mid-write leaves: orbax writes into a temporary directory and renames
    # it only when every item is on disk.
    partial = tmp_path / "checkpoints" / "200.orbax-checkpoint-tmp-1234567"
    (partial / "state").mkdir(parents=True)
    (partial / "state" / "half_written").write_bytes(b"\0" * 100)
    assert checkpoint_steps(tmp_path) == [100]
    restored, meta = Checkpointer(tmp_path / "checkpoints", keep=2, save_buffer=True).restore(agent.init(jax.random.key(1)))
    assert meta["env_step"] == 100
    chex.assert_trees_all_equal(as_data(restored), as_data(state))


def _map_dicts(tree, fn):
    """``tree`` with ``fn`` applied to every dict in it (innermost last), NamedTuples and tuples kept."""
    if isinstance(tree, dict):
        return {k: _map_dicts(v, fn) for k, v in fn(dict(tree)).items()}
    if hasattr(tree, "_fields"):
        return type(tree)(*(_map_dicts(v, fn) for v in tree))
    if isinstance(tree, tuple):
        return tuple(_map_dicts(v, fn) for v in tree)
    return tree


def _old_layout(node, before: int):
    """The parameter layout before change ``before`` (1 or 3) of dacan_jax.migrate's docstring, from today's."""
    for name, child in list(node.items()):  # networks.Dense -> flax's nn.Dense
        if isinstance(child, dict) and "weight" in child:
            node[name] = {"kernel": np.swapaxes(child["weight"], -1, -2), **{k: v for k, v in child.items() if k != "weight"}}
    layer = node.get("actor_to_critic_layer")
    if isinstance(layer, dict) and "weight_features" in layer:
        kernel_features, kernel_actions = np.asarray(layer["weight_features"]).T, np.asarray(layer["weight_actions"]).T
        if before == 3:  # the two row blocks of flax's layout
            node["actor_to_critic_layer"] = {"kernel_features": kernel_features, "kernel_actions": kernel_actions,
                                             "bias": layer["bias"]}
            return node
        kernel = np.concatenate([kernel_features, kernel_actions])
        node.pop("actor_to_critic_layer")
        if "q_kernel" in node:  # Hybrid SAC: two vmapped heads
            width = node["q_kernel"].shape[1]
            node["heads"] = {"Dense_0": {"kernel": np.stack([kernel[:, :width], kernel[:, width:]]),
                                         "bias": np.asarray(layer["bias"]).reshape(2, width)},
                             "Dense_1": {"kernel": node.pop("q_kernel"), "bias": node.pop("q_bias")}}
        else:
            node["actor_to_critic_layer"] = {"kernel": kernel, "bias": layer["bias"]}
    return node


def test_checkpoints_of_the_earlier_parameter_layouts_restore_into_todays(tmp_path):
    import pytest

    from dacan_jax.agents import HybridSacConfig

    spec = EnvSpec((*FRAME, STACK), 3, N)
    small = dict(torso_features=32, actor_to_critic=16)
    for name, config in (("dacan", DacanConfig.paper_critic(**small)), ("hybrid_sac", HybridSacConfig(**small))):
        agent = make(name, spec, config)
        state = trained_state(agent, filled_buffer(seed=0))
        for before in (1, 3):
            old = _map_dicts(state, lambda node: _old_layout(node, before))
            assert jax.tree.structure(old) != jax.tree.structure(state)
            directory = tmp_path / f"{name}_{before}" / "checkpoints"
            Checkpointer(directory, keep=1, save_buffer=False).save(300, old, None, {"env_step": 300})
            restored, _ = Checkpointer(directory, keep=1, save_buffer=False).restore(agent.init(jax.random.key(99)))
            chex.assert_trees_all_equal(as_data(restored), as_data(state))  # params, targets and Adam moments

    # Another agent's checkpoint (DACAN's, into Hybrid SAC): an error that names the first leaf that differs.
    with pytest.raises(ValueError, match=r"^params/online/critic/params/actor_to_critic_layer/bias has shape \(16,\) in the checkpoint"):
        Checkpointer(tmp_path / "dacan_3" / "checkpoints", keep=1, save_buffer=False).restore(agent.init(jax.random.key(0)))


def test_a_ddqn_checkpoint_from_before_the_shared_field_names_restores(tmp_path):
    """DDQN's state called its optimizer state ``opt_state`` (dacan_jax.migrate, change 4)."""
    from typing import NamedTuple

    from dacan_jax.agents import DdqnConfig

    class OldDdqnState(NamedTuple):
        params: object
        opt_state: object
        step: object
        key: object

    spec = EnvSpec((*FRAME, STACK), 3, 0)
    agent = make("ddqn", spec, DdqnConfig(torso_features=32))
    state = agent.init(jax.random.key(3))
    state, _ = agent.update_step(state, filled_buffer(seed=0).sample(8))
    old = OldDdqnState(state.params, state.opt_states, state.step, state.key)
    directory = tmp_path / "checkpoints"
    Checkpointer(directory, keep=1, save_buffer=False).save(10, old, None, {"env_step": 10})
    restored, _ = Checkpointer(directory, keep=1, save_buffer=False).restore(agent.init(jax.random.key(99)))
    chex.assert_trees_all_equal(as_data(restored), as_data(state))

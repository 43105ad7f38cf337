"""The paper's baselines: each loss on a hand-computed case, update_step shapes and target updates,
the action mappings, and learning on the probe environments (DDQN discrete, DDPG continuous)."""

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from dacan_jax.agents import (
    DacanConfig,
    DdpgConfig,
    DdqnConfig,
    MaddpgConfig,
    NncConfig,
    make,
)
from dacan_jax.agents.action_maps import ButtonMapping, TurnTable
from dacan_jax.agents.ddpg import (
    ddpg_td_target,
    deterministic_policy_loss,
    squared_td_loss,
)
from dacan_jax.agents.ddqn import (
    double_q_target,
    epsilon_greedy,
    linear_epsilon,
    q_learning_loss,
)
from dacan_jax.agents.maddpg import maddpg_actor_loss
from dacan_jax.envs import (
    DoomEnvConfig,
    EnvSpec,
    HybridProbeEnv,
    doom_spec,
    spec_from_env,
)
from dacan_jax.loop import collect_and_learn, evaluate_greedy
from dacan_jax.noise import NoiseConfig
from dacan_jax.replay import Batch, ReplayBuffer

OBS_SHAPE = (36, 36, 2)
CORRIDOR = EnvSpec(OBS_SHAPE, 4, 1, ("NoOp", "Shoot", "WalkAndShoot", "Walk"), 10.0, (-8.0, -4.0, -2.0, 2.0, 4.0, 8.0))
SMALL = dict(torso_features=32)
AC_SMALL = dict(torso_features=32, actor_to_critic=32)
CONFIGS = {
    "ddqn": DdqnConfig(**SMALL, target_update_period=3),
    "ddpg": DdpgConfig(**AC_SMALL, tau=0.1),
    "maddpg": MaddpgConfig(**AC_SMALL, tau=0.1),
    "nnc": NncConfig(**AC_SMALL, tau=0.1, target_update_period=3),
}


def make_batch(agent, batch_size=8, seed=0):
    rng = np.random.default_rng(seed)
    k, m = agent.action_spec
    return Batch(
        obs=rng.integers(0, 256, (batch_size, *OBS_SHAPE), dtype=np.uint8),
        action_discrete=rng.integers(0, k, batch_size).astype(np.int32),
        action_continuous=rng.uniform(-1, 1, (batch_size, m)).astype(np.float32),
        reward=rng.normal(size=batch_size).astype(np.float32),
        terminated=(rng.uniform(size=batch_size) < 0.3).astype(np.float32),
        next_obs=rng.integers(0, 256, (batch_size, *OBS_SHAPE), dtype=np.uint8),
    )


# -- losses on hand-computed cases ------------------------------------------------------------------


def test_double_q_target_picks_with_online_and_evaluates_with_target():
    reward = jnp.array([1.0, 2.0])
    terminated = jnp.array([0.0, 1.0])
    q_next_online = jnp.array([[1.0, 5.0, 2.0], [0.0, 0.0, 9.0]])
    q_next_target = jnp.array([[10.0, 3.0, 0.0], [7.0, 7.0, 7.0]])
    y = double_q_target(reward, terminated, q_next_online, q_next_target, gamma=0.5)
    # Row 0: the online argmax is action 1, which the target values at 3 (its own max, 10, is not used).
    chex.assert_trees_all_close(y, jnp.array([1.0 + 0.5 * 3.0, 2.0]))  # row 1 is terminal
    chex.assert_trees_all_close(jax.jit(double_q_target, static_argnums=4)(reward, terminated, q_next_online,
                                                                           q_next_target, 0.5), y)


def test_q_learning_loss_at_the_taken_action():
    q = jnp.array([[1.0, 2.0], [3.0, -1.0]])
    loss = q_learning_loss(q, jnp.array([1, 0]), jnp.array([4.0, 0.0]))
    chex.assert_trees_all_close(loss, ((4.0 - 2.0) ** 2 + (0.0 - 3.0) ** 2) / 2)
    grad = jax.grad(lambda q: q_learning_loss(q, jnp.array([1, 0]), jnp.array([4.0, 0.0])))(q)
    chex.assert_trees_all_close(grad, jnp.array([[0.0, -2.0], [3.0, 0.0]]))  # only the taken actions


def test_linear_epsilon_and_epsilon_greedy():
    values = [float(linear_epsilon(jnp.array(s), 1.0, 0.1, 100)) for s in (0, 50, 100, 1000)]
    np.testing.assert_allclose(values, [1.0, 0.55, 0.1, 0.1], rtol=1e-6)
    q = jnp.array([0.0, 3.0, 1.0])
    keys = jax.random.split(jax.random.key(0), 2000)
    greedy = jax.vmap(lambda k: epsilon_greedy(k, q, 0.0))(keys)
    assert set(np.asarray(greedy).tolist()) == {1}
    uniform = np.asarray(jax.vmap(lambda k: epsilon_greedy(k, q, 1.0))(keys))
    np.testing.assert_allclose(np.bincount(uniform, minlength=3) / 2000, [1 / 3] * 3, atol=0.04)


def test_ddpg_losses():
    y = ddpg_td_target(jnp.array([1.0, 1.0]), jnp.array([0.0, 1.0]), jnp.array([2.0, 5.0]), gamma=0.9)
    chex.assert_trees_all_close(y, jnp.array([1.0 + 0.9 * 2.0, 1.0]))
    chex.assert_trees_all_close(squared_td_loss(jnp.array([1.0, 0.0]), jnp.array([3.0, 1.0])), (4.0 + 1.0) / 2)
    chex.assert_trees_all_close(deterministic_policy_loss(jnp.array([1.0, 3.0])), -2.0)
    chex.assert_trees_all_close(maddpg_actor_loss(jnp.array([[1.0, 3.0], [0.0, 4.0]])), -(2.0 + 2.0))


def test_maddpg_actor_gradient_holds_other_actions_at_the_buffer_values():
    """Actor j's loss depends on the stored a_{-j}, not on the other actors' outputs."""
    agent = make("maddpg", CORRIDOR, CONFIGS["maddpg"])
    state = agent.init(jax.random.key(0))
    batch = make_batch(agent)
    moved = batch._replace(action_continuous=batch.action_continuous.copy())
    moved.action_continuous[:, 1:] += 0.5  # change the stored actions of actors 1.. only
    _, m_a = agent.pure_update_step(state, batch)
    _, m_b = agent.pure_update_step(state, moved)
    assert abs(float(m_a["continuous_actor_loss"]) - float(m_b["continuous_actor_loss"])) > 1e-6


# -- the action mappings ----------------------------------------------------------------------------


def test_turn_table_union_and_product():
    union = TurnTable(CORRIDOR)
    assert len(union) == 4 + 6  # every discrete action without turning, each turn with NoOp
    assert union.names[:5] == ["NoOp", "Shoot", "WalkAndShoot", "Walk", "NoOp-8deg"]
    discrete, continuous = union.to_env_action(9, np.zeros(0))
    assert discrete == 0 and continuous.tolist() == [pytest.approx(0.8)]
    product = TurnTable(CORRIDOR._replace(turn_combine="product"))
    assert len(product) == 4 * 7
    center = doom_spec(DoomEnvConfig(scenario="defend_the_center", discretised_turn_step=0.1))
    table = TurnTable(center)
    assert len(table) == 2 + 200  # the paper's {-10, -9.9, .., 10} without 0, plus NoOp and Shoot
    np.testing.assert_allclose(table.continuous[2:, 0] * 10, np.r_[np.arange(-100, 0), np.arange(1, 101)] / 10, atol=1e-6)
    with pytest.raises(ValueError, match="env.discretised_turns or env.discretised_turn_step"):
        TurnTable(CORRIDOR._replace(discretised_turns=None))


def test_button_threshold_mapping():
    mapping = ButtonMapping(CORRIDOR.discrete_action_names, 4)
    assert mapping.buttons == ("ATTACK", "MOVE_FORWARD")
    names = CORRIDOR.discrete_action_names
    cases = {(-0.1, -0.5): "NoOp", (0.3, -0.5): "Shoot", (-0.3, 0.01): "Walk", (0.2, 0.9): "WalkAndShoot", (0.0, 0.0): "NoOp"}
    for values, name in cases.items():
        assert names[mapping.discrete_action(np.array(values))] == name, values
    discrete, continuous = mapping.to_env_action(0, np.array([0.5, 0.5, -0.25], np.float32))
    assert names[discrete] == "WalkAndShoot" and continuous.tolist() == [-0.25]
    with pytest.raises(ValueError, match="cannot express the buttons"):
        ButtonMapping(("NoOp", "Shoot", "Walk"), 3)  # Shoot and Walk together has no action
    # Run's MOVE_FORWARD and SPEED are pressed together by every action that presses either: one output
    run = ButtonMapping(("NoOp", "Shoot", "RunAndShoot", "Run"), 4)
    assert run.buttons == ("ATTACK", "MOVE_FORWARD+SPEED")
    names = ("NoOp", "Shoot", "RunAndShoot", "Run")
    for values, name in {(-0.1, -0.5): "NoOp", (0.3, -0.5): "Shoot", (-0.3, 0.01): "Run", (0.2, 0.9): "RunAndShoot"}.items():
        assert names[run.discrete_action(np.array(values))] == name
    with pytest.raises(ValueError, match=r"cannot express the buttons \['SPEED'\] pressed together"):
        ButtonMapping(("NoOp", "Walk", "Run", "Shoot"), 4)  # Walk and Run share MOVE_FORWARD: SPEED alone has no action


# -- update_step: shapes, dtypes, targets -----------------------------------------------------------


@pytest.mark.parametrize("name", sorted(CONFIGS))
def test_update_step_keeps_shapes_and_dtypes_and_jit_equals_no_jit(name):
    agent = make(name, CORRIDOR, CONFIGS[name])
    state = agent.init(jax.random.key(0))
    batch = make_batch(agent)
    expected, expected_metrics = agent.pure_update_step(state, batch)
    new_state, metrics = agent.update_step(agent.init(jax.random.key(0)), batch)
    chex.assert_trees_all_equal_shapes_and_dtypes(new_state, agent.init(jax.random.key(0)))
    # Adam's first step is lr * g / (|g| + eps), a sign wherever |g| >> eps and anything in [-lr, lr]
    # where |g| is near eps: float rounding (the jitted update, under agents.base.XLA_CPU_OPTIONS, does
    # not run the eager version's convolution algorithms) moves those steps by up to lr. So the check is
    # on what Adam saw, its moments ((1 - b1) g and (1 - b2) g^2) and the metrics, and on the params at a
    # tolerance of a tenth of a step.
    optimizer_states = [getattr(s, "opt_states", getattr(s, "opt_state", None)) for s in (new_state, expected)]
    chex.assert_trees_all_close(*optimizer_states, rtol=1e-4, atol=1e-8)
    np.testing.assert_allclose([float(metrics[k]) for k in sorted(metrics)],
                               [float(expected_metrics[k]) for k in sorted(metrics)], rtol=1e-4, atol=1e-6)
    lr = min(v for k, v in vars(agent.config).items() if k.endswith("learning_rate"))
    chex.assert_trees_all_close(new_state.params, expected.params, rtol=1e-5, atol=lr / 10)
    assert int(new_state.step) == 1
    assert all(np.isfinite(float(v)) for v in metrics.values())
    # The online networks moved.
    moved = jax.tree.map(lambda a, b: bool(jnp.any(a != b)), new_state.params.online, state.params.online)
    assert all(jax.tree.leaves(moved))


def test_the_trainers_jitted_init_has_the_bits_of_the_eager_one():
    agent = make("dacan", CORRIDOR, DacanConfig.paper_critic(**AC_SMALL))  # train.py and evaluate.py jit agent.init
    unwrap = lambda x: jax.random.key_data(x) if jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key) else x
    chex.assert_trees_all_equal(*(jax.tree.map(unwrap, init(jax.random.key(3))) for init in (jax.jit(agent.init), agent.init)))


def test_ddqn_target_is_a_hard_copy_every_period():
    agent = make("ddqn", CORRIDOR, CONFIGS["ddqn"])  # target_update_period=3
    state = agent.init(jax.random.key(0))
    initial_target = state.params.target
    for update in (1, 2):
        state, _ = agent.pure_update_step(state, make_batch(agent, seed=update))
        chex.assert_trees_all_equal(state.params.target, initial_target)  # frozen
    state, _ = agent.pure_update_step(state, make_batch(agent, seed=3))
    chex.assert_trees_all_equal(state.params.target, state.params.online)  # update 3: copied
    copied = state.params.target
    state, _ = agent.pure_update_step(state, make_batch(agent, seed=4))
    chex.assert_trees_all_equal(state.params.target, copied)


@pytest.mark.parametrize("name", ["ddpg", "maddpg"])
def test_polyak_targets(name):
    agent = make(name, CORRIDOR, CONFIGS[name])
    state = agent.init(jax.random.key(0))
    state, _ = agent.pure_update_step(state, make_batch(agent, seed=1))  # targets now differ from online
    old_target = state.params.target
    state, _ = agent.pure_update_step(state, make_batch(agent, seed=2))
    expected = jax.tree.map(lambda o, t: 0.1 * o + 0.9 * t, state.params.online, old_target)
    chex.assert_trees_all_close(state.params.target, expected, rtol=1e-5, atol=1e-7)


def test_nnc_targets_hard_for_its_ddqn_and_polyak_for_its_ddpg():
    agent = make("nnc", CORRIDOR, CONFIGS["nnc"])
    state = agent.init(jax.random.key(0))
    initial_q_target = state.params.target.q
    state, _ = agent.pure_update_step(state, make_batch(agent, seed=1))
    chex.assert_trees_all_equal(state.params.target.q, initial_q_target)
    old = state.params.target.actor_critic
    state, _ = agent.pure_update_step(state, make_batch(agent, seed=2))
    expected = jax.tree.map(lambda o, t: 0.1 * o + 0.9 * t, state.params.online.actor_critic, old)
    chex.assert_trees_all_close(state.params.target.actor_critic, expected, rtol=1e-5, atol=1e-7)
    state, _ = agent.pure_update_step(state, make_batch(agent, seed=3))
    chex.assert_trees_all_equal(state.params.target.q, state.params.online.q)  # update 3: copied


def test_ddpg_pairs_are_independent():
    """Pair j's update depends only on pair j's params and action column: changing pair 0 leaves the others."""
    agent = make("ddpg", CORRIDOR, CONFIGS["ddpg"])
    state = agent.init(jax.random.key(0))
    chex.assert_tree_shape_prefix(state.params.online, (3,))  # 2 buttons + 1 turn, stacked
    batch = make_batch(agent)
    perturbed = state._replace(params=state.params._replace(
        online=jax.tree.map(lambda x: x.at[0].multiply(1.5), state.params.online)))
    a, _ = agent.pure_update_step(state, batch)
    b, _ = agent.pure_update_step(perturbed, batch)
    others = lambda s: jax.tree.map(lambda x: x[1:], s.params)  # noqa: E731
    chex.assert_trees_all_close(others(a), others(b), rtol=1e-6, atol=1e-7)
    assert not np.allclose(np.asarray(jax.tree.leaves(a.params.online)[0][0]),
                           np.asarray(jax.tree.leaves(b.params.online)[0][0]))


@pytest.mark.parametrize("name", sorted(CONFIGS))
def test_act_returns_the_agents_own_action_and_a_valid_env_action(name):
    agent = make(name, CORRIDOR, CONFIGS[name])
    state = agent.init(jax.random.key(0))
    obs = make_batch(agent).obs[0]
    noise_state = agent.init_noise(jax.random.key(1))
    for explore in (True, False):
        action, noise_state = agent.act(state, obs, noise_state, jax.random.key(2), explore)
        k, m = agent.action_spec
        assert 0 <= int(action.discrete) < k and action.continuous.shape == (m,)
        discrete, continuous = agent.to_env_action(int(action.discrete), np.asarray(action.continuous))
        assert 0 <= discrete < 4 and continuous.shape == (1,) and np.all(np.abs(continuous) <= 1)


# -- learning on the probes -------------------------------------------------------------------------


def solve_probe(agent_name, config, env, steps=2000, seed=1):
    agent = make(agent_name, spec_from_env(env), config)
    buffer = ReplayBuffer(5000, env.observation_space.shape[:2], 1, agent.action_spec.num_continuous, seed=seed)
    result = collect_and_learn(env, agent, agent.init(jax.random.key(seed)), buffer, seed,
                               total_steps=steps, learning_starts=200, train_freq=1, batch_size=64)
    return evaluate_greedy(env, agent, result.state, episodes=200).mean()


def test_ddqn_solves_the_discrete_probe():
    env = HybridProbeEnv(num_discrete=4, num_continuous=0)
    config = DdqnConfig(learning_rate=1e-3, torso_features=64, target_update_period=50, epsilon_decay_updates=800)
    greedy = solve_probe("ddqn", config, env, steps=1500)
    print(f"DDQN greedy return on the discrete probe: {greedy:.3f} (random 0.25, optimum 1)")
    assert greedy >= 0.95


def test_ddpg_solves_the_continuous_probe():
    env = HybridProbeEnv(num_discrete=1, num_continuous=1)
    config = DdpgConfig(tau=0.01, critic_learning_rate=1e-3, actor_learning_rate=1e-3, torso_features=64,
                        actor_to_critic=64, noise=NoiseConfig("gaussian", scale=0.3))
    greedy = solve_probe("ddpg", config, env)
    print(f"DDPG greedy return on the continuous probe: {greedy:.3f} (random about 0.42, optimum 1)")
    assert greedy >= 0.85


def test_ddpg_unrolled_and_vmapped_pairs_give_the_same_update():
    batch = make_batch(make("ddpg", CORRIDOR, CONFIGS["ddpg"]))
    results = []
    for mode in ("vmap", "unroll"):
        agent = make("ddpg", CORRIDOR, DdpgConfig(**AC_SMALL, tau=0.1, stacked_apply=mode))
        state = agent.init(jax.random.key(0))
        new_state, metrics = agent.update_step(state, batch)
        action, _ = agent.act(new_state, batch.obs[0], agent.init_noise(jax.random.key(1)), jax.random.key(2), False)
        results.append((new_state.params, metrics, action))
    chex.assert_trees_all_close(results[0], results[1], rtol=1e-5, atol=1e-6)

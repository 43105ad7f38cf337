"""Platform and any gymnasium hybrid-action environment: the adapter, the MLP torso, P-DQN and MP-DQN,
through the library and through the real command line on the real Platform environment."""

import json
import subprocess
import sys

import gymnasium as gym
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from dacan_jax.agents import DacanConfig, MpdqnConfig, PdqnConfig, make
from dacan_jax.agents import dacan as dacan_module
from dacan_jax.agents.pdqn import block_masks, inverting_gradients
from dacan_jax.checkpointing import checkpoint_steps
from dacan_jax.config import compose
from dacan_jax.envs.gymnasium_env import HybridActionAdapter, UnsupportedSpace, make_gymnasium
from dacan_jax.loop import collect_and_learn, evaluate_greedy
from dacan_jax.networks import BaseNetwork, HybridNetworks
from dacan_jax.replay import VectorReplayBuffer
from dacan_jax.types import EnvSpec

PLATFORM = "dacan_jax/Platform-v0"  # experiment=platform's: dacan_jax.envs.platform
REFERENCE_PLATFORM = "gym_platform:Platform-v0"  # the hybrid-platform package's, which it reproduces
# MP-DQN's starting parameters on Platform, as experiment=platform composes them (experiment_agent/platform_mpdqn.yaml)
PLATFORM_START = tuple(compose(["experiment=platform", "agent=mpdqn"]).agent.initial_parameters)


def run_cli(module, *args, timeout=300):
    return subprocess.run([sys.executable, "-m", f"dacan_jax.{module}", *args], capture_output=True, text=True, timeout=timeout)


class Recorder(gym.Env):
    """Records the action it is given; its spaces are the test's."""

    def __init__(self, action_space, observation_space):
        self.action_space, self.observation_space = action_space, observation_space
        self.received = None

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return self.observation_space.sample(), {}

    def step(self, action):
        self.received = action
        return self.observation_space.sample(), 0.0, True, False, {}


def blocked_recorder():
    actions = gym.spaces.Tuple((gym.spaces.Discrete(3), gym.spaces.Tuple((
        gym.spaces.Box(0.0, 30.0, (1,)), gym.spaces.Box(-2.0, 2.0, (2,)), gym.spaces.Box(10.0, 20.0, (1,))))))
    observations = gym.spaces.Tuple((gym.spaces.Box(-5.0, 5.0, (3,)), gym.spaces.Discrete(7)))
    return Recorder(actions, observations)


def test_the_adapter_scales_each_block_to_its_bounds_and_back_and_the_chosen_block_reaches_the_env():
    env = HybridActionAdapter(blocked_recorder(), "recorder")
    assert (env.num_discrete, env.num_continuous) == (3, 4)
    assert env.parameter_blocks == ((0,), (1, 2), (3,))
    assert env.spec_for_agents() == EnvSpec((3,), 3, 4, parameter_blocks=((0,), (1, 2), (3,)))
    assert env.dropped == ["1: Discrete(7)"]  # the Tuple's Discrete part is dropped, its Box kept
    np.testing.assert_allclose(env.to_bounds(np.array([-1.0, 0.0, 1.0, 0.5])), [0.0, 0.0, 2.0, 17.5])
    params = np.array([7.5, -1.0, 0.4, 12.0])
    np.testing.assert_allclose(env.to_bounds(env.from_bounds(params)), params, rtol=1e-6)
    np.testing.assert_allclose(env.to_bounds(np.array([-3.0, 9.0, 0.0, 0.0]))[:2], [0.0, 2.0])  # clipped to [-1, 1]

    obs, _ = env.reset(seed=0)
    assert obs.dtype == np.float32 and obs.shape == (3,) and np.all(np.abs(obs) <= 1.0)
    env.step((1, np.array([0.0, 0.5, -0.5, 0.0], np.float32)))
    discrete, blocks = env.env.received
    assert discrete == 1 and len(blocks) == 3
    np.testing.assert_allclose(blocks[1], [1.0, -1.0])  # action 1's block, in its own bounds
    assert blocks[1].shape == (2,) and blocks[0].shape == (1,)


def test_platform_through_the_adapter():
    env = make_gymnasium(PLATFORM, seed=3)
    assert env.spec_for_agents() == EnvSpec((9,), 3, 3, parameter_blocks=((0,), (1,), (2,)))
    np.testing.assert_allclose(env.to_bounds(np.array(PLATFORM_START)), [3.0, 10.0, 400.0], atol=0.01)
    obs, _ = env.reset()
    assert obs.shape == (9,) and obs.dtype == np.float32
    total, done = 0.0, False
    while not done:
        obs, reward, terminated, truncated, _ = env.step((0, np.array(PLATFORM_START, np.float32)))
        total, done = total + reward, terminated or truncated
    assert 0.0 <= total <= 1.0


def platform_trajectory(env_id, seed, steps):
    """Every observation, reward and end of ``env_id`` under ``steps`` random actions (5% of them with
    parameters outside the bounds, which both clip), resetting at each end and reseeding half-way."""
    env = gym.make(env_id, disable_env_checker=True)
    rng = np.random.default_rng(seed)
    highs = (30.0, 720.0, 430.0)
    (state, substeps), _ = env.reset(seed=seed)
    seen = [(state, substeps)]
    for step in range(steps):
        wide = rng.random() < 0.05
        parameters = tuple(np.array([rng.uniform(-50, h + 100) if wide else rng.uniform(0, h)], np.float32) for h in highs)
        (state, substeps), reward, terminated, truncated, _ = env.step((int(rng.integers(3)), parameters))
        seen.append((state, substeps, reward, terminated, truncated))
        if terminated or truncated:
            (state, substeps), _ = env.reset(seed=seed + 1 if step == steps // 2 else None)
            seen.append((state, substeps))
    env.close()
    return seen


@pytest.mark.parametrize("seed", [0, 7])
def test_the_projects_platform_is_the_reference_transition_for_transition(seed):
    """dacan_jax/Platform-v0 against hybrid-platform's Platform-v0: the same spaces and time limit, and, for a
    seed and a sequence of actions, bitwise the same features, sub-step counts, rewards and ends."""
    ours, reference = gym.make(PLATFORM), gym.make(REFERENCE_PLATFORM)
    assert str(ours.action_space) == str(reference.action_space)
    assert str(ours.observation_space) == str(reference.observation_space)
    assert gym.spec(PLATFORM).max_episode_steps == gym.spec("Platform-v0").max_episode_steps == 200
    a, b = platform_trajectory(PLATFORM, seed, 1500), platform_trajectory(REFERENCE_PLATFORM, seed, 1500)
    assert len(a) == len(b) and sum(len(t) == 2 for t in a) > 300  # hundreds of episodes
    for i, (x, y) in enumerate(zip(a, b)):
        assert len(x) == len(y) and x[0].dtype == y[0].dtype == np.float32, i
        assert np.array_equal(x[0], y[0]) and x[1:] == y[1:], (i, x, y)


@pytest.mark.parametrize("space, message", [
    (gym.spaces.Box(-1.0, 1.0, (2,)), "is not hybrid"),
    (gym.spaces.Tuple((gym.spaces.Discrete(2), gym.spaces.Discrete(3))), "neither a Box nor a Tuple of Boxes"),
    (gym.spaces.Tuple((gym.spaces.Discrete(2), gym.spaces.Tuple((gym.spaces.Box(0, 1, (1,)),)))), "1 parameter blocks for 2"),
    (gym.spaces.Tuple((gym.spaces.Discrete(2), gym.spaces.Box(-np.inf, np.inf, (1,)))), "has an infinite bound"),
])
def test_a_space_the_adapter_cannot_use_is_refused_in_one_line_naming_it(space, message):
    with pytest.raises(UnsupportedSpace, match=message) as error:
        HybridActionAdapter(Recorder(space, gym.spaces.Box(0, 1, (2,))), "bad")
    assert "\n" not in str(error.value) and str(error.value).startswith("bad: ")


def test_the_torso_is_an_mlp_on_state_vectors_and_the_papers_convolutions_on_frames():
    vector = BaseNetwork(32, vector_layers=2)
    params = vector.init(jax.random.key(0), jnp.zeros((1, 9)))
    assert vector.apply(params, jnp.ones((5, 9))).shape == (5, 32)
    assert sorted(params["params"]) == ["Dense_0", "Dense_1"]
    assert params["params"]["Dense_0"]["weight"].shape == (32, 9)
    frames = BaseNetwork(32).init(jax.random.key(0), jnp.zeros((1, 84, 84, 4), jnp.uint8))
    assert "Conv_0" in frames["params"]
    networks = HybridNetworks(3, 3, torso_features=16, actor_to_critic=16, critic_trunk=8, critic_heads=2)
    hybrid = networks.init(jax.random.key(1), (9,))
    features = networks.features(hybrid.critic, jnp.ones((4, 9)))
    assert features.shape == (4, 16)
    assert networks.q_values(hybrid.critic, features, jnp.zeros((4, 3))).shape == (2, 4, 3)


def test_inverting_gradients_slow_the_parameters_near_their_bounds():
    x = jnp.array([0.5, 0.5, -0.9, -0.9])
    cotangent = jnp.array([-1.0, 1.0, -1.0, 1.0])  # dJ/dx < 0: descent raises x; > 0: lowers it
    _, vjp = jax.vjp(inverting_gradients, x)
    np.testing.assert_allclose(vjp(cotangent)[0], [-0.25, 0.75, -0.95, 0.05], rtol=1e-6)


@pytest.mark.parametrize("multipass", [True, False])
def test_mpdqn_q_of_an_action_ignores_the_other_actions_parameters_and_pdqn_does_not(multipass):
    """The difference the MP-DQN paper is about: move only the parameters of actions 1 and 2, and
    MP-DQN's Q of action 0 stays where it was; P-DQN's moves."""
    spec = EnvSpec((9,), 3, 3, parameter_blocks=((0,), (1,), (2,)))
    config = (MpdqnConfig if multipass else PdqnConfig)(torso_features=16, actor_to_critic=16, parameter_features=16)
    agent = make("mpdqn" if multipass else "pdqn", spec, config)
    state = agent.init(jax.random.key(0))
    q_values = agent.networks["q_values"]
    obs = jax.random.normal(jax.random.key(1), (8, 9))
    x = jax.random.uniform(jax.random.key(2), (8, 3), minval=-1, maxval=1)
    moved = x.at[:, 1:].set(-x[:, 1:])
    q, q_moved = q_values(state.params.online.q, obs, x), q_values(state.params.online.q, obs, moved)
    if multipass:
        np.testing.assert_allclose(q[:, 0], q_moved[:, 0], rtol=1e-6, atol=1e-7)
        assert not np.allclose(q[:, 1], q_moved[:, 1])
    else:
        assert np.max(np.abs(q[:, 0] - q_moved[:, 0])) > 1e-4
    np.testing.assert_array_equal(block_masks(spec.parameter_blocks, 3, 3), np.eye(3))


@pytest.mark.parametrize("multipass", [True, False])
def test_dacans_multipass_critic_reads_only_the_actions_own_block_and_trains_every_block(multipass):
    """``agent.multipass``: Q(s, a_c)[k] ignores the other actions' parameters (DACAN's one-pass critic does not),
    and the continuous actors' objective sums Q over the discrete actions, so that every block gets a gradient:
    with the max, only the best action's block would."""
    spec = EnvSpec(obs_shape=(9,), num_discrete=3, num_continuous=3, parameter_blocks=((0,), (1,), (2,)))
    config = DacanConfig(torso_features=32, actor_to_critic=32, multipass=multipass)
    networks = dacan_module.make_networks(spec, config)
    params = networks.init(jax.random.key(0), spec.obs_shape)
    q_fn = dacan_module.critic_q_function(networks, config, spec.parameter_blocks)
    obs = jax.random.normal(jax.random.key(1), (8, 9))
    projected = networks.project(params.critic, networks.features(params.critic, obs))
    x = jax.random.uniform(jax.random.key(2), (8, 3), minval=-1, maxval=1)
    moved = x.at[:, 1:].set(-x[:, 1:])
    q, q_moved = q_fn(params.critic, projected, x), q_fn(params.critic, projected, moved)
    assert q.shape == (2, 8, 3)  # the default's two heads
    if multipass:
        np.testing.assert_allclose(q[..., 0], q_moved[..., 0], rtol=1e-6, atol=1e-7)
        assert not np.allclose(q[..., 1], q_moved[..., 1])
    else:
        assert np.max(np.abs(q[..., 0] - q_moved[..., 0])) > 1e-4

    def objective(actions):
        q_mixed = jnp.min(q_fn(params.critic, projected, actions), axis=0)[None]  # one actor: (1, B, k)
        loss = dacan_module.multipass_continuous_actor_loss if multipass else dacan_module.continuous_actor_loss
        return loss(q_mixed)

    grad = jax.grad(objective)(x)
    best = jnp.argmax(jnp.min(q, axis=0), axis=-1)
    not_best = np.asarray(jax.nn.one_hot(best, 3) == 0)
    if multipass:  # every block is trained, the best action's and the others'
        assert np.all(np.abs(np.asarray(grad)) > 0)
    else:  # the max: only the best action's Q, and it reads every block (P-DQN's false gradients)
        assert np.any(np.abs(np.asarray(grad))[not_best] > 0)
    assert dacan_module.multipass_continuous_actor_loss(jnp.ones((2, 4, 3))) == -6.0  # sum_j -mean_i sum_k 1


def test_mpdqn_learns_platform_past_anything_a_random_policy_scores():
    """MP-DQN with the experiment's settings, 4,000 agent steps (about 1,000 episodes): a random policy
    returns ~0.15 on Platform; the floor is 0.5 over 50 greedy episodes."""
    env = make_gymnasium(PLATFORM, seed=0)
    config = MpdqnConfig(initial_parameters=PLATFORM_START)
    agent = make("mpdqn", env.spec_for_agents(), config)
    buffer = VectorReplayBuffer(10_000, (9,), 3, seed=0)
    result = collect_and_learn(env, agent, agent.init(jax.random.key(0)), buffer, 0, total_steps=4000,
                               learning_starts=500, train_freq=1, batch_size=128)
    greedy = evaluate_greedy(env, agent, result.state, episodes=50)
    rng, random_returns = np.random.default_rng(0), []
    for episode in range(50):
        env.reset(seed=100 + episode)
        done, total = False, 0.0
        while not done:
            _, reward, terminated, truncated, _ = env.step((int(rng.integers(3)), rng.uniform(-1, 1, 3)))
            total, done = total + reward, terminated or truncated
        random_returns.append(total)
    print(f"MP-DQN on Platform, 4,000 steps: greedy {greedy.mean():.3f}, random {np.mean(random_returns):.3f}")
    assert np.mean(random_returns) < 0.3
    assert greedy.mean() >= 0.5


@pytest.mark.parametrize("agent", ["pdqn", "mpdqn"])
def test_each_new_agent_trains_through_the_cli_checkpoints_resumes_and_evaluates(tmp_path, agent):
    run_dir = tmp_path / "run"
    small = ["train.learning_starts=100", "checkpoint.every_steps=150", "train.batch_size=32"]
    result = run_cli("train", "experiment=platform", f"agent={agent}", "train.total_episodes=60", *small, f"hydra.run.dir={run_dir}")
    assert result.returncode == 0, result.stderr[-2000:]
    assert "done:" in result.stdout and "60 episodes" in result.stdout
    first = checkpoint_steps(run_dir)[-1]
    result = run_cli("train", f"resume={run_dir}", "train.total_episodes=90")
    assert result.returncode == 0, result.stderr[-2000:]
    assert f"resuming {run_dir} from checkpoint step {first}" in result.stdout and "90 episodes" in result.stdout
    assert checkpoint_steps(run_dir)[-1] > first
    result = run_cli("evaluate", f"run={run_dir}", "episodes=5")
    assert result.returncode == 0, result.stderr[-2000:]
    report = json.loads(next((run_dir / "evaluation").glob("step_*.json")).read_text())
    assert report["episodes"] == 5 and all(0.0 <= e["return"] <= 1.0 for e in report["per_episode"])
    if agent == "pdqn":  # Doom's skill levels are ViZDoom's: one line, exit 2, for one agent (the check is the env's)
        result = run_cli("evaluate", f"run={run_dir}", "doom_skill=3")
        lines = [line for line in result.stderr.splitlines() if line.strip()]
        assert result.returncode == 2 and lines == [f"error: doom_skill=3: {run_dir} plays 'dacan_jax/Platform-v0', "
                                                    f"not a ViZDoom scenario"], result.stderr[-1500:]


@pytest.mark.parametrize("multipass", [False, True])
def test_dacan_trains_on_platform_through_the_cli(tmp_path, multipass):
    run_dir = tmp_path / "run"
    result = run_cli("train", "experiment=platform", "agent=dacan", "train.total_episodes=40", "train.learning_starts=50",
                     "train.batch_size=32", f"agent.multipass={str(multipass).lower()}", f"hydra.run.dir={run_dir}")
    assert result.returncode == 0, result.stderr[-2000:]
    assert "training dacan on dacan_jax/Platform-v0" in result.stdout and "40 episodes" in result.stdout
    assert f"multipass: {str(multipass).lower()}" in (run_dir / ".hydra" / "config.yaml").read_text()


def test_a_tuple_discrete_box_environment_that_is_not_platform_trains_through_the_gymnasium_experiment(tmp_path):
    """The project's probe (Tuple(Discrete(3), Box(1)), frames flattened to a 36-number state) under its
    gymnasium id, through ``experiment=gymnasium``."""
    run_dir = tmp_path / "run"
    result = run_cli("train", "experiment=gymnasium", "env.id=dacan_jax/HybridProbe-v0", "agent=hybrid_sac",
                     "train.total_steps=400", "train.learning_starts=100", f"hydra.run.dir={run_dir}")
    assert result.returncode == 0, result.stderr[-2000:]
    assert "training hybrid_sac on dacan_jax/HybridProbe-v0" in result.stdout and checkpoint_steps(run_dir) == [400]


@pytest.mark.parametrize("args, message", [
    (["experiment=gymnasium", "env.id=CartPole-v1"], "CartPole-v1: action space Discrete(2) is not hybrid"),
    (["experiment=gymnasium", "env.id=NoSuchEnv-v0"], "env.id='NoSuchEnv-v0' is not a registered gymnasium id"),
    (["experiment=gymnasium"], "env.id is empty; give a registered gymnasium id"),
    (["experiment=platform", "agent=ddqn"], "agent=ddqn maps its actions onto ViZDoom's buttons"),
    (["experiment=platform", "agent=mpdqn", "agent.initial_parameters=[0.1]"], "initial_parameters has 1 values for 3"),
    (["experiment=platform", "agent=pdqn", "agent.parameter_tau=0"], "parameter_tau=0.0; it must lie in (0, 1]"),
    (["experiment=platform", "env.kill_reward=1"], "env.kill_reward=1.0 needs ViZDoom's kill count"),
    (["experiment=platform", "env.damage_penalty=1"], "env.damage_penalty=1.0 needs ViZDoom's health"),
])
def test_bad_gymnasium_input_is_one_line_exit_2(tmp_path, args, message):
    result = run_cli("train", *args, f"hydra.run.dir={tmp_path / 'run'}", timeout=120)
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert result.returncode == 2 and len(lines) == 1 and message in lines[0], result.stderr[-1500:]


def test_a_gymnasium_run_is_not_checked_against_vizdooms_options():
    """ViZDoom's scenario, buttons and frame options do not apply to a gymnasium environment, and validating
    them would need the engine's scenario list; the gymnasium checks still run."""
    from dacan_jax.config import validate

    validate(compose(["experiment=platform", "agent=mpdqn", "env.scenario=no_such_wad", "env.num_continuous=7"]))
    with pytest.raises(ValueError, match="env.num_envs=2; a gymnasium environment runs one at a time"):
        validate(compose(["experiment=platform", "agent=mpdqn", "env.num_envs=2"]))


def test_the_projects_platform_renders_the_course_for_videos():
    env = gym.make(PLATFORM, render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (300, 1035, 3) and frame.dtype == np.uint8
    player = np.all(frame == (40, 80, 220), axis=-1)
    columns = np.flatnonzero(player.any(axis=0))
    assert columns.min() == 0 and columns.max() == 19  # the player, 20 units wide, at the course's left end
    assert gym.make(PLATFORM).unwrapped.render() is None
    from dacan_jax.envs.platform import PlatformEnv

    with pytest.raises(ValueError, match="render_mode='ansi'"):
        PlatformEnv(render_mode="ansi")

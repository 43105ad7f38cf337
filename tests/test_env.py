"""The hybrid environment on the real ViZDoom engine (headless)."""

import gc

import numpy as np
import psutil
import pytest

from dacan_jax.envs import (
    DiscretisedTurnEnv,
    DoomEnvConfig,
    HybridDoomEnv,
    available_scenarios,
    doom_spec,
    spec_from_env,
)


def engine_processes():
    return [p for p in psutil.Process().children(recursive=True) if p.name().startswith("vizdoom")]


@pytest.fixture
def make_env():
    envs = []

    def make(**kwargs):
        env = HybridDoomEnv(DoomEnvConfig(**kwargs))
        envs.append(env)
        return env

    yield make
    for env in envs:
        env.close()


def angle_change(before, after):
    """Signed change of the ANGLE variable in (-180, 180]: positive is a left (counter-clockwise) turn."""
    return (after - before + 180.0) % 360.0 - 180.0


@pytest.mark.parametrize(
    "scenario, actions", [("defend_the_center", ("NoOp", "Shoot")), ("deadly_corridor", ("NoOp", "Shoot", "WalkAndShoot", "Walk"))]
)
def test_reset_step_shapes_dtypes_and_info(make_env, scenario, actions):
    env = make_env(scenario=scenario)
    assert env.discrete_action_names == actions
    assert env.action_space.spaces[0].n == len(actions)
    assert env.action_space.spaces[1].shape == (1,) and env.action_space.spaces[1].dtype == np.float32
    spec = spec_from_env(env)
    assert spec[:5] == ((80, 80, 4), len(actions), 1, actions, 10.0)
    assert spec == doom_spec(env.config)  # the same spec without starting an engine
    obs, info = env.reset(seed=0)
    assert obs.shape == (80, 80, 4) and obs.dtype == np.uint8
    assert env.observation_space.contains(obs)
    for frame in range(1, 4):  # the stack is padded with the first frame at reset
        np.testing.assert_array_equal(obs[..., frame], obs[..., 0])
    assert obs.std() > 1.0  # a real picture, not a blank frame
    assert {"kills", "health", "ammo"} <= set(info) and info["health"] == 100.0
    next_obs, reward, terminated, truncated, info = env.step((1, np.array([0.5], np.float32)))
    assert next_obs.shape == (80, 80, 4) and next_obs.dtype == np.uint8
    np.testing.assert_array_equal(next_obs[..., :3], obs[..., 1:])  # the stack shifts by one frame
    assert isinstance(reward, float) and terminated is False and truncated is False
    assert info["ammo"] < 26 + 26 or scenario == "deadly_corridor"


@pytest.mark.parametrize("max_turn, frame_skip, a_c", [(10.0, 4, 1.0), (10.0, 4, -0.5), (5.0, 2, 1.0)])
def test_one_step_turns_by_the_configured_degrees_times_frame_skip(make_env, max_turn, frame_skip, a_c):
    env = make_env(scenario="defend_the_center", max_turn_degrees=max_turn, frame_skip=frame_skip)
    env.reset(seed=0)
    for _ in range(2):  # let the player settle after spawning
        _, _, _, _, info = env.step((0, np.zeros(1, np.float32)))
    before = info["angle"]
    _, _, _, _, info = env.step((0, np.array([a_c], np.float32)))
    # The delta applies on every skipped tic, and a positive value turns right (ANGLE decreases).
    assert angle_change(before, info["angle"]) == pytest.approx(-a_c * max_turn * frame_skip, abs=0.05)


def test_second_continuous_action_looks_up_and_down(make_env):
    env = make_env(scenario="defend_the_center", num_continuous=2)
    assert env.action_space.spaces[1].shape == (2,)
    _, info = env.reset(seed=0)
    for _ in range(2):
        _, _, _, _, info = env.step((0, np.zeros(2, np.float32)))
    before_angle, before_pitch = info["angle"], info["pitch"]
    _, _, _, _, info = env.step((0, np.array([0.0, -0.25], np.float32)))
    assert angle_change(before_angle, info["angle"]) == pytest.approx(0.0, abs=0.05)
    assert abs(info["pitch"] - before_pitch) == pytest.approx(0.25 * 10.0 * 4, abs=0.05)


MOVES = ("TURN_LEFT_RIGHT_DELTA", "MOVE_FORWARD_BACKWARD_DELTA", "MOVE_LEFT_RIGHT_DELTA")


@pytest.mark.parametrize("action, forward, rightward", [((0.0, 1.0, 0.0), 1, 0), ((0.0, -1.0, 0.0), -1, 0),
                                                        ((0.0, 0.0, 1.0), 0, 1), ((0.0, 0.0, -1.0), 0, -1)])
def test_continuous_walk_and_strafe_move_the_player_along_and_across_its_heading(make_env, action, forward, rightward):
    """n = 3 (turn, walk, strafe), read from the engine's POSITION_X/Y: a positive walk moves the player
    forward along its heading (ANGLE), a positive strafe to its right, and neither moves it the other way."""
    env = make_env(scenario="deadly_corridor", discrete_actions=("NoOp", "Shoot"), num_continuous=3, continuous_buttons=MOVES)
    assert env.action_space.spaces[1].shape == (3,)
    env.reset(seed=0)
    for _ in range(2):
        _, _, _, _, info = env.step((0, np.zeros(3, np.float32)))
    heading = np.deg2rad(info["angle"])
    ahead, right = np.array([np.cos(heading), np.sin(heading)]), np.array([np.sin(heading), -np.cos(heading)])
    before = np.array([info["position_x"], info["position_y"]])
    _, _, _, _, info = env.step((0, np.array(action, np.float32)))
    moved = np.array([info["position_x"], info["position_y"]]) - before
    assert moved @ ahead == pytest.approx(forward * abs(moved @ ahead), abs=1e-3) and abs(moved @ ahead) > 2 * abs(forward) - 1
    assert moved @ right == pytest.approx(rightward * abs(moved @ right), abs=1e-3) and abs(moved @ right) > 2 * abs(rightward) - 1
    assert np.linalg.norm(moved) > 2.0  # a full walk or strafe covers ~7 units in 4 tics from standing
    assert angle_change(np.rad2deg(heading), info["angle"]) == pytest.approx(0.0, abs=0.05)


def test_discrete_running_sidesteps_move_the_player_across_its_heading_and_fire(make_env):
    """RunLeftAndShoot and RunRightAndShoot beside a continuous turn and walk (n = 2), read from POSITION_X/Y and
    AMMO: in 3 agent steps from the start each sidesteps to its own side by the same distance (the corridor's start
    stops it at ~16 units), not along the heading, where Shoot stands still; all three fire (the pistol's first shot
    leaves after the weapon is raised, within 6 steps)."""
    env = make_env(scenario="deadly_corridor", discrete_actions=("Shoot", "RunLeftAndShoot", "RunRightAndShoot"),
                   num_continuous=2, continuous_buttons=MOVES[:2])
    sideways = {}
    for action, name in enumerate(env.discrete_action_names):
        _, info = env.reset(seed=0)
        heading = np.deg2rad(info["angle"])
        ahead, right = np.array([np.cos(heading), np.sin(heading)]), np.array([np.sin(heading), -np.cos(heading)])
        before, ammo = np.array([info["position_x"], info["position_y"]]), info["ammo"]
        for _ in range(3):
            _, _, _, _, info = env.step((action, np.zeros(2, np.float32)))
        moved = np.array([info["position_x"], info["position_y"]]) - before
        assert abs(moved @ ahead) < 1e-3, (name, moved)
        sideways[name] = moved @ right
        for _ in range(3):
            _, _, _, _, info = env.step((action, np.zeros(2, np.float32)))
        assert info["ammo"] < ammo, (name, ammo, info["ammo"])
    assert sideways["Shoot"] == pytest.approx(0.0, abs=1e-3)
    assert sideways["RunRightAndShoot"] > 10.0
    assert sideways["RunLeftAndShoot"] == pytest.approx(-sideways["RunRightAndShoot"], rel=0.02)


def test_run_covers_twice_the_distance_of_walk_on_the_real_engine(make_env):
    """Run (MOVE_FORWARD with SPEED) against Walk, the same seed and 6 agent steps straight down Deadly Corridor,
    read from POSITION_X: Doom's running speed is twice its walking speed, and RunAndShoot moves as Run."""
    env = make_env(scenario="deadly_corridor", discrete_actions=("Walk", "Run", "RunAndShoot"))
    gained = {}
    for action, name in enumerate(env.discrete_action_names):
        _, info = env.reset(seed=3)
        start = info["position_x"]
        for _ in range(6):
            _, _, terminated, truncated, info = env.step((action, np.zeros(1, np.float32)))
            assert not (terminated or truncated)
        gained[name] = info["position_x"] - start
    assert gained["Walk"] > 50.0
    assert gained["Run"] == pytest.approx(2 * gained["Walk"], rel=0.05)
    assert gained["RunAndShoot"] == pytest.approx(gained["Run"], abs=1e-3)


def test_a_continuous_walk_of_50_a_tic_is_doom_running_speed_and_its_cap(make_env):
    """n = 3 with max_move_forward_backward at 25 (the default), 50 and 100, a full forward action for 6 agent steps
    from the same seed, against the discrete Run, read from POSITION_X: 25 walks, 50 covers Run's distance (the
    setting of a continuous run), and the engine caps anything above 50 there."""
    gained = {}
    for maximum in (25.0, 50.0, 100.0):
        env = make_env(scenario="deadly_corridor", discrete_actions=("NoOp", "Shoot"), num_continuous=3,
                       continuous_buttons=MOVES, max_move_forward_backward=maximum)
        _, info = env.reset(seed=3)
        start = info["position_x"]
        for _ in range(6):
            _, _, _, _, info = env.step((0, np.array([0.0, 1.0, 0.0], np.float32)))
        gained[maximum] = info["position_x"] - start
    env = make_env(scenario="deadly_corridor", discrete_actions=("Run",))
    _, info = env.reset(seed=3)
    start = info["position_x"]
    for _ in range(6):
        _, _, _, _, info = env.step((0, np.zeros(1, np.float32)))
    assert gained[50.0] == pytest.approx(info["position_x"] - start, rel=0.02)
    assert gained[50.0] == pytest.approx(2 * gained[25.0], rel=0.05)
    assert gained[100.0] == pytest.approx(gained[50.0], rel=0.02)


@pytest.mark.parametrize("kwargs, message", [
    ({"num_continuous": 1, "continuous_buttons": ("JUMP_DELTA",)}, "unknown continuous button 'JUMP_DELTA'"),
    ({"num_continuous": 1, "continuous_buttons": MOVES}, "num_continuous=1 but continuous_buttons names 3 buttons"),
    ({"num_continuous": 3, "continuous_buttons": MOVES, "max_move_left_right": 0.0}, "max_move_left_right=0.0; it must be a positive"),
    ({"num_continuous": 3, "continuous_buttons": MOVES, "max_move_forward_backward": -5.0}, "max_move_forward_backward=-5.0"),
])
def test_a_bad_continuous_button_or_maximum_is_one_line_before_any_engine(kwargs, message):
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(".", r"\.")):
        DoomEnvConfig(scenario="deadly_corridor", **kwargs).validate()


def test_timeout_is_truncation_and_death_is_termination(make_env):
    env = make_env(scenario="defend_the_center", episode_timeout=30)
    env.reset(seed=0)
    for steps in range(1, 100):
        _, _, terminated, truncated, info = env.step((0, np.zeros(1, np.float32)))
        if terminated or truncated:
            break
    assert truncated and not terminated and info["health"] > 0
    assert steps == 8  # 30 tics at frame skip 4
    with pytest.raises(RuntimeError, match="call reset"):
        env.step((0, np.zeros(1, np.float32)))

    env = make_env(scenario="deadly_corridor")
    env.reset(seed=0)
    total = 0.0
    for _ in range(500):  # walking straight into six shooting monsters at skill 5 is fatal
        obs, reward, terminated, truncated, info = env.step((3, np.zeros(1, np.float32)))
        total += reward
        if terminated or truncated:
            break
    assert terminated and not truncated and info["health"] <= 0
    assert total > 0  # walking forward gained distance reward on the way...
    assert reward < -50  # ...and the last step carries the scenario's death penalty of 100
    assert obs.shape == (80, 80, 4)


def test_bad_actions_raise_value_error_naming_the_value(make_env):
    env = make_env(scenario="deadly_corridor")
    env.reset(seed=0)
    ok = np.zeros(1, np.float32)
    with pytest.raises(ValueError, match=r"discrete action 4 is out of range; valid: 0\.\.3 \(NoOp, Shoot, WalkAndShoot, Walk\)"):
        env.step((4, ok))
    with pytest.raises(ValueError, match="discrete action -1 is out of range"):
        env.step((-1, ok))
    with pytest.raises(ValueError, match="discrete action 1.5 is not an integer"):
        env.step((1.5, ok))
    with pytest.raises(ValueError, match=r"shape \(2,\); expected \(1,\)"):
        env.step((0, np.zeros(2)))
    with pytest.raises(ValueError, match=r"\[nan\] is not finite"):
        env.step((0, np.array([np.nan])))
    with pytest.raises(ValueError, match=r"\[2.0\] is outside \[-1, 1\]"):
        env.step((0, np.array([2.0])))
    with pytest.raises(ValueError, match="is not a pair"):
        env.step(3)
    env.step((np.int64(2), np.array([1.0])))  # numpy integers and the bounds themselves are fine


def test_bad_config_fails_before_any_engine_starts():
    before = len(engine_processes())
    with pytest.raises(ValueError, match="unknown scenario 'defend_the_centre'; valid scenarios: .*defend_the_center"):
        HybridDoomEnv(DoomEnvConfig(scenario="defend_the_centre"))
    with pytest.raises(ValueError, match="unknown discrete action 'Jump'; valid discrete actions: NoOp, Shoot"):
        HybridDoomEnv(DoomEnvConfig(discrete_actions=("NoOp", "Jump")))
    with pytest.raises(ValueError, match="num_continuous=3"):
        HybridDoomEnv(DoomEnvConfig(num_continuous=3))
    with pytest.raises(ValueError, match="frame_skip=0"):
        HybridDoomEnv(DoomEnvConfig(frame_skip=0))
    assert len(engine_processes()) == before
    assert {"deadly_corridor", "defend_the_center", "basic"} <= set(available_scenarios())


def walk_and_shoot_episode(env, seed):
    """One episode of Deadly Corridor's WalkAndShoot straight ahead: (return, length)."""
    env.reset(seed=seed)
    total, length = 0.0, 0
    while True:
        _, reward, terminated, truncated, _ = env.step((2, np.zeros(1, np.float32)))
        total, length = total + reward, length + 1
        if terminated or truncated:
            return round(total, 3), length


def test_doom_skill_plays_from_the_next_reset_on_a_new_engine(make_env):
    """Deadly Corridor's .cfg plays skill 5 (Nightmare); at skill 1 the same seed and actions get further before
    the monsters kill the player. set_doom_skill takes effect at the next reset, on a new engine (the engine's own
    set_doom_skill on a running game plays skill 1 whatever the level), and plays what a fresh engine at that skill
    plays; None goes back to the config's."""
    from dacan_jax.envs.vizdoom_env import scenario_skill

    assert scenario_skill("deadly_corridor") == 5 and scenario_skill("defend_the_center") == 3
    scenario_skill.cache_clear()
    assert [scenario_skill("deadly_corridor") for _ in range(3)] == [5, 5, 5]
    assert scenario_skill.cache_info().misses == 1  # the .cfg is read once, not at every reset
    nightmare, easy = make_env(scenario="deadly_corridor"), make_env(scenario="deadly_corridor", doom_skill=1)
    assert (nightmare.doom_skill, easy.doom_skill) == (5, 1)
    at_5, at_1 = walk_and_shoot_episode(nightmare, 0), walk_and_shoot_episode(easy, 0)
    assert at_1[1] > at_5[1] and at_1[0] > at_5[0]
    engines = len(engine_processes())
    nightmare.set_doom_skill(1)
    assert nightmare.doom_skill == 1
    assert walk_and_shoot_episode(nightmare, 0) == at_1
    nightmare.set_doom_skill(None)
    assert walk_and_shoot_episode(nightmare, 0) == at_5
    assert nightmare.engine_restarts == 0 and len(engine_processes()) == engines  # the old engine ended
    with pytest.raises(ValueError, match=r"doom_skill=0; valid: 1, 2, 3, 4, 5"):
        nightmare.set_doom_skill(0)
    with pytest.raises(ValueError, match=r"doom_skill=6; valid: 1, 2, 3, 4, 5"):
        DoomEnvConfig(scenario="deadly_corridor", doom_skill=6).validate()


def test_close_and_garbage_collection_end_the_engine_process():
    before = len(engine_processes())
    env = HybridDoomEnv(DoomEnvConfig(scenario="basic"))
    assert len(engine_processes()) == before + 1
    env.close()
    env.close()  # idempotent
    assert len(engine_processes()) == before
    env = HybridDoomEnv(DoomEnvConfig(scenario="basic"))
    env.reset(seed=0)
    assert len(engine_processes()) == before + 1
    del env
    gc.collect()
    assert len(engine_processes()) == before


def test_any_shipped_scenario_runs(make_env):
    env = make_env(scenario="health_gathering", discrete_actions=("NoOp", "Walk", "StrafeLeft"))
    obs, _ = env.reset(seed=1)
    obs, *_ = env.step((1, np.array([0.3], np.float32)))
    assert obs.shape == (80, 80, 4)


def test_discretised_turn_view(make_env):
    env = make_env(scenario="deadly_corridor")
    union = DiscretisedTurnEnv(env, [-8, -4, -2, 2, 4, 8], combine="union")
    assert union.action_space.n == 4 + 6
    assert union.action_names[:5] == ["NoOp", "Shoot", "WalkAndShoot", "Walk", "NoOp-8deg"]
    product = DiscretisedTurnEnv(env, [-8, -4, -2, 2, 4, 8], combine="product")
    assert product.action_space.n == 4 * 7
    d, c = product.to_hybrid(product.action_names.index("WalkAndShoot+4deg"))
    assert d == 2 and c.tolist() == pytest.approx([0.4])

    union.reset(seed=0)
    for _ in range(2):
        *_, info = union.step(0)
    before = info["angle"]
    *_, info = union.step(union.action_names.index("NoOp-4deg"))
    assert angle_change(before, info["angle"]) == pytest.approx(4 * 4, abs=0.05)  # -4 degrees is a left turn
    with pytest.raises(ValueError, match=r"action 10 is out of range; valid: 0\.\.9"):
        union.step(10)

    dtc = make_env(scenario="defend_the_center")
    offsets = np.round(np.arange(-10.0, 10.0001, 0.1), 1)
    assert DiscretisedTurnEnv(dtc, offsets).action_space.n == 2 + 200  # 201 offsets, 0 is NoOp itself
    with pytest.raises(ValueError, match=r"turn degrees \[12\] are outside \[-10.0, 10.0\]"):
        DiscretisedTurnEnv(dtc, [12])


def test_rgb_frames_at_another_resolution_stack_frame_major_and_replay_rebuilds_them(make_env):
    """128x72 RGB from the engine's 256x144 screen (Sample Factory's observation): obs[..., 3 s + c] is
    channel c of frame s; the replay buffer stores one (72, 128, 3) frame a slot and rebuilds the same
    stacks; the network's shapes follow the observation's."""
    import jax

    from dacan_jax.agents import DacanConfig, make
    from dacan_jax.replay import ReplayBuffer

    env = make_env(scenario="defend_the_center", rgb=True, screen_resolution="RES_256X144", frame_height=72,
                   frame_width=128, render_hud=True)
    spec = spec_from_env(env)
    assert spec.obs_shape == (72, 128, 12) == doom_spec(env.config).obs_shape
    buffer = ReplayBuffer(100, env.config.frame_shape, 4, 1, seed=0)
    obs, _ = env.reset(seed=0)
    observations = [obs]
    for t in range(6):
        next_obs, *_ = env.step((t % 2, np.array([0.8], np.float32)))
        np.testing.assert_array_equal(next_obs[..., :9], obs[..., 3:])  # shifted by one frame of 3 channels
        buffer.add(buffer.newest_frame(obs), t % 2, np.array([0.8]), 0.0, False, t == 5, buffer.newest_frame(next_obs))
        obs = next_obs
        observations.append(obs)
    frame = env.render()
    assert frame.shape == (144, 256, 3) and not np.array_equal(frame[..., 0], frame[..., 1])  # colour, not grey
    batch = buffer.gather(np.arange(6))
    np.testing.assert_array_equal(batch.obs, np.stack(observations[:6]))
    np.testing.assert_array_equal(batch.next_obs, np.stack(observations[1:7]))
    agent = make("dacan", spec, DacanConfig(torso_features=32, actor_to_critic=32))
    state = agent.init(jax.random.key(0))
    action, _ = agent.act(state, obs, agent.init_noise(jax.random.key(1)), jax.random.key(2), False)
    assert action.continuous.shape == (1,)
    _, metrics = agent.update_step(state, batch)
    assert np.isfinite(float(metrics["critic_loss"]))


@pytest.mark.parametrize("env_id, scenario", [("dacan_jax/DefendTheCenter-v0", "defend_the_center"),
                                              ("dacan_jax/DeadlyCorridor-v0", "deadly_corridor")])
def test_gymnasium_ids_reset_and_step_with_config_keywords(env_id, scenario):
    import gymnasium as gym

    import dacan_jax  # noqa: F401 (registers the ids)

    env = gym.make(env_id, frame_skip=2, frame_height=60, seed=3)
    try:
        assert env.unwrapped.config.scenario == scenario and env.unwrapped.config.frame_skip == 2
        obs, info = env.reset(seed=1)
        assert obs.shape == (60, 80, 4) and obs.dtype == np.uint8 and "kills" in info
        obs, reward, terminated, truncated, info = env.step((1, np.array([0.5], np.float32)))
        assert obs.shape == (60, 80, 4) and np.isfinite(reward) and not terminated and not truncated
    finally:
        env.close()
    with pytest.raises(ValueError, match="unknown keyword 'frameskip'"):
        gym.make(env_id, frameskip=2)


def test_health_bar_draws_the_players_health_into_the_top_rows_where_the_torso_reads_them(make_env):
    """``health_bar=True``: each frame's top 2 rows (at 80 high) are white over health/100 of the width and black
    after it, the health read from the engine as the frame was; below them the frame is the one the same engine seed
    and actions give without the bar; and the agents' torso reads those rows (it does not read a frame's last 4)."""
    from dacan_jax.envs.vizdoom_env import health_bar_rows

    barred = make_env(scenario="deadly_corridor", render_hud=True, health_bar=True, seed=3)
    plain = make_env(scenario="deadly_corridor", render_hud=True, seed=3)
    rows = health_bar_rows(80)
    assert rows == 2
    obs, info = barred.reset(seed=3)
    plain_obs, _ = plain.reset(seed=3)
    healths = []
    for _ in range(40):
        frame = obs[..., -1]
        filled = int(round(80 * min(max(info["health"], 0.0), 100.0) / 100.0))
        assert (frame[:rows, :filled] == 255).all() and (frame[:rows, filled:] == 0).all(), info["health"]
        np.testing.assert_array_equal(frame[rows:], plain_obs[rows:, :, -1])
        healths.append(info["health"])
        obs, _, terminated, truncated, info = barred.step((3, np.array([0.0], np.float32)))  # Walk, into the fire
        plain_obs, *_ = plain.step((3, np.array([0.0], np.float32)))
        if terminated or truncated or 0 < info["health"] < 60:
            break
    assert healths[0] == 100 and min(healths) < 100  # the bar was drawn full and then shorter

    import jax
    import jax.numpy as jnp

    from dacan_jax.networks import BaseNetwork

    torso = BaseNetwork()
    params = torso.init(jax.random.key(0), jnp.zeros((1, 80, 80, 4), jnp.uint8))
    grey = np.full((1, 80, 80, 4), 100, np.uint8)
    features = np.asarray(torso.apply(params, grey))

    def change(rows):
        frames = grey.copy()
        frames[0, rows] = 255
        return float(np.abs(np.asarray(torso.apply(params, frames)) - features).max())

    assert change(slice(0, rows)) > 0  # the bar's rows reach the features
    assert change(slice(76, 80)) == 0  # the bottom's 4 never do (VALID convolutions: 80 -> 19 -> 8 -> 6)

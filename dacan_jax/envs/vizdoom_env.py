"""Hybrid-action ViZDoom environment (paper section 2 and section 6).

One step takes ``(a_d, a_c)``: a discrete action index (a named combination of buttons such as
``WalkAndShoot``) and ``n`` continuous actions in [-1, 1] that are scaled to degrees of
``TURN_LEFT_RIGHT_DELTA`` (and ``LOOK_UP_DOWN_DELTA`` when ``n = 2``). Observations are the
paper's sigma: greyscale, resized to 80x80, ``frame_stack`` frames stacked on the last axis (uint8).

Measured engine behaviour (see ``tests/test_env.py``): ``make_action([..., 10.0], 4)`` turns the
player by 40 degrees, because a delta button applies on every one of the skipped tics, and a
positive ``TURN_LEFT_RIGHT_DELTA`` turns right, which *decreases* the ``ANGLE`` game variable.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import os
import weakref
from typing import Any, Sequence

import cv2
import gymnasium as gym
import numpy as np
import vizdoom as vzd

from dacan_jax import faults
from dacan_jax.faults import EngineFailure
from dacan_jax.types import DISCRETE_ACTION_BUTTONS, make_turn_actions  # noqa: F401 (re-exported)

# The paper's action sets (section 6): Deadly Corridor with four, Defend The Center with two.
SCENARIO_DISCRETE_ACTIONS: dict[str, tuple[str, ...]] = {
    "deadly_corridor": ("NoOp", "Shoot", "WalkAndShoot", "Walk"),
    "defend_the_center": ("NoOp", "Shoot"),
}
DEFAULT_DISCRETE_ACTIONS = ("NoOp", "Shoot", "WalkAndShoot", "Walk")

# Continuous action j drives a delta button, at most its maximum per game tic (the config field named here):
# turning and looking in degrees, walking and strafing in the engine's movement units (the player's walking
# speed is 25, running 50). Positive values turn right, look down, walk forward and strafe right.
CONTINUOUS_BUTTON_MAXIMA = {
    "TURN_LEFT_RIGHT_DELTA": "max_turn_degrees",
    "LOOK_UP_DOWN_DELTA": "max_look_degrees",
    "MOVE_FORWARD_BACKWARD_DELTA": "max_move_forward_backward",
    "MOVE_LEFT_RIGHT_DELTA": "max_move_left_right",
}
# The buttons of ``num_continuous`` = 1 or 2 where ``continuous_buttons`` is not given.
CONTINUOUS_BUTTONS = ("TURN_LEFT_RIGHT_DELTA", "LOOK_UP_DOWN_DELTA")
MOVEMENT_BUTTONS = ("MOVE_FORWARD_BACKWARD_DELTA", "MOVE_LEFT_RIGHT_DELTA")

# Doom's difficulty levels (ViZDoom's doom_skill: 1 "I'm too young to die" .. 5 "Nightmare!"), and the engine's
# level where a scenario's .cfg names none.
DOOM_SKILLS = (1, 2, 3, 4, 5)
ENGINE_DEFAULT_SKILL = 3


@functools.lru_cache(maxsize=None)
def scenario_skill(scenario: str) -> int:
    """The ``doom_skill`` of a shipped scenario's .cfg (Deadly Corridor: 5, Defend The Center: 3), read once a
    scenario: after a skill curriculum's last stage every reset asks for it."""
    with open(os.path.join(vzd.scenarios_path, scenario + ".cfg")) as f:
        for line in f:
            key, sep, value = line.split("#")[0].partition("=")
            if sep and key.strip().replace("_", "").lower() == "doomskill":
                return int(value.strip())
    return ENGINE_DEFAULT_SKILL


# Game variables reported in ``info`` (and ANGLE / PITCH, for tests and analysis).
INFO_VARIABLES = {"kills": "KILLCOUNT", "health": "HEALTH", "ammo": "AMMO2"}
POSE_VARIABLES = ("ANGLE", "PITCH", "POSITION_X", "POSITION_Y")
INFO_KEYS = (*INFO_VARIABLES, *(v.lower() for v in POSE_VARIABLES))
HEALTH_INDEX = list(INFO_VARIABLES).index("health")  # in a state's game_variables

# An engine that exits or crashes raises one of these from the next call into it.
ENGINE_ERRORS = (vzd.ViZDoomUnexpectedExitException, vzd.ViZDoomIsNotRunningException, vzd.ViZDoomErrorException,
                 vzd.MessageQueueException, vzd.SharedMemoryException)
MAX_CONSECUTIVE_RESTARTS = 3  # engine restarts without a finished episode between them, before giving up


def available_scenarios() -> list[str]:
    """Scenario names shipped with the installed vizdoom wheel (``<name>.cfg`` files)."""
    return sorted(
        name[: -len(".cfg")]
        for name in os.listdir(vzd.scenarios_path)
        if name.endswith(".cfg") and os.path.exists(os.path.join(vzd.scenarios_path, name[:-4] + ".wad"))
    )


@dataclasses.dataclass(frozen=True)
class DoomEnvConfig:
    """Everything that defines a hybrid ViZDoom environment. Defaults follow the paper's section 10."""

    scenario: str = "defend_the_center"
    discrete_actions: tuple[str, ...] | None = None  # None: the scenario's preset from the paper.
    num_continuous: int = 1  # 1: turn; 2: turn and look up/down; with continuous_buttons: their number.
    # The delta buttons of the n continuous actions, in order (CONTINUOUS_BUTTON_MAXIMA); None: the first
    # num_continuous of (TURN_LEFT_RIGHT_DELTA, LOOK_UP_DOWN_DELTA). Turn, walk and strafe:
    # (TURN_LEFT_RIGHT_DELTA, MOVE_FORWARD_BACKWARD_DELTA, MOVE_LEFT_RIGHT_DELTA) with num_continuous=3.
    continuous_buttons: tuple[str, ...] | None = None
    max_turn_degrees: float = 10.0  # per game tic, as the paper ("10 degrees pr. game tick").
    max_look_degrees: float = 10.0
    # movement units per tic: 25 is the player's walking speed, 50 its running speed (Run's), which the engine caps
    max_move_forward_backward: float = 25.0
    max_move_left_right: float = 25.0
    frame_skip: int = 4
    frame_stack: int = 4
    frame_height: int = 80
    frame_width: int = 80
    # The smallest resolution the engine offers; it is larger than 80x80 on both axes.
    screen_resolution: str = "RES_160X120"
    episode_timeout: int | None = None  # in tics; None keeps the scenario's own.
    seed: int | None = None
    # For discrete-only agents (DDQN): turn offsets in degrees per tic, either listed or as every
    # multiple of a step in [-max_turn_degrees, max_turn_degrees] but 0; combined by union or product.
    discretised_turns: tuple[float, ...] | None = None
    discretised_turn_step: float | None = None
    turn_combine: str = "union"
    # The scenario's status bar (health, ammo) in the frames; off by default, as the paper's runs.
    render_hud: bool = False
    # RGB frames (3 channels each, stacked as frame-major channels: obs[..., 3 s + c]); the paper's: grey.
    rgb: bool = False
    # The difficulty played, 1-5 (DOOM_SKILLS); None keeps the scenario's own (scenario_skill), as the paper.
    doom_skill: int | None = None
    # The player's health drawn into each frame's top rows as a bar (health_bar_rows() rows, white over
    # health/100 of the width, black after it): the HUD's digits are a few pixels at 80x80. The top, as the paper's
    # torso never reads a frame's last 4 rows or columns at 80x80 (its VALID convolutions: 80 -> 19 -> 8 -> 6).
    # The paper's: no bar.
    health_bar: bool = False

    @property
    def channels(self) -> int:
        """Channels of one frame: 3 for RGB, 1 for grey."""
        return 3 if self.rgb else 1

    @property
    def frame_shape(self) -> tuple[int, ...]:
        """One stored frame: (H, W) grey or (H, W, 3) RGB, as the replay buffer keeps it."""
        return (self.frame_height, self.frame_width) + ((3,) if self.rgb else ())

    def resolved_continuous_buttons(self) -> tuple[str, ...]:
        if self.continuous_buttons is not None:
            return tuple(self.continuous_buttons)
        return CONTINUOUS_BUTTONS[: self.num_continuous]

    @property
    def moves_continuously(self) -> bool:
        """Whether a continuous action walks or strafes (which the threshold and turn-table baselines cannot map)."""
        return any(b in MOVEMENT_BUTTONS for b in self.resolved_continuous_buttons())

    def resolved_discretised_turns(self) -> tuple[float, ...] | None:
        if self.discretised_turn_step is not None:
            count = int(round(self.max_turn_degrees / self.discretised_turn_step))
            return tuple(round(i * self.discretised_turn_step, 6) for i in range(-count, count + 1) if i != 0)
        return None if self.discretised_turns is None else tuple(float(t) for t in self.discretised_turns)

    def resolved_discrete_actions(self) -> tuple[str, ...]:
        if self.discrete_actions is not None:
            return tuple(self.discrete_actions)
        return SCENARIO_DISCRETE_ACTIONS.get(self.scenario, DEFAULT_DISCRETE_ACTIONS)

    def validate(self) -> None:
        """Raise ``ValueError`` naming the bad value and the valid ones; runs before any engine starts."""
        scenarios = available_scenarios()
        if self.scenario not in scenarios:
            raise ValueError(f"unknown scenario {self.scenario!r}; valid scenarios: {', '.join(scenarios)}")
        actions = self.resolved_discrete_actions()
        if not actions:
            raise ValueError("discrete_actions is empty; give at least one of " + ", ".join(DISCRETE_ACTION_BUTTONS))
        for name in actions:
            if name not in DISCRETE_ACTION_BUTTONS:
                raise ValueError(
                    f"unknown discrete action {name!r}; valid discrete actions: {', '.join(DISCRETE_ACTION_BUTTONS)}"
                )
        if len(set(actions)) != len(actions):
            raise ValueError(f"discrete_actions has duplicates: {list(actions)}")
        if self.continuous_buttons is None:
            if self.num_continuous not in (1, 2):
                raise ValueError(f"num_continuous={self.num_continuous!r}; valid values: 1 (turn) or 2 (turn and look), "
                                 f"or name the buttons in continuous_buttons")
        else:
            buttons = list(self.continuous_buttons)
            for button in buttons:
                if button not in CONTINUOUS_BUTTON_MAXIMA:
                    raise ValueError(f"unknown continuous button {button!r}; valid: {', '.join(CONTINUOUS_BUTTON_MAXIMA)}")
            if not buttons or len(set(buttons)) != len(buttons):
                raise ValueError(f"continuous_buttons={buttons}; give one or more buttons, each once")
            if self.num_continuous != len(buttons):
                raise ValueError(f"num_continuous={self.num_continuous!r} but continuous_buttons names {len(buttons)} "
                                 f"buttons; set num_continuous={len(buttons)}")
        for name in ("frame_skip", "frame_stack", "frame_height", "frame_width"):
            value = getattr(self, name)
            if not isinstance(value, int) or value < 1:
                raise ValueError(f"{name}={value!r}; it must be a positive integer")
        for name in CONTINUOUS_BUTTON_MAXIMA.values():
            value = getattr(self, name)
            if not np.isfinite(value) or value <= 0:
                raise ValueError(f"{name}={value!r}; it must be a positive finite number")
        if not hasattr(vzd.ScreenResolution, self.screen_resolution):
            valid = [r for r in dir(vzd.ScreenResolution) if r.startswith("RES_")]
            raise ValueError(f"unknown screen_resolution {self.screen_resolution!r}; valid: {', '.join(valid)}")
        if self.discretised_turns is not None and self.discretised_turn_step is not None:
            raise ValueError("give discretised_turns or discretised_turn_step, not both")
        if self.discretised_turn_step is not None and not 0 < self.discretised_turn_step <= self.max_turn_degrees:
            raise ValueError(f"discretised_turn_step={self.discretised_turn_step!r}; it must lie in (0, max_turn_degrees={self.max_turn_degrees}]")
        bad = [t for t in self.discretised_turns or () if not np.isfinite(t) or abs(t) > self.max_turn_degrees or t == 0]
        if bad:
            raise ValueError(f"discretised_turns {bad} must be non-zero and within +-max_turn_degrees={self.max_turn_degrees} "
                             "(env.discretised_turns=null for an agent that turns continuously, such as DACAN)")
        if self.turn_combine not in ("union", "product"):
            raise ValueError(f"turn_combine={self.turn_combine!r}; valid: union, product")
        if self.episode_timeout is not None and self.episode_timeout < 1:
            raise ValueError(f"episode_timeout={self.episode_timeout!r}; it must be a positive number of tics or None")
        if self.doom_skill is not None:
            check_skill("doom_skill", self.doom_skill)

    def resolved_doom_skill(self) -> int:
        """The difficulty played: ``doom_skill``, or the scenario's own."""
        return self.scenario_skill() if self.doom_skill is None else int(self.doom_skill)

    def scenario_skill(self) -> int:
        return scenario_skill(self.scenario)


def check_skill(name: str, value) -> None:
    """Raise ``ValueError`` naming ``name=value`` unless it is one of Doom's skills."""
    if isinstance(value, bool) or value not in DOOM_SKILLS:
        raise ValueError(f"{name}={value!r}; valid: {', '.join(map(str, DOOM_SKILLS))} (Doom's skill levels)")


def doom_spec(config: DoomEnvConfig):
    """The :class:`EnvSpec` of ``HybridDoomEnv(config)``, without starting an engine."""
    from dacan_jax.envs.spec import EnvSpec

    return EnvSpec((config.frame_height, config.frame_width, config.frame_stack * config.channels),
                   len(config.resolved_discrete_actions()),
                   config.num_continuous, config.resolved_discrete_actions(), config.max_turn_degrees,
                   config.resolved_discretised_turns(), config.turn_combine)


def _resize(screen: np.ndarray, height: int, width: int) -> np.ndarray:
    # INTER_AREA averages the pixels it drops: the right filter for downscaling.
    return cv2.resize(screen, (width, height), interpolation=cv2.INTER_AREA)


def health_bar_rows(height: int) -> int:
    """The top rows of a frame ``height`` high that ``env.health_bar`` draws over: 2 at 80, at least 1."""
    return max(1, height // 40)


def draw_health_bar(frame: np.ndarray, health: float) -> np.ndarray:
    """``frame`` (H, W[, 3], uint8) with its top :func:`health_bar_rows` rows white over the first
    round(W * health / 100) columns (health clipped to [0, 100]) and black over the rest, in place."""
    rows, width = health_bar_rows(frame.shape[0]), frame.shape[1]
    filled = int(round(width * min(max(health, 0.0), 100.0) / 100.0))
    frame[:rows, :filled] = 255
    frame[:rows, filled:] = 0
    return frame


class HybridDoomEnv(gym.Env):
    """A ``gymnasium.Env`` over ``vizdoom.DoomGame`` with action space ``Tuple(Discrete(k), Box(-1, 1, (n,)))``.

    ``terminated`` is true when the player dies or reaches the scenario's goal; ``truncated`` when the
    episode timeout is reached, so that learning can bootstrap through a timeout. ``info`` carries
    ``kills``, ``health`` and ``ammo``.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 35}

    def __init__(self, config: DoomEnvConfig = DoomEnvConfig(), render_mode: str | None = None):
        config.validate()
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode={render_mode!r}; valid: None, 'rgb_array'")
        self.config = config
        self.render_mode = render_mode
        self.discrete_action_names = config.resolved_discrete_actions()
        self.num_discrete = len(self.discrete_action_names)
        self.num_continuous = config.num_continuous
        continuous_buttons = config.resolved_continuous_buttons()
        self._continuous_scale = np.array([getattr(config, CONTINUOUS_BUTTON_MAXIMA[b]) for b in continuous_buttons])

        # Buttons: the union of those the discrete actions press, then the continuous delta buttons.
        discrete_buttons: list[str] = []
        for name in self.discrete_action_names:
            for button in DISCRETE_ACTION_BUTTONS[name]:
                if button not in discrete_buttons:
                    discrete_buttons.append(button)
        self._buttons = discrete_buttons + list(continuous_buttons)
        # Row d of this table is the button vector of discrete action d, continuous part zero.
        self._discrete_table = np.zeros((self.num_discrete, len(self._buttons)), dtype=np.float64)
        for d, name in enumerate(self.discrete_action_names):
            for button in DISCRETE_ACTION_BUTTONS[name]:
                self._discrete_table[d, discrete_buttons.index(button)] = 1.0
        self._first_continuous = len(discrete_buttons)

        self.observation_space = gym.spaces.Box(
            0, 255, (config.frame_height, config.frame_width, config.frame_stack * config.channels), dtype=np.uint8
        )
        self.action_space = gym.spaces.Tuple(
            (
                gym.spaces.Discrete(self.num_discrete),
                gym.spaces.Box(-1.0, 1.0, (self.num_continuous,), dtype=np.float32),
            )
        )

        self._variables = [getattr(vzd.GameVariable, v) for v in (*INFO_VARIABLES.values(), *POSE_VARIABLES)]
        self.engine_restarts = 0  # engines that exited or crashed and were replaced
        # The difficulty the engine plays now; set_doom_skill changes it from the next reset on.
        self.doom_skill = config.resolved_doom_skill()
        self._skill_pending = False
        self._consecutive_restarts = 0
        self.engine_pids: set[int] = set()
        self.game = self._make_game()
        # Ends the engine process when the env is garbage-collected without close().
        self._finalizer = weakref.finalize(self, self.game.close)
        # Frames oldest first, (S, H, W[, 3]): shifting contiguous frames is ~3x cheaper than (H, W, S).
        self._frames = np.zeros((config.frame_stack, *config.frame_shape), dtype=np.uint8)
        self._last_screen: np.ndarray | None = None
        self._needs_reset = True

    def _make_game(self) -> vzd.DoomGame:
        cfg = self.config
        game = vzd.DoomGame()
        game.load_config(os.path.join(vzd.scenarios_path, cfg.scenario + ".cfg"))
        game.set_window_visible(False)
        game.set_mode(vzd.Mode.PLAYER)
        game.set_screen_resolution(getattr(vzd.ScreenResolution, cfg.screen_resolution))
        # The engine greyscales for us; it is cheaper than converting RGB on the host.
        game.set_screen_format(vzd.ScreenFormat.RGB24 if cfg.rgb else vzd.ScreenFormat.GRAY8)
        # Turn off what the agent cannot use, so each tic renders and copies less.
        game.set_sound_enabled(False)
        game.set_audio_buffer_enabled(False)
        game.set_depth_buffer_enabled(False)
        game.set_labels_buffer_enabled(False)
        game.set_automap_buffer_enabled(False)
        game.set_objects_info_enabled(False)
        game.set_sectors_info_enabled(False)
        game.set_render_hud(bool(cfg.render_hud))
        game.set_render_minimal_hud(False)
        game.set_render_crosshair(False)
        game.set_render_messages(False)
        game.set_render_particles(False)
        game.set_render_decals(False)
        game.set_render_screen_flashes(False)
        game.set_render_corpses(False)
        game.set_render_all_frames(False)
        game.set_available_buttons([getattr(vzd.Button, b) for b in self._buttons])
        game.set_available_game_variables(self._variables)
        if cfg.episode_timeout is not None:
            game.set_episode_timeout(cfg.episode_timeout)
        if self.doom_skill != cfg.scenario_skill():
            # Before init only: on a running game ViZDoom (1.3) plays skill 1 after set_doom_skill, whatever
            # the level asked, so set_doom_skill starts a new engine, which plays the level (tests/test_env.py).
            game.set_doom_skill(self.doom_skill)
        if cfg.seed is not None:
            game.set_seed(int(cfg.seed) % (2**31))
        known = faults.child_pids("vizdoom")
        with faults.shielded():  # Ctrl-C reaches the trainer, which ends the engine itself
            game.init()
            # Still shielded: a signal that came during init stops the trainer only once the
            # watchdog knows this engine, so that it ends it even if this constructor never returns.
            self.engine_pids = faults.child_pids("vizdoom") - known
            faults.EngineWatchdog.register(self.engine_pids)
        return game

    def _restart_engine(self, error: Exception) -> None:
        """Replace an engine that exited or crashed; raise :class:`EngineFailure` after
        ``MAX_CONSECUTIVE_RESTARTS`` restarts without a finished episode between them."""
        self.engine_restarts += 1
        self._consecutive_restarts += 1
        if self._consecutive_restarts > MAX_CONSECUTIVE_RESTARTS:
            raise EngineFailure(f"the ViZDoom engine failed {self._consecutive_restarts} times in a row "
                                f"(last: {type(error).__name__}: {str(error).splitlines()[0] if str(error) else ''})")
        self._new_engine()

    def _new_engine(self) -> None:
        """End this engine and start another on the same config (and ``doom_skill``)."""
        try:
            self.game.close()
        except Exception:  # the engine is gone already
            pass
        self._finalizer.detach()
        self.game = self._make_game()
        self._finalizer = weakref.finalize(self, self.game.close)

    def set_doom_skill(self, skill: int | None) -> None:
        """Play ``skill`` (1-5; None: the config's) from the next ``reset`` on, on a new engine where it changes
        (a curriculum: ``env.skill_curriculum``). It is not counted in ``engine_restarts``."""
        skill = self.config.resolved_doom_skill() if skill is None else skill
        check_skill("doom_skill", skill)
        if skill != self.doom_skill:
            self.doom_skill = int(skill)
            self._skill_pending = True

    # -- gymnasium API -------------------------------------------------------------------------

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        if self._skill_pending:
            self._skill_pending = False
            self._new_engine()
        while True:  # _restart_engine gives up, raising, after MAX_CONSECUTIVE_RESTARTS
            try:
                if seed is not None:
                    self.game.set_seed(int(seed) % (2**31))
                self.game.new_episode()
                self._frames[:] = self._observe_frame()  # pad the stack with the first frame
                break
            except ENGINE_ERRORS as error:
                self._restart_engine(error)
        self._needs_reset = False
        return self._observation(), self._info()

    def step(self, action):
        if self._needs_reset:
            raise RuntimeError("step() called before reset() or after the episode ended; call reset() first")
        discrete, continuous = self.check_action(action)
        buttons = self._discrete_table[discrete].copy()
        buttons[self._first_continuous :] = continuous * self._continuous_scale
        try:
            reward = float(self.game.make_action(buttons.tolist(), self.config.frame_skip))
            finished = self.game.is_episode_finished()
            # A timeout is a truncation (bootstrap through it); death or the goal is a termination.
            truncated = finished and self.game.is_episode_timeout_reached() and not self.game.is_player_dead()
            terminated = finished and not truncated
            # After the last tic the engine has no state: the final observation repeats the last frame.
            frame = self._frames[-1].copy() if finished else self._observe_frame()
            info = self._info()
        except ENGINE_ERRORS as error:
            # The episode in flight ends as truncated, on its last frames; the next reset plays on
            # a new engine. ``info["engine_restart"]`` marks the step.
            self._restart_engine(error)
            self._needs_reset = True
            return self._observation(), 0.0, False, True, dict(self._info_of(self._last_variables), engine_restart=True)
        if finished:
            self._consecutive_restarts = 0
        self._frames[:-1] = self._frames[1:]
        self._frames[-1] = frame
        self._needs_reset = finished
        return self._observation(), reward, terminated, truncated, info

    def render(self):
        if self._last_screen is None:
            return None
        if self.config.rgb:
            return self._last_screen.copy()
        return np.repeat(self._last_screen[..., None], 3, axis=-1)

    def close(self):
        self._finalizer()

    # -- helpers --------------------------------------------------------------------------------

    def check_action(self, action) -> tuple[int, np.ndarray]:
        """Return ``(discrete_index, continuous)`` or raise ``ValueError`` naming the bad value."""
        try:
            discrete, continuous = action
        except (TypeError, ValueError):
            raise ValueError(
                f"action {action!r} is not a pair (discrete index, continuous array of shape ({self.num_continuous},))"
            ) from None
        if isinstance(discrete, np.ndarray) and discrete.shape == ():
            discrete = discrete.item()
        if isinstance(discrete, (bool, np.bool_)) or not isinstance(discrete, (int, np.integer)):
            raise ValueError(f"discrete action {discrete!r} is not an integer in [0, {self.num_discrete - 1}]")
        if not 0 <= discrete < self.num_discrete:
            raise ValueError(
                f"discrete action {discrete} is out of range; valid: 0..{self.num_discrete - 1} "
                f"({', '.join(self.discrete_action_names)})"
            )
        continuous = np.asarray(continuous, dtype=np.float64)
        if continuous.shape != (self.num_continuous,):
            raise ValueError(f"continuous action has shape {continuous.shape}; expected ({self.num_continuous},)")
        # Checked as Python floats: NumPy's per-call overhead dominates on an array this small.
        values = continuous.tolist()
        if not all(map(math.isfinite, values)):
            raise ValueError(f"continuous action {values} is not finite")
        if any(abs(v) > 1.0 + 1e-6 for v in values):
            raise ValueError(f"continuous action {values} is outside [-1, 1]")
        return int(discrete), np.array([min(1.0, max(-1.0, v)) for v in values])

    def _observe_frame(self) -> np.ndarray:
        state = self.game.get_state()
        self._last_screen = state.screen_buffer
        self._last_variables = state.game_variables  # read once per step, in INFO/POSE order
        frame = _resize(state.screen_buffer, self.config.frame_height, self.config.frame_width)
        if self.config.health_bar:
            draw_health_bar(frame, float(state.game_variables[HEALTH_INDEX]))
        return frame

    def _observation(self) -> np.ndarray:
        if self.config.rgb:  # (S, H, W, 3) -> (H, W, S, 3) -> (H, W, 3 S)
            return np.ascontiguousarray(self._frames.transpose(1, 2, 0, 3)).reshape(*self._frames.shape[1:3], -1)
        return np.ascontiguousarray(self._frames.transpose(1, 2, 0))  # (H, W, S), a fresh array

    def newest_frame(self, obs: np.ndarray) -> np.ndarray:
        """The newest frame of an observation, as the replay buffer stores it ((H, W) or (H, W, 3))."""
        return obs[..., -3:] if self.config.rgb else obs[..., -1]

    def _info(self) -> dict[str, float]:
        if self.game.is_episode_finished():  # no state after the last tic: ask the engine directly
            values = [self.game.get_game_variable(v) for v in self._variables]
        else:
            values = self._last_variables
        return self._info_of(values)

    @staticmethod
    def _info_of(values) -> dict[str, float]:
        return dict(zip(INFO_KEYS, map(float, values)))


class DiscretisedTurnEnv(gym.Env):
    """A discrete-only view of a :class:`HybridDoomEnv` for DDQN: turning is discretised into degrees.

    It steps the same engine, so baselines share one environment. Only the first continuous action
    (turning) is discretised; looking up/down, if present, is held at zero.
    """

    metadata = HybridDoomEnv.metadata

    def __init__(self, env: HybridDoomEnv, turn_degrees: Sequence[float], combine: str = "union"):
        limit = env.config.max_turn_degrees
        bad = [t for t in turn_degrees if not np.isfinite(t) or abs(t) > limit]
        if bad:
            raise ValueError(f"turn degrees {bad} are outside [-{limit}, {limit}] (max_turn_degrees)")
        self.env = env
        self.actions = make_turn_actions(env.discrete_action_names, turn_degrees, combine)
        self.action_names = [
            env.discrete_action_names[d] + (f"{t:+g}deg" if t else "") for d, t in self.actions
        ]
        self.observation_space = env.observation_space
        self.action_space = gym.spaces.Discrete(len(self.actions))

    def to_hybrid(self, action) -> tuple[int, np.ndarray]:
        """Map a discrete-only index to the hybrid ``(a_d, a_c)`` that the base environment steps."""
        if isinstance(action, np.ndarray) and action.shape == ():
            action = action.item()
        if isinstance(action, (bool, np.bool_)) or not isinstance(action, (int, np.integer)) or not (
            0 <= action < len(self.actions)
        ):
            raise ValueError(f"action {action!r} is out of range; valid: 0..{len(self.actions) - 1}")
        discrete, degrees = self.actions[int(action)]
        continuous = np.zeros(self.env.num_continuous, dtype=np.float32)
        continuous[0] = degrees / self.env.config.max_turn_degrees
        return discrete, continuous

    @property
    def doom_skill(self) -> int:
        return self.env.doom_skill

    def set_doom_skill(self, skill: int | None) -> None:
        self.env.set_doom_skill(skill)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        return self.env.reset(seed=seed, options=options)

    def step(self, action):
        return self.env.step(self.to_hybrid(action))

    def render(self):
        return self.env.render()

    def close(self):
        self.env.close()

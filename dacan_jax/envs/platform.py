"""Platform (Masson, Ranchod and Konidaris 2016, "Reinforcement Learning with Parameterized Actions"), the same
domain as the ``hybrid-platform`` package's ``gym_platform:Platform-v0`` (MIT; C. Bester's gymnasium port of the
authors' simulator), transition for transition, on plain Python floats.

The reference keeps the player's and the enemies' positions and velocities in two-element NumPy arrays and runs
about 70 physics sub-steps per agent step, each a few dozen NumPy operations on them: 3-7 ms an agent step, most
of a Platform run's time. Here the same sub-steps run on floats, in the same order of operations and with the same
draws from the environment's ``np_random`` in the same order, so that for one seed and one sequence of actions the
two give bitwise the same observations, rewards and ends (``tests/test_platform.py`` checks it over thousands of
random steps, and ``python -m dacan_jax.benchmark`` times both side by side). Registered as
``dacan_jax/Platform-v0`` (200 steps at most, as the reference); ``experiment=platform`` runs on it.

The domain: three platforms with two gaps between them and an enemy patrolling each of the first two; the
player starts at the left. Each agent step is one action, RUN, HOP or LEAP, with its parameter (run: the
acceleration, in [0, 30]; hop and leap: the horizontal distance aimed at, in [0, 720] and [0, 430]); a run lasts
one time unit of sub-steps of ``DT``, a hop or a leap until the player lands. The reward is the distance gained
over the course's length (the return over an episode lies in [0, 1]); an episode ends when the player falls into
a gap, touches an enemy or reaches the right end. The observation is the reference's: the 9 scaled features
(player position and speed, the enemy's position and speed, the current platform's width, the next one's, the
gap, where the platform starts, the height difference) and the count of sub-steps the last action took.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

# The domain's constants (the reference's).
PLATFORM_HEIGHT = 40.0
WIDTH1, WIDTH2, WIDTH3 = 250, 275, 50
GAP1, GAP2 = 225, 235
TOTAL_WIDTH = WIDTH1 + WIDTH2 + WIDTH3 + GAP1 + GAP2
MAX_PLATFORM_WIDTH, MAX_GAP, MAX_HEIGHT = max(WIDTH1, WIDTH2, WIDTH3), max(GAP1, GAP2), 1.0
ENEMY_SPEED, ENEMY_NOISE = 30.0, 0.5
PLAYER_NOISE = ENEMY_NOISE
SIZE_X, SIZE_Y = 20.0, 30.0  # the player's and each enemy's width and height
DT = 0.05
MAX_DX, MAX_DY, MAX_DX_ON = 100.0, 200.0, 70.0
MAX_DDX, MAX_DDY = (MAX_DX - MAX_DX_ON) / DT, MAX_DY / DT
LEAP_DEV = HOP_DEV = 1.0
VELOCITY_DECAY, GRAVITY = 0.99, 9.8
RUN, HOP, LEAP = 0, 1, 2
PARAMETERS_MAX = (30, 720, 430)
SHIFT = np.array([SIZE_X, 0.0, 0.0, ENEMY_SPEED, 0.0, 0.0, 0.0, 0.0, 0.0])
SCALE = np.array([TOTAL_WIDTH + SIZE_X, MAX_DX, TOTAL_WIDTH, 2 * ENEMY_SPEED,
                  MAX_PLATFORM_WIDTH, MAX_PLATFORM_WIDTH, MAX_GAP, TOTAL_WIDTH, MAX_HEIGHT])

# The platforms as (left x, bottom y, width); each is PLATFORM_HEIGHT high.
PLATFORMS = ((0.0, 0.0, float(WIDTH1)),
             (GAP1 + float(WIDTH1), 0.0, float(WIDTH2)),
             (GAP1 + float(WIDTH1) + GAP2 + float(WIDTH2), 0.0, float(WIDTH3)))
RIGHT_BOUND = PLATFORMS[2][0] + PLATFORMS[2][2]  # the course's right end
RENDER_HEIGHT = 300
LOWER_BOUND = min(p[1] for p in PLATFORMS)


def _colliding(x, y, other_x, other_y, other_w, other_h):
    """Whether a player or an enemy at (x, y) overlaps a box at (other_x, other_y) of that size."""
    return (other_x - SIZE_X < x < other_x + other_w) and (other_y - SIZE_Y < y < other_y + other_h)


class Enemy:
    """An enemy patrolling one platform, turning at its edges, its speed jittered every sub-step."""

    def __init__(self, platform):
        self.left, _, width = platform
        self.right = self.left + width - SIZE_X
        self.y = platform[1] + PLATFORM_HEIGHT
        self.reset()

    def reset(self):
        self.x, self.dx = self.right, -ENEMY_SPEED  # at the platform's right edge, walking left

    def update(self, rng, dt):
        if not self.left < self.x < self.right:
            self.dx *= -1
        dx = self.dx + rng.normal(0.0, ENEMY_NOISE * dt)
        self.dx = dx = -ENEMY_SPEED if dx < -ENEMY_SPEED else (ENEMY_SPEED if dx > ENEMY_SPEED else dx)
        x = self.x + dx * dt
        self.x = self.left if x < self.left else (self.right if x > self.right else x)


class PlatformEnv(gym.Env):
    """The Platform domain with the reference's spaces: actions ``(k, (run, hop, leap))`` with each parameter
    a one-element array; observations ``(features, sub-steps)``."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 4}

    def __init__(self, render_mode: str | None = None):
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode={render_mode!r}; Platform renders rgb_array frames or none")
        self.render_mode = render_mode
        self.action_space = gym.spaces.Tuple((
            gym.spaces.Discrete(3),
            gym.spaces.Tuple(tuple(gym.spaces.Box(np.zeros(1, np.float32), np.full(1, high, np.float32))
                                   for high in PARAMETERS_MAX))))
        self.observation_space = gym.spaces.Tuple((gym.spaces.Box(0.0, 1.0, (9,), dtype=np.float32),
                                                   gym.spaces.Discrete(200)))
        self.enemies = (Enemy(PLATFORMS[0]), Enemy(PLATFORMS[1]))
        self._reset_entities()

    def _reset_entities(self):
        self.x, self.y, self.vx, self.vy = 0.0, PLATFORM_HEIGHT, 0.0, 0.0
        self.start_x = 0.0  # where the current agent step began: its reward is the distance from here
        for enemy in self.enemies:
            enemy.reset()

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self._reset_entities()
        return (self._features(), 0), {}

    # The player's physics, one sub-step at a time.
    def _on_platforms(self):
        x, y = self.x, self.y
        for left, bottom, width in PLATFORMS:
            if y - bottom == PLATFORM_HEIGHT and -SIZE_X <= x - left <= width:
                return True
        return False

    def _accelerate(self, ax, ay):
        # clip(a, low, high) as comparisons: the builtins min and max cost more than the arithmetic here
        ax = -MAX_DDX if ax < -MAX_DDX else (MAX_DDX if ax > MAX_DDX else ax)
        ay = -MAX_DDY if ay < -MAX_DDY else (MAX_DDY if ay > MAX_DDY else ay)
        vx = self.vx + ax * DT
        vy = self.vy + ay * DT
        vx -= abs(self.np_random.normal(0.0, PLAYER_NOISE * DT))
        self.vx = 0.0 if vx < 0.0 else (MAX_DX if vx > MAX_DX else vx)
        self.vy = -MAX_DY if vy < -MAX_DY else (MAX_DY if vy > MAX_DY else vy)

    def _jump_to(self, distance, dy0, deviation):
        airtime = 2.0 * dy0 / GRAVITY + 1.0
        dx0 = max(-MAX_DDX, min(MAX_DY - dy0, distance / airtime - self.vx))
        noise = self.np_random.normal(0.0, deviation, 2)
        self._accelerate((dx0 + -abs(noise[0])) / DT, (dy0 + -abs(noise[1])) / DT)

    def _decollide(self, left, bottom, width):
        new_x, new_y = self.x, self.y
        if self.x < left:
            new_x = left - SIZE_X
        elif self.x > left + width - SIZE_X:
            new_x = left + width
        if self.y < bottom:
            new_y = bottom - SIZE_Y
        elif self.y > bottom + PLATFORM_HEIGHT - SIZE_Y:
            new_y = bottom + PLATFORM_HEIGHT
        if new_x == self.x:
            self.vy, self.y = 0.0, new_y
        elif new_y == self.y:
            self.vx, self.x = 0.0, new_x
        elif abs(self.x - new_x) < abs(self.y - new_y):
            self.vx, self.x = 0.0, new_x
        else:
            self.vy, self.y = 0.0, new_y

    def _substep(self, action, parameter):
        """One sub-step of DT: the action (or gravity in the air), the moves, the collisions; returns the
        reward so far in this agent step and whether the episode ends."""
        if self._on_platforms():
            if action == RUN:
                self._accelerate(parameter / DT, 0.0)
            elif action == LEAP:
                self._jump_to(parameter, 25.0, LEAP_DEV)
            else:
                self._jump_to(parameter, 35.0, HOP_DEV)
        else:
            self._accelerate(0.0, -GRAVITY)
        if self._on_platforms() and self.vx > MAX_DX_ON:
            self.vx = MAX_DX_ON
        enemy = self.enemies[1] if self.x > PLATFORMS[1][0] else self.enemies[0]
        x = self.x + self.vx * DT
        self.y += self.vy * DT
        self.x = 0.0 if x < 0.0 else (float(TOTAL_WIDTH) if x > TOTAL_WIDTH else x)
        self.vx *= VELOCITY_DECAY
        enemy.update(self.np_random, DT)
        for left, bottom, width in PLATFORMS:
            if _colliding(self.x, self.y, left, bottom, width, PLATFORM_HEIGHT):
                self._decollide(left, bottom, width)
                self.vx = 0.0
        reward = (self.x - self.start_x) / RIGHT_BOUND
        done = self.y < LOWER_BOUND + PLATFORM_HEIGHT
        for other in self.enemies:
            if _colliding(self.x, self.y, other.x, other.y, SIZE_X, SIZE_Y):
                done = True
        if self.x >= RIGHT_BOUND:
            reward, done = (RIGHT_BOUND - self.start_x) / RIGHT_BOUND, True
        return reward, done

    def step(self, action):
        k = int(action[0])
        parameter = min(max(float(action[1][k][0]), 0.0), float(PARAMETERS_MAX[k]))
        self.start_x = self.x
        remaining, substeps, running = 1.0, 0, True
        while running:
            reward, done = self._substep(k, parameter)
            if k == RUN:
                remaining -= DT
                running = remaining > 0
            else:
                running = not self._on_platforms()
            if done:
                running = False
            substeps += 1
        return (self._features(), substeps), reward, done, False, {}

    def _features(self):
        enemy = self.enemies[1] if self.x > PLATFORMS[1][0] else self.enemies[0]
        if self.x < WIDTH1 + GAP1:
            platform = (WIDTH1, WIDTH2, GAP1, 0.0, 0.0)
        elif self.x < WIDTH1 + GAP1 + WIDTH2 + GAP2:
            platform = (WIDTH2, WIDTH3, GAP2, WIDTH1 + GAP1, 0.0)
        else:
            platform = (WIDTH3, 0.0, 0.0, WIDTH1 + GAP1 + WIDTH2 + GAP2, 0.0)
        state = np.array((self.x, self.vx, enemy.x, enemy.dx, *platform), dtype=np.float64)
        return ((state + SHIFT) / SCALE).astype(np.float32)

    def render(self):
        """The course seen from the side, as an (H, W, 3) uint8 frame of one pixel per unit: the platforms
        grey, the enemies red, the player blue (``render_mode="rgb_array"``; drawn here, not the reference's
        sprites)."""
        if self.render_mode != "rgb_array":
            return None
        height, ground = RENDER_HEIGHT, RENDER_HEIGHT - 60  # the row of height 0
        frame = np.full((height, int(TOTAL_WIDTH), 3), (235, 240, 250), np.uint8)

        def box(x, y, w, h, colour):
            top, bottom = int(round(ground - (y + h))), int(round(ground - y))
            frame[max(top, 0):max(min(bottom, height), 0), max(int(round(x)), 0):max(int(round(x + w)), 0)] = colour

        for left, bottom, width in PLATFORMS:
            box(left, bottom, width, PLATFORM_HEIGHT, (110, 110, 120))
        for enemy in self.enemies:
            box(enemy.x, enemy.y, SIZE_X, SIZE_Y, (200, 40, 40))
        box(self.x, self.y, SIZE_X, SIZE_Y, (40, 80, 220))
        return frame

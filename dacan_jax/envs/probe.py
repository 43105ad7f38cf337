"""A tiny synthetic hybrid-action environment (NumPy) that makes learning testable in seconds.

Each episode is one step (a contextual bandit). The frame shows a context ``c`` in its top half
(the c-th of k vertical strips is lit) and ``n`` targets ``x*`` in [-0.7, 0.7] in vertical strips of its bottom half. The
reward is ``[a_d == c] * (1 - mean_j |a_c^j - x*_j|)``: 1 for the right discrete action and the
right continuous values, nothing for the wrong discrete action, whatever the continuous ones.
A uniform random policy scores about 0.42 / k; the optimum is 1.

``delay=d > 0`` pays that reward d steps later: after the decision come d waiting steps whose
actions do nothing, and the episode terminates after the last one with the reward. A waiting frame
shows the steps waited in its top half and the pending reward in its bottom half (so the state is
Markov), and the reward of the decision reaches it only through d bootstrapped targets: the value
of the decision is gamma^d times the reward, which no one-step target, and no agent that bootstraps
from the wrong network, learns.

``num_continuous=0`` is a discrete probe (reward ``[a_d == c]``, for DDQN) and ``num_discrete=1`` a
continuous one (reward ``1 - mean_j |a_c^j - x*_j|``, for DDPG).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

TARGET_LIMIT = 0.7


class HybridProbeEnv(gym.Env):
    def __init__(self, num_discrete: int = 3, num_continuous: int = 1, size: int = 36, frame_stack: int = 1,
                 delay: int = 0):
        if not 1 <= num_discrete <= 4:
            raise ValueError(f"num_discrete={num_discrete!r}; valid: 1..4")
        if num_continuous not in (0, 1, 2):
            raise ValueError(f"num_continuous={num_continuous!r}; valid: 0, 1 or 2")
        if num_discrete == 1 and num_continuous == 0:
            raise ValueError("num_discrete=1 with num_continuous=0 leaves nothing to learn")
        if not isinstance(delay, int) or delay < 0:
            raise ValueError(f"delay={delay!r}; it must be an integer >= 0")
        self.num_discrete, self.num_continuous, self.size, self.delay = num_discrete, num_continuous, size, delay
        self.observation_space = gym.spaces.Box(0, 255, (size, size, frame_stack), dtype=np.uint8)
        self.action_space = gym.spaces.Tuple(
            (gym.spaces.Discrete(num_discrete), gym.spaces.Box(-1.0, 1.0, (num_continuous,), dtype=np.float32))
        )
        self._context = 0
        self._target = np.zeros(num_continuous)
        self._waited = 0  # waiting steps taken since the decision (0: the decision is next)
        self._pending = 0.0  # the reward earned by the decision, paid after the delay

    def frame(self, context: int, target: np.ndarray) -> np.ndarray:
        frame = np.empty((self.size, self.size), dtype=np.uint8)
        half = self.size // 2
        frame[:half] = 0
        frame[:half, np.array_split(np.arange(self.size), self.num_discrete)[context]] = 255
        frame[half:] = 0
        strips = np.array_split(np.arange(self.size), self.num_continuous) if self.num_continuous else []
        for j, cols in enumerate(strips):
            frame[half:, cols] = np.uint8(round(128 + 127 * target[j] / TARGET_LIMIT * 0.99))
        return frame

    def waiting_frame(self, waited: int, pending: float) -> np.ndarray:
        frame = np.empty((self.size, self.size), dtype=np.uint8)
        half = self.size // 2
        frame[:half] = np.uint8(40 * waited)  # 40..200: never the decision frame's 0/255 strips
        frame[half:] = np.uint8(round(127.5 + 127.5 * min(1.0, max(-1.0, pending))))  # rewards lie in [-0.7, 1]
        return frame

    def _obs(self) -> np.ndarray:
        if self._waited:
            frame = self.waiting_frame(self._waited, self._pending)
        else:
            frame = self.frame(self._context, self._target)
        return np.repeat(frame[..., None], self.observation_space.shape[-1], axis=-1)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        self._context = int(self.np_random.integers(self.num_discrete))
        self._target = self.np_random.uniform(-TARGET_LIMIT, TARGET_LIMIT, self.num_continuous)
        self._waited, self._pending = 0, 0.0
        return self._obs(), {"context": self._context, "target": self._target.copy()}

    def optimal_action(self) -> tuple[int, np.ndarray]:
        return self._context, self._target.astype(np.float32)

    def step(self, action):
        if self._waited:  # a waiting step: the action does nothing
            if self._waited == self.delay:
                return self._obs(), self._pending, True, False, {}
            self._waited += 1
            return self._obs(), 0.0, False, False, {}
        discrete, continuous = action
        continuous = np.asarray(continuous, dtype=np.float64)
        error = float(np.mean(np.abs(continuous - self._target))) if self.num_continuous else 0.0
        reward = float(int(discrete) == self._context) * (1.0 - error)
        if not self.delay:
            return self._obs(), reward, True, False, {}
        self._waited, self._pending = 1, reward
        return self._obs(), 0.0, False, False, {}

"""A tiny synthetic hybrid-action environment (NumPy) that makes learning testable in seconds.

Each episode is one step (a contextual bandit). The frame shows a context ``c`` in its top half
(the c-th of k vertical strips is lit) and ``n`` targets ``x*`` in [-0.7, 0.7] in vertical strips of its bottom half. The
reward is ``[a_d == c] * (1 - mean_j |a_c^j - x*_j|)``: 1 for the right discrete action and the
right continuous values, nothing for the wrong discrete action, whatever the continuous ones.
A uniform random policy scores about 0.42 / k; the optimum is 1.

``num_continuous=0`` is a discrete probe (reward ``[a_d == c]``, for DDQN) and ``num_discrete=1`` a
continuous one (reward ``1 - mean_j |a_c^j - x*_j|``, for DDPG).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

TARGET_LIMIT = 0.7


class HybridProbeEnv(gym.Env):
    def __init__(self, num_discrete: int = 3, num_continuous: int = 1, size: int = 36, frame_stack: int = 1):
        if not 1 <= num_discrete <= 4:
            raise ValueError(f"num_discrete={num_discrete!r}; valid: 1..4")
        if num_continuous not in (0, 1, 2):
            raise ValueError(f"num_continuous={num_continuous!r}; valid: 0, 1 or 2")
        if num_discrete == 1 and num_continuous == 0:
            raise ValueError("num_discrete=1 with num_continuous=0 leaves nothing to learn")
        self.num_discrete, self.num_continuous, self.size = num_discrete, num_continuous, size
        self.observation_space = gym.spaces.Box(0, 255, (size, size, frame_stack), dtype=np.uint8)
        self.action_space = gym.spaces.Tuple(
            (gym.spaces.Discrete(num_discrete), gym.spaces.Box(-1.0, 1.0, (num_continuous,), dtype=np.float32))
        )
        self._context = 0
        self._target = np.zeros(num_continuous)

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

    def _obs(self) -> np.ndarray:
        frame = self.frame(self._context, self._target)
        return np.repeat(frame[..., None], self.observation_space.shape[-1], axis=-1)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        self._context = int(self.np_random.integers(self.num_discrete))
        self._target = self.np_random.uniform(-TARGET_LIMIT, TARGET_LIMIT, self.num_continuous)
        return self._obs(), {"context": self._context, "target": self._target.copy()}

    def optimal_action(self) -> tuple[int, np.ndarray]:
        return self._context, self._target.astype(np.float32)

    def step(self, action):
        discrete, continuous = action
        continuous = np.asarray(continuous, dtype=np.float64)
        error = float(np.mean(np.abs(continuous - self._target))) if self.num_continuous else 0.0
        reward = float(int(discrete) == self._context) * (1.0 - error)
        return self._obs(), reward, True, False, {}

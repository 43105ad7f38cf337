"""N environments stepped together on threads: ViZDoom's engines are separate processes and its
``make_action`` releases the GIL, so N engines step at once while the host waits for the slowest."""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from typing import Callable, Sequence

import gymnasium as gym


class ThreadedEnvs:
    def __init__(self, make_env: Callable[[int], gym.Env], num_envs: int):
        if num_envs < 1:
            raise ValueError(f"num_envs={num_envs!r}; it must be a positive integer")
        self.envs: list[gym.Env] = []
        try:
            for i in range(num_envs):
                self.envs.append(make_env(i))
        except BaseException:
            self.close()
            raise
        self.pool = ThreadPoolExecutor(num_envs, thread_name_prefix="env") if num_envs > 1 else None

    def __len__(self) -> int:
        return len(self.envs)

    def step(self, actions: Sequence) -> list[tuple]:
        """``env_i.step(actions[i])`` for every i, at once; a list of the N step results."""
        if self.pool is None:
            return [self.envs[0].step(actions[0])]
        return list(self.pool.map(lambda pair: pair[0].step(pair[1]), zip(self.envs, actions)))

    def close(self) -> None:
        for env in self.envs:
            env.close()
        if getattr(self, "pool", None) is not None:
            self.pool.shutdown(wait=False)

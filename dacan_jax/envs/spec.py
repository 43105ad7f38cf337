"""What an agent needs to know about an environment, and nothing more."""

from __future__ import annotations

from typing import NamedTuple

import gymnasium as gym


class EnvSpec(NamedTuple):
    obs_shape: tuple[int, ...]  # (height, width, frame_stack), uint8
    num_discrete: int  # k discrete actions
    num_continuous: int  # n continuous actions in [-1, 1]


def spec_from_spaces(observation_space: gym.Space, action_space: gym.Space) -> EnvSpec:
    """Read an :class:`EnvSpec` off ``Tuple(Discrete(k), Box(-1, 1, (n,)))`` or ``Discrete(k)``."""
    if isinstance(action_space, gym.spaces.Tuple):
        discrete, continuous = action_space.spaces
        return EnvSpec(tuple(observation_space.shape), int(discrete.n), int(continuous.shape[0]))
    if isinstance(action_space, gym.spaces.Discrete):
        return EnvSpec(tuple(observation_space.shape), int(action_space.n), 0)
    raise ValueError(f"unsupported action space {action_space}; expected Tuple(Discrete, Box) or Discrete")


def spec_from_env(env: gym.Env) -> EnvSpec:
    return spec_from_spaces(env.observation_space, env.action_space)

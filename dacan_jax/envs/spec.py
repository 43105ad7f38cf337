"""Reading an :class:`~dacan_jax.types.EnvSpec` off a gymnasium environment."""

from __future__ import annotations

import gymnasium as gym

from dacan_jax.types import EnvSpec

__all__ = ["EnvSpec", "spec_from_env", "spec_from_spaces"]


def spec_from_spaces(observation_space: gym.Space, action_space: gym.Space) -> EnvSpec:
    """Read an :class:`EnvSpec` off ``Tuple(Discrete(k), Box(-1, 1, (n,)))`` or ``Discrete(k)``."""
    if isinstance(action_space, gym.spaces.Tuple):
        discrete, continuous = action_space.spaces
        return EnvSpec(tuple(observation_space.shape), int(discrete.n), int(continuous.shape[0]))
    if isinstance(action_space, gym.spaces.Discrete):
        return EnvSpec(tuple(observation_space.shape), int(action_space.n), 0)
    raise ValueError(f"unsupported action space {action_space}; expected Tuple(Discrete, Box) or Discrete")


def spec_from_env(env: gym.Env) -> EnvSpec:
    spec = spec_from_spaces(env.observation_space, env.action_space)
    names = getattr(env, "discrete_action_names", None)
    config = getattr(env, "config", None)
    if names is None or config is None:
        return spec
    return spec._replace(discrete_action_names=tuple(names), max_turn_degrees=config.max_turn_degrees,
                         discretised_turns=config.resolved_discretised_turns(), turn_combine=config.turn_combine)

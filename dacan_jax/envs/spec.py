"""What an agent needs to know about an environment, and nothing more."""

from __future__ import annotations

from typing import NamedTuple

import gymnasium as gym


class EnvSpec(NamedTuple):
    obs_shape: tuple[int, ...]  # (height, width, frame_stack), uint8
    num_discrete: int  # k discrete actions
    num_continuous: int  # n continuous actions in [-1, 1]
    # What the baselines need to map their own actions onto the environment's: the names of the
    # discrete actions (ViZDoom button sets, for DDPG's threshold mapping) and the degrees that a
    # continuous action of 1 turns (for DDQN's discretised turns). None where there are none.
    discrete_action_names: tuple[str, ...] | None = None
    max_turn_degrees: float | None = None
    # How discrete-only agents (DDQN) turn: these offsets in degrees, combined with the discrete
    # actions by "union" or "product" (see ``envs.make_turn_actions``). None: not discretised.
    discretised_turns: tuple[float, ...] | None = None
    turn_combine: str = "union"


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

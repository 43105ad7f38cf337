"""One description of the environment a run trains on, ViZDoom's or any gymnasium id's, built from the
composed config's ``env`` node: the trainer, ``evaluate`` and the policy files read it and nothing else.

``env.id`` unset: the ViZDoom scenario ``env.scenario`` (:class:`~dacan_jax.envs.HybridDoomEnv`, frames).
``env.id`` set: ``gymnasium.make(env.id, **env.kwargs)`` behind
:class:`~dacan_jax.envs.gymnasium_env.HybridActionAdapter` (state vectors, parameterised actions).
"""

from __future__ import annotations

import dataclasses
from typing import Callable, NamedTuple

import gymnasium as gym

from dacan_jax.types import EnvSpec

# The agents that need nothing of ViZDoom's button sets and turn tables (DDQN, DDPG, MADDPG and NNC map
# their actions onto ViZDoom's buttons).
GYMNASIUM_AGENTS = ("dacan", "hybrid_sac", "pdqn", "mpdqn")


class Environment(NamedTuple):
    name: str  # the scenario, or the gymnasium id
    spec: EnvSpec  # what the agents are built from
    make: Callable[..., gym.Env]  # make(seed, render_mode=None): a fresh environment
    frame_shape: tuple[int, ...]  # what one replay slot stores: a frame (H, W[, C]) or a state vector (d,)
    frame_stack: int  # 1 for state vectors
    fps: float  # frames per second of a video of one agent step per frame
    vizdoom: bool


def is_gymnasium(env_conf) -> bool:
    return getattr(env_conf, "id", None) is not None


def env_name(env_conf) -> str:
    return env_conf.id if is_gymnasium(env_conf) else env_conf.scenario


def environment(env_conf, seed: int) -> Environment:
    """The :class:`Environment` of the config's ``env`` node; a gymnasium one is made once here to read its
    spaces (and refused in one line if the adapter cannot use them); no ViZDoom engine starts."""
    if is_gymnasium(env_conf):
        from dacan_jax.envs.gymnasium_env import make_gymnasium

        kwargs = dict(env_conf.kwargs or {})
        probe = make_gymnasium(env_conf.id, kwargs)
        try:
            spec = probe.spec_for_agents()
            fps = float((probe.metadata or {}).get("render_fps") or 30)
        finally:
            probe.close()
        return Environment(env_conf.id, spec,
                           lambda s, render_mode=None: make_gymnasium(env_conf.id, kwargs, s, render_mode),
                           spec.obs_shape, 1, fps, False)
    from dacan_jax import config as config_lib
    from dacan_jax.envs.vizdoom_env import HybridDoomEnv, doom_spec

    env_config = config_lib.to_env_config(env_conf, seed)
    return Environment(env_config.scenario, doom_spec(env_config),
                       lambda s, render_mode=None: HybridDoomEnv(dataclasses.replace(env_config, seed=s), render_mode=render_mode),
                       env_config.frame_shape, env_config.frame_stack, 35 / env_config.frame_skip, True)

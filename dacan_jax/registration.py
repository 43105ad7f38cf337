"""gymnasium ids for the paper's two scenarios: ``gymnasium.make("dacan_jax/DefendTheCenter-v0")`` and
``"dacan_jax/DeadlyCorridor-v0"`` after ``import dacan_jax`` (and the probe environment,
``"dacan_jax/HybridProbe-v0"``, and Platform, ``"dacan_jax/Platform-v0"``); keyword arguments are
:class:`~dacan_jax.envs.DoomEnvConfig` fields (``frame_skip=4``, ``render_hud=True``, ``seed=3``).

The ids are registered with an entry point given by name, so registering them loads no engine.
"""

from __future__ import annotations

import dataclasses

import gymnasium as gym

SCENARIO_IDS = {"DefendTheCenter": "defend_the_center", "DeadlyCorridor": "deadly_corridor"}
# Where the ids differ from DoomEnvConfig's defaults: as the experiment configs (conf/experiment/*.yaml).
ID_DEFAULTS = {"render_hud": True}


def make_doom_env(scenario: str, render_mode: str | None = None, **config):
    """The entry point behind the ids: a :class:`~dacan_jax.envs.HybridDoomEnv` of ``scenario``."""
    from dacan_jax.envs.vizdoom_env import DoomEnvConfig, HybridDoomEnv

    fields = {f.name for f in dataclasses.fields(DoomEnvConfig)} - {"scenario"}
    unknown = sorted(set(config) - fields)
    if unknown:
        raise ValueError(f"unknown keyword {unknown[0]!r} for a dacan_jax environment; valid: {', '.join(sorted(fields))}")
    if isinstance(config.get("discrete_actions"), list):
        config["discrete_actions"] = tuple(config["discrete_actions"])
    return HybridDoomEnv(DoomEnvConfig(scenario=scenario, **{**ID_DEFAULTS, **config}), render_mode=render_mode)


# The project's probe (dacan_jax.envs.probe, frames of size x size flattened to a state vector by
# experiment=gymnasium): a Tuple(Discrete, Box) environment that is not Platform, learnt in seconds.
PROBE_ID = "dacan_jax/HybridProbe-v0"


# Platform (dacan_jax.envs.platform): the hybrid-platform package's Platform-v0, transition for transition, faster.
PLATFORM_ID = "dacan_jax/Platform-v0"


def register() -> None:
    if PLATFORM_ID not in gym.registry:
        gym.register(id=PLATFORM_ID, entry_point="dacan_jax.envs.platform:PlatformEnv", max_episode_steps=200)
    if PROBE_ID not in gym.registry:
        gym.register(id=PROBE_ID, entry_point="dacan_jax.envs.probe:HybridProbeEnv", kwargs={"size": 6, "delay": 1},
                     disable_env_checker=True)
    for name, scenario in SCENARIO_IDS.items():
        env_id = f"dacan_jax/{name}-v0"
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point="dacan_jax.registration:make_doom_env",
                         kwargs={"scenario": scenario}, disable_env_checker=True)

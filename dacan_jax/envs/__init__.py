"""Environments: the hybrid-action ViZDoom environment, its discrete-only view and a probe."""

from dacan_jax.envs.probe import HybridProbeEnv
from dacan_jax.envs.spec import EnvSpec, spec_from_env, spec_from_spaces
from dacan_jax.envs.vizdoom_env import (
    DISCRETE_ACTION_BUTTONS,
    SCENARIO_DISCRETE_ACTIONS,
    DiscretisedTurnEnv,
    DoomEnvConfig,
    HybridDoomEnv,
    available_scenarios,
    doom_spec,
    make_turn_actions,
)

__all__ = [
    "DISCRETE_ACTION_BUTTONS",
    "SCENARIO_DISCRETE_ACTIONS",
    "DiscretisedTurnEnv",
    "DoomEnvConfig",
    "EnvSpec",
    "HybridDoomEnv",
    "HybridProbeEnv",
    "available_scenarios",
    "doom_spec",
    "make_turn_actions",
    "spec_from_env",
    "spec_from_spaces",
]

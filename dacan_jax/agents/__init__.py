"""Agents on one interface: ``make(name, env_spec, config) -> Agent``.

>>> agent = make("dacan", env_spec, DacanConfig())
>>> state = agent.init(jax.random.key(0))
>>> action, noise_state = agent.act(state, obs, agent.init_noise(key), key, True)
>>> state, metrics = agent.update_step(state, batch)
"""

from __future__ import annotations

from typing import Any, Callable

from dacan_jax.agents.base import Action, ActionSpec, Agent, OnlineAndTarget
from dacan_jax.agents.dacan import DacanConfig, DacanState, make_dacan
from dacan_jax.agents.ddpg import DdpgConfig, DdpgState, make_ddpg
from dacan_jax.agents.ddqn import DdqnConfig, DdqnState, make_ddqn
from dacan_jax.agents.hybrid_sac import HybridSacConfig, HybridSacState, make_hybrid_sac
from dacan_jax.agents.maddpg import MaddpgConfig, make_maddpg
from dacan_jax.agents.nnc import NncConfig, NncState, make_nnc
from dacan_jax.agents.pdqn import MpdqnConfig, PdqnConfig, PdqnState, make_mpdqn, make_pdqn
from dacan_jax.types import EnvSpec

# name -> (factory, default config class). Baselines register here too.
REGISTRY: dict[str, tuple[Callable[[EnvSpec, Any], Agent], type]] = {
    "dacan": (make_dacan, DacanConfig),
    "ddqn": (make_ddqn, DdqnConfig),
    "ddpg": (make_ddpg, DdpgConfig),
    "maddpg": (make_maddpg, MaddpgConfig),
    "nnc": (make_nnc, NncConfig),
    "hybrid_sac": (make_hybrid_sac, HybridSacConfig),
    "pdqn": (make_pdqn, PdqnConfig),
    "mpdqn": (make_mpdqn, MpdqnConfig),
}


def make(name: str, env_spec: EnvSpec, config: Any | None = None) -> Agent:
    if name not in REGISTRY:
        raise ValueError(f"unknown agent {name!r}; valid agents: {', '.join(sorted(REGISTRY))}")
    factory, config_cls = REGISTRY[name]
    if config is None:
        config = config_cls()
    if not isinstance(config, config_cls):
        raise ValueError(f"agent {name!r} takes a {config_cls.__name__}, not {type(config).__name__}")
    return factory(env_spec, config)


__all__ = [
    "REGISTRY", "Action", "ActionSpec", "Agent", "DacanConfig", "DacanState", "DdpgConfig", "DdpgState", "DdqnConfig",
    "DdqnState", "HybridSacConfig", "HybridSacState", "MaddpgConfig", "MpdqnConfig", "NncConfig", "NncState", "OnlineAndTarget", "PdqnConfig", "PdqnState", "make", "make_dacan", "make_ddpg",
    "make_ddqn", "make_hybrid_sac", "make_maddpg", "make_mpdqn", "make_nnc", "make_pdqn",
]

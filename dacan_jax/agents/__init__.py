"""Agents on one interface: ``make(name, env_spec, config) -> Agent``.

>>> agent = make("dacan", env_spec, DacanConfig())
>>> state = agent.init(jax.random.key(0))
>>> action, noise_state = agent.act(state, obs, agent.init_noise(key), key, True)
>>> state, metrics = agent.update_step(state, batch)
"""

from __future__ import annotations

from typing import Any, Callable

from dacan_jax.agents.base import Action, Agent, OnlineAndTarget
from dacan_jax.agents.dacan import DacanConfig, DacanState, make_dacan
from dacan_jax.envs.spec import EnvSpec

# name -> (factory, default config class). Baselines register here too.
REGISTRY: dict[str, tuple[Callable[[EnvSpec, Any], Agent], type]] = {
    "dacan": (make_dacan, DacanConfig),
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


__all__ = ["REGISTRY", "Action", "Agent", "DacanConfig", "DacanState", "OnlineAndTarget", "make", "make_dacan"]

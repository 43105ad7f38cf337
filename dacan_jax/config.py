"""Structured configs for the trainer (Hydra). A wrong type or an unknown key fails at composition.

The YAML groups under ``dacan_jax/conf/`` pick values: ``experiment=defend_the_center|deadly_corridor``
and ``agent=dacan|dacan_paper``. ``to_env_config`` and ``to_agent_config`` turn the composed config
into the frozen dataclasses the library takes.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import List, Optional

from hydra.core.config_store import ConfigStore

from dacan_jax.agents import DacanConfig
from dacan_jax.envs import DoomEnvConfig
from dacan_jax.noise import NoiseConfig


@dataclass
class EnvConf:
    scenario: str = "defend_the_center"
    discrete_actions: Optional[List[str]] = None
    num_continuous: int = 1
    max_turn_degrees: float = 10.0
    max_look_degrees: float = 10.0
    frame_skip: int = 4
    frame_stack: int = 4
    frame_height: int = 80
    frame_width: int = 80
    episode_timeout: Optional[int] = None


@dataclass
class NoiseConf:
    kind: str = "simplex"
    scale: float = 0.2
    simplex_frequency: float = 0.1
    ou_theta: float = 0.15
    ou_dt: float = 1.0


@dataclass
class AgentConf:
    name: str = "dacan"
    gamma: float = 0.99
    tau: float = 0.005
    critic_learning_rate: float = 2.5e-4
    actor_learning_rate: float = 2.5e-4
    max_grad_norm: Optional[float] = 10.0
    entropy_coef: float = 0.0
    discrete_epsilon: float = 0.1
    shared_torso: bool = True
    torso_features: int = 1568
    actor_to_critic: int = 1568
    noise: NoiseConf = field(default_factory=NoiseConf)


@dataclass
class TrainConf:
    total_steps: int = 100_000
    learning_starts: int = 5_000
    train_freq: int = 4
    batch_size: int = 32
    log_every_updates: int = 250


@dataclass
class BufferConf:
    capacity: int = 100_000


@dataclass
class CheckpointConf:
    every_steps: int = 10_000
    keep: int = 2
    save_buffer: bool = True


@dataclass
class Config:
    seed: int = 0
    resume: Optional[str] = None
    env: EnvConf = field(default_factory=EnvConf)
    agent: AgentConf = field(default_factory=AgentConf)
    train: TrainConf = field(default_factory=TrainConf)
    buffer: BufferConf = field(default_factory=BufferConf)
    checkpoint: CheckpointConf = field(default_factory=CheckpointConf)


def register() -> None:
    ConfigStore.instance().store(name="base_config", node=Config)


def to_env_config(env: EnvConf, seed: int) -> DoomEnvConfig:
    actions = None if env.discrete_actions is None else tuple(env.discrete_actions)
    fields = {f.name: getattr(env, f.name) for f in dataclasses.fields(EnvConf) if f.name != "discrete_actions"}
    return DoomEnvConfig(discrete_actions=actions, seed=seed, **fields)


def to_agent_config(agent: AgentConf) -> DacanConfig:
    fields = {f.name: getattr(agent, f.name) for f in dataclasses.fields(AgentConf) if f.name not in ("name", "noise")}
    noise = NoiseConfig(**{f.name: getattr(agent.noise, f.name) for f in dataclasses.fields(NoiseConf)})
    return DacanConfig(noise=noise, **fields)


def validate(cfg: Config) -> None:
    """Raise ``ValueError`` with one line naming the bad value; runs before any engine starts."""
    t, b, c = cfg.train, cfg.buffer, cfg.checkpoint
    for name, value in (("train.total_steps", t.total_steps), ("train.train_freq", t.train_freq),
                        ("train.batch_size", t.batch_size), ("train.log_every_updates", t.log_every_updates),
                        ("buffer.capacity", b.capacity), ("checkpoint.every_steps", c.every_steps),
                        ("checkpoint.keep", c.keep)):
        if value < 1:
            raise ValueError(f"{name}={value}; it must be a positive integer")
    if t.learning_starts < 0:
        raise ValueError(f"train.learning_starts={t.learning_starts}; it must be >= 0")
    if t.learning_starts > t.total_steps:
        raise ValueError(f"train.learning_starts={t.learning_starts} is larger than train.total_steps={t.total_steps}")
    if t.batch_size > b.capacity:
        raise ValueError(f"train.batch_size={t.batch_size} is larger than buffer.capacity={b.capacity}")
    to_env_config(cfg.env, cfg.seed).validate()
    to_agent_config(cfg.agent).validate()

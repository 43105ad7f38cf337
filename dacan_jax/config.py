"""Structured configs for the trainer (Hydra). A wrong type or an unknown key fails at composition.

The YAML groups under ``dacan_jax/conf/`` pick values: ``experiment=defend_the_center|deadly_corridor``
and ``agent=dacan|dacan_paper``. ``to_env_config`` and ``to_agent_config`` turn the composed config
into the frozen dataclasses the library takes.
"""

from __future__ import annotations

import dataclasses
import importlib.util
import math
import typing
from dataclasses import dataclass, field
from typing import Any, List, Optional

from hydra.core.config_store import ConfigStore
from omegaconf import MISSING

from dacan_jax.agents import REGISTRY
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
    screen_resolution: str = "RES_160X120"  # the engine's; frames are resized to frame_height x frame_width
    episode_timeout: Optional[int] = None
    discretised_turns: Optional[List[float]] = None  # DDQN's turn offsets in degrees (deadly_corridor: 6)
    discretised_turn_step: Optional[float] = None  # or every multiple of this step (defend_the_center: 0.1)
    turn_combine: str = "union"
    num_envs: int = 1  # engines stepped together, one batched act per step (threads)
    render_hud: bool = False  # the status bar (health, ammo) in the frames
    rgb: bool = False  # RGB frames (3 channels each) instead of grey
    # Rewards are multiplied by this before they reach the replay buffer; returns are reported raw.
    reward_scale: float = 1.0


@dataclass
class NoiseConf:
    kind: str = "simplex"
    scale: float = 0.2
    simplex_frequency: float = 0.1
    ou_theta: float = 0.15
    ou_dt: float = 1.0


def agent_schema(name: str, library_config: type) -> type:
    """The structured config of agent ``name``: its library config's fields (``DacanConfig``, ...),
    typed for OmegaConf, plus ``name``. Generated, so the CLI and the library cannot drift apart."""
    hints = typing.get_type_hints(library_config)
    fields = [("name", str, field(default=name))]
    for f in dataclasses.fields(library_config):
        hint = hints[f.name]
        args = typing.get_args(hint)
        if hint is NoiseConfig:
            fields.append((f.name, NoiseConf, field(default_factory=NoiseConf)))
            continue
        if type(None) in args:  # ``float | None`` -> Optional[float]
            hint = Optional[next(a for a in args if a is not type(None))]
        fields.append((f.name, hint, field(default=f.default)))
    return dataclasses.make_dataclass(f"{library_config.__name__[:-len('Config')]}Conf", fields)


AGENT_SCHEMAS = {name: agent_schema(name, config_cls) for name, (_, config_cls) in REGISTRY.items()}
AgentConf = AGENT_SCHEMAS["dacan"]


@dataclass
class TrainConf:
    total_steps: int = 100_000
    learning_starts: int = 5_000
    train_freq: int = 4
    batch_size: int = 32
    log_every_updates: int = 250
    overlap: bool = False  # act on parameters one update old while the newest update runs
    # Updates with a non-finite loss or gradient are not applied; this many in a row stop the run.
    max_nonfinite_updates: int = 20


@dataclass
class BufferConf:
    capacity: int = 100_000


@dataclass
class CheckpointConf:
    every_steps: int = 10_000
    keep: int = 2
    save_buffer: bool = True


@dataclass
class WandbConf:
    project: str = "dacan_jax"
    entity: Optional[str] = None
    group: Optional[str] = None


LOGGERS = ("tensorboard", "wandb")


@dataclass
class Config:
    seed: int = 0
    resume: Optional[str] = None
    logger: str = "tensorboard"  # or wandb (pip install -e ".[wandb]"): W&B beside metrics.csv and TensorBoard
    wandb: WandbConf = field(default_factory=WandbConf)
    env: EnvConf = field(default_factory=EnvConf)
    agent: Any = MISSING  # one of AGENT_SCHEMAS, chosen by the agent group's YAML
    train: TrainConf = field(default_factory=TrainConf)
    buffer: BufferConf = field(default_factory=BufferConf)
    checkpoint: CheckpointConf = field(default_factory=CheckpointConf)


def register() -> None:
    store = ConfigStore.instance()
    store.store(name="base_config", node=Config)
    for name, schema in AGENT_SCHEMAS.items():  # agent/<name>.yaml lists ``<name>_schema`` in its defaults
        store.store(group="agent", name=f"{name}_schema", node=schema)


HOST_ONLY_ENV_FIELDS = ("num_envs", "reward_scale")  # the trainer's, not the engine's


def to_env_config(env: EnvConf, seed: int) -> DoomEnvConfig:
    fields = {f.name: getattr(env, f.name) for f in dataclasses.fields(EnvConf) if f.name not in HOST_ONLY_ENV_FIELDS}
    for name in ("discrete_actions", "discretised_turns"):
        fields[name] = None if fields[name] is None else tuple(fields[name])
    return DoomEnvConfig(seed=seed, **fields)


# Fields added after runs were saved whose library default is not what those runs did.
VALUES_BEFORE_THE_FIELD = {"n_step": 1, "critic_trunk": 0, "critic_heads": 1}


def to_agent_config(agent):
    """The library config (``DacanConfig``, ``DdqnConfig``, ...) of the composed ``agent`` node."""
    if agent.name not in REGISTRY:
        raise ValueError(f"unknown agent name {agent.name!r}; valid: {', '.join(REGISTRY)}")
    config_cls = REGISTRY[agent.name][1]
    values = {}
    for f in dataclasses.fields(config_cls):
        if f.name not in agent:
            # A run saved before this field existed: the value the code had then, else the library default.
            if f.name in VALUES_BEFORE_THE_FIELD:
                values[f.name] = VALUES_BEFORE_THE_FIELD[f.name]
            continue
        value = getattr(agent, f.name)
        if f.name == "noise":
            value = NoiseConfig(**{n.name: getattr(value, n.name) for n in dataclasses.fields(NoiseConf)})
        values[f.name] = value
    return config_cls(**values)


def validate(cfg: Config) -> None:
    """Raise ``ValueError`` with one line naming the bad value; runs before any engine starts."""
    t, b, c = cfg.train, cfg.buffer, cfg.checkpoint
    for name, value in (("train.total_steps", t.total_steps), ("train.train_freq", t.train_freq),
                        ("train.batch_size", t.batch_size), ("train.log_every_updates", t.log_every_updates),
                        ("buffer.capacity", b.capacity), ("checkpoint.every_steps", c.every_steps),
                        ("checkpoint.keep", c.keep), ("env.num_envs", cfg.env.num_envs),
                        ("train.max_nonfinite_updates", t.max_nonfinite_updates)):
        if value < 1:
            raise ValueError(f"{name}={value}; it must be a positive integer")
    if cfg.seed < 0:
        raise ValueError(f"seed={cfg.seed}; it must be an integer >= 0")
    if cfg.logger not in LOGGERS:
        raise ValueError(f"logger={cfg.logger!r}; valid: {', '.join(LOGGERS)}")
    if cfg.logger == "wandb" and importlib.util.find_spec("wandb") is None:
        raise ValueError("logger=wandb needs the wandb package: pip install -e \".[wandb]\"")
    if t.learning_starts < 0:
        raise ValueError(f"train.learning_starts={t.learning_starts}; it must be >= 0")
    if t.learning_starts > t.total_steps:
        raise ValueError(f"train.learning_starts={t.learning_starts} is larger than train.total_steps={t.total_steps}")
    if b.capacity // cfg.env.num_envs < cfg.env.frame_stack + 2:
        raise ValueError(f"buffer.capacity={b.capacity} is too small for env.num_envs={cfg.env.num_envs}: each engine's "
                         f"buffer needs >= frame_stack + 2 = {cfg.env.frame_stack + 2} slots")
    if not (math.isfinite(cfg.env.reward_scale) and cfg.env.reward_scale > 0):
        raise ValueError(f"env.reward_scale={cfg.env.reward_scale}; it must be a positive finite number")
    if t.batch_size > b.capacity:
        raise ValueError(f"train.batch_size={t.batch_size} is larger than buffer.capacity={b.capacity}")
    to_env_config(cfg.env, cfg.seed).validate()
    to_agent_config(cfg.agent).validate()

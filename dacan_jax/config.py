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
from pathlib import Path
from typing import Any, Dict, List, Optional

from hydra.core.config_store import ConfigStore
from omegaconf import MISSING, ListConfig

from dacan_jax.agents import REGISTRY
from dacan_jax.envs import DoomEnvConfig
from dacan_jax.noise import NoiseConfig


def omegaconf_type(hint):
    """A library field's type as OmegaConf takes it: ``X | None`` -> Optional[X], ``tuple[X, ...]`` -> List[X]."""
    args = typing.get_args(hint)
    if type(None) in args:
        return Optional[omegaconf_type(next(a for a in args if a is not type(None)))]
    if typing.get_origin(hint) is tuple:
        return List[args[0]]
    return hint


def structured(name: str, instance, skip: tuple[str, ...] = (), extra: tuple = ()) -> type:
    """The structured config of a library dataclass, with ``instance``'s values as its defaults: the
    library holds every value once, and the YAML files name only what differs (an experiment's scenario)."""
    hints = typing.get_type_hints(type(instance))
    fields = list(extra)
    for f in dataclasses.fields(instance):
        if f.name in skip:
            continue
        value = getattr(instance, f.name)
        if dataclasses.is_dataclass(value):  # a nested library config (the noise): its own schema
            schema = structured(f"{name}_{f.name}", value)
            fields.append((f.name, schema, field(default_factory=schema)))
        elif isinstance(value, tuple):
            fields.append((f.name, omegaconf_type(hints[f.name]), field(default_factory=lambda v=value: list(v))))
        else:
            fields.append((f.name, omegaconf_type(hints[f.name]), field(default=value)))
    return dataclasses.make_dataclass(name, fields)


NoiseConf = structured("NoiseConf", NoiseConfig())
# The environment's fields but its seed (the run's root seed gives it), and the trainer's own two.
EnvConf = structured("EnvConf", DoomEnvConfig(), skip=("seed",), extra=(
    ("num_envs", int, field(default=1)),  # engines stepped together, one batched act per step (threads)
    ("reward_scale", float, field(default=1.0)),  # rewards times this enter the replay buffer; returns are reported raw
    # ViZDoom only: this much is added to the stored reward for each kill (before reward_scale), a shaping of the
    # training signal; the returns reported, trained on or evaluated, stay the scenario's own.
    ("kill_reward", float, field(default=0.0)),
    # ViZDoom only: this much is taken from the stored reward for each point of health lost (before reward_scale);
    # as kill_reward, the returns reported stay the scenario's own.
    ("damage_penalty", float, field(default=0.0)),
    # ViZDoom only: a curriculum over Doom's skill levels in training. Stage k plays skill skill_curriculum[k] for
    # skill_stage_steps agent steps (an episode takes the stage of the step it starts at), then training goes on at
    # doom_skill (the scenario's own where null), the level that evaluate plays. Empty: no curriculum.
    ("skill_curriculum", List[int], field(default_factory=list)),
    ("skill_stage_steps", int, field(default=0)),
    # A gymnasium id to train on in place of the ViZDoom scenario (experiment=gymnasium), and gym.make's kwargs.
    ("id", Optional[str], field(default=None)),
    ("kwargs", Dict[str, Any], field(default_factory=dict)),
))


def agent_schema(name: str, config, schema_name: str) -> type:
    """The structured config of agent ``name`` with ``config``'s values as defaults (``DacanConfig()``,
    or ``DacanConfig.paper()`` for the ``_paper`` preset), plus ``name``. Generated from the library's
    dataclasses, so that the command line and the library cannot drift apart."""
    return structured(schema_name, config, extra=(("name", str, field(default=name)),))


# agent/<name>.yaml is ``<name>_schema`` (the library's defaults), agent/<name>_paper.yaml is
# ``<name>_paper_schema`` (its ``paper()``): the presets live in the agents' modules, once.
AGENT_SCHEMAS = {f"{name}{suffix}": agent_schema(name, preset(), f"{name.title().replace('_', '')}{suffix.title()}Conf")
                 for name, (_, config_cls) in REGISTRY.items()
                 for suffix, preset in (("", config_cls), ("_paper", config_cls.paper))}


@dataclass
class TrainConf:
    total_steps: int = 100_000
    # Stop after this many finished episodes (the thesis's budget: 2,500), or at total_steps if that comes first.
    total_episodes: Optional[int] = None
    learning_starts: int = 5_000
    train_freq: int = 4
    batch_size: int = 32  # section 10
    log_every_updates: int = 250
    overlap: bool = False  # act on parameters one update old while the newest update runs
    # Updates with a non-finite loss or gradient are not applied; this many in a row stop the run.
    max_nonfinite_updates: int = 20
    # Every this many agent steps (0: never), eval_episodes greedy episodes on validation engine seeds
    # (dacan_jax.loop.VALIDATION_SEED + i, apart from evaluate's 10000 + i): an "eval" row in metrics.csv, and
    # RUN_DIR/best/ keeps the checkpoint whose validation mean is highest so far (evaluate checkpoint=best).
    eval_every_steps: int = 0
    eval_episodes: int = 10


@dataclass
class BufferConf:
    capacity: int = 100_000  # section 10: experience replay max size
    # Prioritized replay (Schaul et al. 2016, proportional): P(i) ~ (|delta_i| + epsilon)^alpha, importance
    # weights (N P(i))^-beta with beta rising to 1 over train.total_steps; DACAN, one engine. Paper: uniform.
    prioritized: bool = False
    priority_alpha: float = 0.6
    priority_beta: float = 0.4
    priority_epsilon: float = 1e-6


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


CONF_DIR = Path(__file__).parent / "conf"


def compose(overrides: typing.Sequence[str] = ()):
    """The trainer's composed config for these command-line overrides, as ``python -m dacan_jax.train`` builds
    it (for notebooks, the benchmark and tests): ``compose(["experiment=platform", "agent=mpdqn"]).agent``."""
    import hydra

    register()
    with hydra.initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        return hydra.compose("config", overrides=list(overrides))


# DDQN's turn table and DDPG's and MADDPG's threshold map have no mapping for continuous walking and strafing.
BUTTON_MAPPED_AGENTS = ("ddqn", "ddpg", "maddpg")
# Agents whose update_step weighs a prioritized batch's TD errors and returns them (metrics["td_error"]).
PRIORITIZED_AGENTS = ("dacan",)

# The reward shaping terms (their fields in env), each with the ViZDoom variable it reads.
SHAPING_FIELDS = {"kill_reward": "kill count", "damage_penalty": "health"}
CURRICULUM_FIELDS = ("skill_curriculum", "skill_stage_steps")
HOST_ONLY_ENV_FIELDS = ("num_envs", "reward_scale", *SHAPING_FIELDS, *CURRICULUM_FIELDS, "id", "kwargs")  # the trainer's


def to_env_config(env: EnvConf, seed: int) -> DoomEnvConfig:
    fields = {f.name: getattr(env, f.name) for f in dataclasses.fields(EnvConf) if f.name not in HOST_ONLY_ENV_FIELDS}
    for name in ("discrete_actions", "discretised_turns", "continuous_buttons"):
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
            value = NoiseConfig(**{n.name: getattr(value, n.name) for n in dataclasses.fields(NoiseConfig)})
        elif isinstance(value, ListConfig):  # a tuple field (P-DQN's initial_parameters)
            value = tuple(value)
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
    if t.eval_every_steps < 0:
        raise ValueError(f"train.eval_every_steps={t.eval_every_steps}; it must be >= 0 (0: no evaluation in training)")
    if t.eval_episodes < 1:
        raise ValueError(f"train.eval_episodes={t.eval_episodes}; it must be a positive integer")
    if t.total_episodes is not None and t.total_episodes < 1:
        raise ValueError(f"train.total_episodes={t.total_episodes}; it must be a positive integer (or null: no episode budget)")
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
    for name in SHAPING_FIELDS:
        if not (math.isfinite(cfg.env[name]) and cfg.env[name] >= 0):
            raise ValueError(f"env.{name}={cfg.env[name]}; it must be a finite number >= 0")
    if t.batch_size > b.capacity:
        raise ValueError(f"train.batch_size={t.batch_size} is larger than buffer.capacity={b.capacity}")
    if b.prioritized:
        from dacan_jax.replay import check_priority_options

        check_priority_options(b.priority_alpha, b.priority_beta, b.priority_epsilon)
        if cfg.agent.name not in PRIORITIZED_AGENTS:
            raise ValueError(f"buffer.prioritized=true needs an agent whose update returns its TD errors; "
                             f"agent={cfg.agent.name} does not (valid: {', '.join(PRIORITIZED_AGENTS)})")
        if cfg.env.num_envs != 1:
            raise ValueError(f"buffer.prioritized=true needs one engine; got env.num_envs={cfg.env.num_envs}")
    to_agent_config(cfg.agent).validate()
    from dacan_jax.envs.factory import GYMNASIUM_AGENTS, is_gymnasium

    if not is_gymnasium(cfg.env):  # the ViZDoom engine's options; a gymnasium run does not read them
        env_config = to_env_config(cfg.env, cfg.seed)
        env_config.validate()
        check_skill_curriculum(cfg.env)
        if env_config.moves_continuously and cfg.agent.name in BUTTON_MAPPED_AGENTS:
            raise ValueError(f"agent={cfg.agent.name} maps its actions onto turns and buttons and cannot walk or strafe "
                             f"continuously (env.continuous_buttons={list(env_config.continuous_buttons)}); valid: "
                             f"dacan, hybrid_sac, nnc")
    else:
        from dacan_jax.envs.gymnasium_env import check_registered

        check_registered(cfg.env.id)
        if b.prioritized:
            raise ValueError(f"buffer.prioritized=true needs ViZDoom's frames; env.id={cfg.env.id!r} gives state vectors")
        for name, variable in SHAPING_FIELDS.items():
            if cfg.env[name]:
                raise ValueError(f"env.{name}={cfg.env[name]} needs ViZDoom's {variable}; env.id={cfg.env.id!r} "
                                 f"has none (use env.{name}=0)")
        if cfg.env.skill_curriculum:
            raise ValueError(f"env.skill_curriculum={list(cfg.env.skill_curriculum)} needs ViZDoom's skill levels; "
                             f"env.id={cfg.env.id!r} has none (use env.skill_curriculum=[])")
        if cfg.agent.name not in GYMNASIUM_AGENTS:
            raise ValueError(f"agent={cfg.agent.name} maps its actions onto ViZDoom's buttons and cannot train on "
                             f"env.id={cfg.env.id!r}; valid there: {', '.join(GYMNASIUM_AGENTS)}")
        if cfg.env.num_envs != 1:
            raise ValueError(f"env.num_envs={cfg.env.num_envs}; a gymnasium environment runs one at a time (env.num_envs=1)")


def check_skill_curriculum(env) -> None:
    """``env.skill_curriculum`` and ``env.skill_stage_steps``: skills 1-5, and a positive stage length with them."""
    from dacan_jax.envs.vizdoom_env import check_skill

    skills, steps = list(env.skill_curriculum), env.skill_stage_steps
    for skill in skills:
        check_skill(f"env.skill_curriculum={skills}: skill", skill)
    if skills and steps < 1:
        raise ValueError(f"env.skill_stage_steps={steps}; with env.skill_curriculum={skills} it must be a positive "
                         f"number of agent steps a stage")
    if steps and not skills:
        raise ValueError(f"env.skill_stage_steps={steps} without env.skill_curriculum; name the stages' skills "
                         f"(env.skill_curriculum=[1,3]) or leave it at 0")

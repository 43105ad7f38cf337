"""The trainer's YAML agent configs compose into the library's configs: defaults and paper presets."""

import hydra
import pytest

from dacan_jax import config as config_lib
from dacan_jax.agents import REGISTRY
from dacan_jax.train import CONF_DIR, group_choices


def compose(*overrides):
    return config_lib.compose(overrides)


def test_every_registered_agent_has_a_default_and_a_paper_yaml():
    assert set(group_choices("agent")) == {n for name in REGISTRY for n in (name, f"{name}_paper")}


@pytest.mark.parametrize("choice", group_choices("agent"))
def test_agent_yaml_equals_the_library_default_or_paper_config(choice):
    paper = choice.endswith("_paper")
    name = choice[: -len("_paper")] if paper else choice
    config_cls = REGISTRY[name][1]
    composed = config_lib.to_agent_config(compose(f"agent={choice}").agent)
    assert composed == (config_cls.paper() if paper else config_cls())


@pytest.mark.parametrize("experiment, turns", [("deadly_corridor", 6), ("defend_the_center", 200)])
def test_experiments_carry_the_papers_discretised_turns(experiment, turns):
    env = config_lib.to_env_config(compose(f"experiment={experiment}").env, seed=0)
    assert len(env.resolved_discretised_turns()) == turns and env.turn_combine == "union"


def test_a_run_saved_before_a_field_existed_gets_the_library_default():
    """evaluate/load_run read a run's saved config.yaml; a field added since then takes its default."""
    from omegaconf import OmegaConf

    from dacan_jax.agents import DacanConfig

    saved = OmegaConf.to_container(compose("agent=dacan", "agent.tau=0.01").agent)
    del saved["discrete_actor_loss"]
    config = config_lib.to_agent_config(OmegaConf.create(saved))
    assert config.tau == 0.01 and config.discrete_actor_loss == DacanConfig().discrete_actor_loss


def test_a_run_saved_before_the_critic_options_keeps_its_critic():
    """Runs saved before n_step, critic_trunk and critic_heads existed used the paper's critic and
    one-step targets: they must restore into that network, not into today's default."""
    from omegaconf import OmegaConf

    saved = OmegaConf.to_container(compose("agent=dacan").agent)
    for name in ("n_step", "critic_trunk", "critic_heads"):
        del saved[name]
    config = config_lib.to_agent_config(OmegaConf.create(saved))
    assert (config.n_step, config.critic_trunk, config.critic_heads) == (1, 0, 1)


def test_every_preset_is_its_library_config():
    """agent/<name>.yaml is the library's default config and agent/<name>_paper.yaml its ``paper()``:
    the values live in the agents' modules only."""
    import hydra

    from dacan_jax import config as config_lib
    from dacan_jax.agents import REGISTRY

    config_lib.register()
    with hydra.initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        for name, (_, config_cls) in REGISTRY.items():
            for preset, expected in ((name, config_cls()), (f"{name}_paper", config_cls.paper())):
                cfg = hydra.compose("config", overrides=[f"agent={preset}"])
                assert cfg.agent.name == name
                assert config_lib.to_agent_config(cfg.agent) == expected, preset
    for path in (CONF_DIR / "agent").glob("*.yaml"):  # no value restated
        assert [line for line in path.read_text().splitlines() if line and not line.startswith(("#", "defaults:", "  - "))] == []


@pytest.mark.parametrize("experiment, kill_reward", [("deadly_corridor", 100.0), ("deadly_corridor_continuous", 100.0),
                                                     ("deadly_corridor_continuous_run", 100.0),
                                                     ("defend_the_center", 0.0), ("platform", 0.0)])
def test_deadly_corridor_and_only_it_pays_a_kill_reward_in_the_stored_reward(experiment, kill_reward):
    """The kill reward is Deadly Corridor's shaping (with its 0.01 reward scale), for every agent and preset;
    Defend The Center already pays a kill, and Platform has no kill count."""
    for agent in ("dacan", "dacan_paper"):
        assert compose(f"experiment={experiment}", f"agent={agent}").env.kill_reward == kill_reward
    assert compose(f"experiment={experiment}", "env.kill_reward=0").env.kill_reward == 0.0


def test_deadly_corridor_continuous_run_is_the_200k_grids_lane_n():
    """experiment=deadly_corridor_continuous_run composes to the overrides that deadly_corridor_200k.sh's lane N
    trained with (n = 3 at running speed, an update every 8 agent steps), and differs from
    deadly_corridor_continuous only there."""
    lane_n = compose("experiment=deadly_corridor_continuous", "env.max_move_forward_backward=50",
                     "env.max_move_left_right=50", "train.train_freq=8")
    assert compose("experiment=deadly_corridor_continuous_run") == lane_n
    walking = compose("experiment=deadly_corridor_continuous")
    assert (walking.env.max_move_forward_backward, walking.env.max_move_left_right, walking.train.train_freq) == (25, 25, 4)

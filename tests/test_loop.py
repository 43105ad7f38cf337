"""The host loop's reward handling: what enters the replay buffer against what is reported."""

import jax
import numpy as np

from dacan_jax.agents import DacanConfig, make
from dacan_jax.envs import HybridProbeEnv, spec_from_env
from dacan_jax.loop import Learner, Schedule, SingleEnv, run_loop
from dacan_jax.replay import ReplayBuffer
from dacan_jax.seeding import SeedStreams


class VariableProbe(HybridProbeEnv):
    """The delayed probe (3 steps an episode) with one ViZDoom-like game variable in ``info``: ``at_reset`` after each
    reset (left out where None), ``after_steps[t]`` after its step t, and ``living`` more reward a step beside the
    probe's own."""

    def __init__(self, variable: str, after_steps: tuple, at_reset: float | None = None, living: float = 0.0):
        super().__init__(num_discrete=2, num_continuous=1, delay=2)
        self.variable, self.after_steps, self.at_reset, self.living = variable, after_steps, at_reset, living

    def reset(self, *, seed=None, options=None):
        self._t = 0
        obs, info = super().reset(seed=seed, options=options)
        return obs, info if self.at_reset is None else dict(info, **{self.variable: self.at_reset})

    def step(self, action):
        obs, reward, terminated, truncated, info = super().step(action)
        info = dict(info, **{self.variable: self.after_steps[self._t]})
        self._t += 1
        return obs, reward + self.living, terminated, truncated, info


def run_three_episodes(env, **shaping):
    """Nine steps (three episodes of the delayed probe) with a reward scale of 0.5 and ``shaping``, no update
    (learning would start after the budget); the result, and the stored rewards, one row an episode."""
    agent = make("dacan", spec_from_env(env), DacanConfig.paper_critic(torso_features=16, actor_to_critic=16))
    buffer = ReplayBuffer(64, env.observation_space.shape[:2], 1, 1)
    schedule = Schedule(total_steps=9, learning_starts=100, train_freq=1, batch_size=4, reward_scale=0.5, **shaping)
    result = run_loop(SingleEnv(env), agent, Learner(agent, agent.init(jax.random.key(0))), buffer, SeedStreams(0),
                      schedule)
    assert result.episode_returns and len(result.episode_returns) == 3 and result.episode_lengths == [3, 3, 3]
    slots = buffer.has_transition[:buffer.total]
    return result, buffer.reward[:buffer.total][slots].reshape(3, 3)


def test_kill_reward_shapes_the_stored_reward_and_not_the_reported_return():
    # a cumulative kill count of 0, 1 and 3 after the steps, and a living reward of 0.25 a step
    result, stored = run_three_episodes(VariableProbe("kills", (0.0, 1.0, 3.0), living=0.25), kill_reward=10.0)
    # each episode's kills 0 -> 1 -> 3 add 0, 10 and 20 before the scale; the raw return has none of it
    raw = stored / 0.5 - np.array([0.0, 10.0, 20.0])
    np.testing.assert_allclose(raw.sum(axis=1), result.episode_returns, atol=1e-5)
    np.testing.assert_allclose(raw[:, :2], 0.25)  # the waiting steps pay only the living reward
    assert all(0.25 * 3 <= r <= 0.25 * 3 + 1 for r in result.episode_returns)


def test_damage_penalty_takes_health_lost_from_the_stored_reward_and_not_the_reported_return():
    # health 100 at the reset, then 80, 90 (a pickup) and -10 (dead: the engine reports health below 0)
    result, stored = run_three_episodes(VariableProbe("health", (80.0, 90.0, -10.0), at_reset=100.0),
                                        damage_penalty=0.25)
    # each episode loses 20 (100 -> 80), gains 10 (unpaid) and loses 90 (down to 0, not to -10); every episode
    # starts again from the reset's 100
    raw = stored / 0.5 + 0.25 * np.array([20.0, 0.0, 90.0])
    np.testing.assert_allclose(raw.sum(axis=1), result.episode_returns, atol=1e-5)
    np.testing.assert_allclose(raw[:, :2], 0.0, atol=1e-6)  # the probe pays only at an episode's last step


class SkillProbe(HybridProbeEnv):
    """The delayed probe (3 steps an episode) that records the skill it is set to before each reset."""

    def __init__(self):
        super().__init__(num_discrete=2, num_continuous=1, delay=2)
        self.doom_skill, self.played = 5, []

    def set_doom_skill(self, skill):
        self.doom_skill = 5 if skill is None else skill

    def reset(self, *, seed=None, options=None):
        self.played.append(self.doom_skill)
        return super().reset(seed=seed, options=options)


def test_a_skill_curriculum_sets_each_episode_the_skill_of_the_stage_it_starts_in():
    schedule = Schedule(total_steps=9, learning_starts=100, train_freq=1, batch_size=4, skill_curriculum=(1, 3),
                        skill_stage_steps=4)
    assert [schedule.skill_at(s) for s in (0, 3, 4, 7, 8, 100)] == [1, 1, 3, 3, None, None]
    assert Schedule(total_steps=9, learning_starts=1, train_freq=1, batch_size=4).skill_at(0) is None
    env = SkillProbe()
    agent = make("dacan", spec_from_env(env), DacanConfig.paper_critic(torso_features=16, actor_to_critic=16))
    result = run_loop(SingleEnv(env), agent, Learner(agent, agent.init(jax.random.key(0))),
                      ReplayBuffer(64, env.observation_space.shape[:2], 1, 1), SeedStreams(0), schedule)
    assert result.episode_lengths == [3, 3, 3]
    # episodes start at steps 0, 3 and 6 (stages 0, 0, 1); the reset after the budget's last step is at step 9
    assert env.played == [1, 1, 3, 5]

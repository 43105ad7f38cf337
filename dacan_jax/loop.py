"""The host loop that every trainer in the project runs: the command line (``dacan_jax.train``), the
probe learning tests, the notebook and the benchmark's trainer row.

:func:`run_loop` steps N environments with one batched, jitted ``act`` a step (the one value the
host fetches from the device each step), adds each transition to the NumPy replay buffer, and runs
the jitted ``update_step`` every ``train_freq`` agent steps once ``learning_starts`` transitions are
in. Every random stream comes from a :class:`~dacan_jax.seeding.SeedStreams`. What differs between
the loop's users (a run log, checkpoints, a progress bar, stop signals) comes in as
:class:`Callbacks`; :func:`collect_and_learn` is the loop over one environment with no callbacks
but an episode list, for tests and notebooks.
"""

from __future__ import annotations

import dataclasses
import functools
import os
import time
import warnings
from typing import Any, Callable, NamedTuple, Sequence

import gymnasium as gym
import jax
import jax.numpy as jnp
import numpy as np

from dacan_jax.agents.base import Agent, jit
from dacan_jax.faults import EngineFailure
from dacan_jax.seeding import SeedStreams


@dataclasses.dataclass(frozen=True)
class Schedule:
    """When the loop acts, updates, logs and checkpoints, in agent steps (transitions, summed over
    the environments) and updates."""

    total_steps: int
    learning_starts: int
    train_freq: int
    batch_size: int
    log_every_updates: int = 100
    checkpoint_every: int = 0  # 0: never (Callbacks.on_checkpoint is not called)
    reward_scale: float = 1.0  # rewards are stored scaled; returns are reported raw
    total_episodes: int | None = None  # stop after this many finished episodes too (None: steps only)
    kill_reward: float = 0.0  # added to the stored (not the reported) reward per kill, from info["kills"]
    damage_penalty: float = 0.0  # taken from the stored reward per point of health lost, from info["health"]
    # ViZDoom's skill level by stage of skill_stage_steps agent steps, then the environment's own (env.skill_curriculum)
    skill_curriculum: tuple[int, ...] = ()
    skill_stage_steps: int = 0

    def skill_at(self, step: int) -> int | None:
        """The skill an episode starting at ``step`` plays: its stage's, or None (the environment's own) after
        the last stage or without a curriculum."""
        if not self.skill_curriculum:
            return None
        stage = step // self.skill_stage_steps
        return self.skill_curriculum[stage] if stage < len(self.skill_curriculum) else None

    def finished(self, position: "Position") -> bool:
        """Whether a run at ``position`` has used its budget: ``total_steps``, or ``total_episodes`` when set."""
        return position.step >= self.total_steps or (
            self.total_episodes is not None and position.episodes >= self.total_episodes)


@dataclasses.dataclass
class Position:
    """Where a run stands: a fresh run starts at zero, a resumed one at its checkpoint's counters."""

    step: int = 0  # agent steps taken
    episodes: int = 0  # episodes finished
    updates: int = 0  # update_step calls


class EpisodeEnd(NamedTuple):
    step: int  # agent steps when it ended
    episode: int  # its number, from 1
    env_index: int
    episode_return: float  # raw, unscaled
    length: int
    info: dict  # the environment's last info (kills, health, ammo on ViZDoom)


@dataclasses.dataclass
class Callbacks:
    """What the loop's user does beside the loop; every one is optional.

    ``on_action(continuous)``: the continuous actions the environments executed this step.
    ``on_episode(EpisodeEnd)``: an episode ended (before its environment is reset).
    ``on_update(updates, metrics)``: after every update, its metrics still on the device.
    ``on_log(step, updates, metrics, steps_per_s)``: every ``log_every_updates`` updates.
    ``on_checkpoint(step)``: every ``checkpoint_every`` agent steps.
    ``on_step(step)``: after each batched step. ``should_stop()``: checked after each batched step.
    """

    on_action: Callable[[np.ndarray], None] | None = None
    on_episode: Callable[[EpisodeEnd], None] | None = None
    on_update: Callable[[int, dict], None] | None = None
    on_log: Callable[[int, int, dict, float], None] | None = None
    on_checkpoint: Callable[[int], None] | None = None
    on_step: Callable[[int], None] | None = None
    should_stop: Callable[[], bool] | None = None


@dataclasses.dataclass
class LoopResult:
    state: Any  # the newest training state
    position: Position
    episode_returns: list[float]  # of the episodes finished in this call, raw
    episode_lengths: list[int]
    stopped: bool = False  # should_stop() said so
    failure: str | None = None  # why the loop could not go on (an engine that keeps failing, diverged actions)
    state_is_sound: bool = True  # False when the failure leaves a state not worth saving

    @property
    def steps(self) -> int:
        return self.position.step


class SingleEnv:
    """One gymnasium environment in the shape :func:`run_loop` steps (``envs``, ``step``, ``len``)."""

    def __init__(self, env: gym.Env):
        self.envs = [env]

    def __len__(self) -> int:
        return 1

    def step(self, actions: Sequence) -> list[tuple]:
        return [self.envs[0].step(actions[0])]


def update_due(step: int, learning_starts: int, train_freq: int, buffer) -> bool:
    """After ``step`` agent steps: update every ``train_freq`` steps once ``learning_starts`` is reached."""
    return step >= learning_starts and step % train_freq == 0 and buffer.can_sample()


def request_acting_device() -> None:
    """Ask JAX for a second CPU device to act on (``jax_num_cpu_devices``), which it grants only
    before its backends start: call it before any JAX operation. Afterwards it does nothing and
    :func:`acting_device` finds the devices there are; so it does where XLA_FLAGS already sets
    the CPU device count (``--xla_force_host_platform_device_count``)."""
    if "xla_force_host_platform_device_count" in os.environ.get("XLA_FLAGS", ""):
        return
    try:
        jax.config.update("jax_num_cpu_devices", max(2, jax.config.jax_num_cpu_devices))
    except RuntimeError:  # the backends are running
        pass


def acting_device(update_device: jax.Device) -> jax.Device | None:
    """A device to act on while ``update_device`` runs an update: another device of its platform,
    else the host CPU when the update runs on an accelerator; None when there is none.

    A separate device is what lets the two run at once: the CPU client (and a GPU's stream) runs
    the programs of one device one after another, so an act queued behind an update waits for it.
    """
    others = [d for d in jax.devices(update_device.platform) if d != update_device]
    if others:
        return others[0]
    if update_device.platform != "cpu":
        return jax.devices("cpu")[0]
    return None


class Learner:
    """The training state, the state that ``act`` reads, and the update between them.

    ``overlap=False``: ``act`` reads the newest state, so the step after an update waits for it.
    ``overlap=True``: ``act`` reads a copy of the online parameters from before the newest update
    (one update old), kept on :attr:`acting_device`, so the engine steps and ``act`` runs there
    while that update computes (JAX dispatches it asynchronously, and the engine releases the GIL).
    The copy holds only what ``act`` reads (online parameters, step), so the update can still donate
    the full state. Whatever else ``act`` takes as a JAX array (noise states, keys) is made there
    too (:meth:`place`, :meth:`init_noise`). Without a second device (:func:`request_acting_device`
    came too late) it acts on the update's device, one update old still but waiting for each
    update, and says so.
    """

    def __init__(self, agent: Agent, state: Any, overlap: bool = False):
        self.overlap = overlap
        self._update = agent.update_step
        self.state = state
        self.update_device = next(iter(jax.tree.leaves(state.params.online)[0].devices()))
        self.acting_device = None
        if overlap:
            self.acting_device = acting_device(self.update_device)
            if self.acting_device is None:
                warnings.warn("train.overlap=true found no second device to act on (JAX's backends started before "
                              "dacan_jax.loop.request_acting_device() was called): each act will wait for the "
                              "update before it", stacklevel=2)
        self.acting = self._acting_copy(state) if overlap else state
        self._init_noise = jax.jit(agent.init_noise)

    def place(self, tree):
        """``tree`` on the device that ``act`` runs on (unchanged unless acting has a device of its own).
        Keys to split for ``act`` belong there too: an operation on the update's device, however
        small, waits for the update."""
        return tree if self.acting_device is None else jax.device_put(tree, self.acting_device)

    def init_noise(self, key):
        """A fresh exploration-noise state, computed where ``act`` runs (``key`` placed there)."""
        return self._init_noise(self.place(key))

    @staticmethod
    @jax.jit
    def _copy(state):
        # The agents' state contract, (params: OnlineAndTarget, opt_states, step, key): ``act`` reads the
        # online parameters and the step; the targets and the optimizer states stay behind.
        online = jax.tree.map(jnp.copy, state.params.online)
        return state._replace(params=state.params._replace(online=online, target=None), opt_states=None,
                              step=jnp.copy(state.step), key=jnp.copy(state.key))

    def _acting_copy(self, state):
        # Copied on the update's device first: the update donates ``state``, and the copy's own
        # buffers can then move to the acting device whenever the update before this one is done.
        return self.place(self._copy(state))

    def update(self, batch) -> dict:
        if self.overlap:
            self.acting = self._acting_copy(self.state)  # dispatched before the update that donates state
        self.state, metrics = self._update(self.state, batch)
        if not self.overlap:
            self.acting = self.state
        return metrics


def run_loop(envs, agent: Agent, learner: Learner, buffer, streams: SeedStreams, schedule: Schedule,
             callbacks: Callbacks | None = None, start: Position | None = None) -> LoopResult:
    """Act, store and learn until ``schedule.total_steps`` agent steps, or until the
    ``schedule.total_episodes``-th finished episode where that is set; returns the new state.

    ``envs``: N environments with ``.envs``, ``len()`` and ``step(actions) -> [(obs, r, term, trunc,
    info)]`` (:class:`~dacan_jax.envs.vector.ThreadedEnvs`, or :class:`SingleEnv`); with several,
    ``buffer`` is a :class:`~dacan_jax.replay.ReplayPool` and engine i's transitions go to its part.
    ``learner``: the state and its update (:class:`Learner`). ``start``: the counters to go on from,
    updated in place as the loop goes (the callbacks may read it).

    Engine i starts episode number ``start.episodes + i``, and every new episode takes the next free
    number, whose ``streams.episode_seed`` resets its environment and whose key starts its noise
    process. The acting keys fold the step counter into ``streams.act_key()``, so that a resumed
    run draws the streams an uninterrupted one would have. The loop ends early when
    ``callbacks.should_stop()`` says so, when an engine keeps failing, or when the policy's continuous
    action is not finite (its parameters have diverged); the result says which.
    """
    callbacks = callbacks or Callbacks()
    position = start if start is not None else Position()  # updated in place: callbacks may read it
    n = len(envs)
    act_key = streams.act_key()
    noise_key = learner.place(streams.noise_key())  # fold_in runs where act runs

    @jit
    def act(state, obs, noise_state, step):
        """One act for all engines: the agent's act vmapped over observations, noise states and keys.
        The keys derive from the step counter, in here because PRNG ops run eagerly outside jit cost
        about a millisecond each on the host."""
        keys = jax.random.split(jax.random.fold_in(act_key, step), n)
        return jax.vmap(agent.pure_act, in_axes=(None, 0, 0, 0, None))(state, obs, noise_state, keys, True)

    def new_noise(episode: int):
        return learner.init_noise(jax.random.fold_in(noise_key, episode))

    def reset(i: int, episode: int, step: int):
        env = envs.envs[i]
        if schedule.skill_curriculum:
            env.set_doom_skill(schedule.skill_at(step))
        return env.reset(seed=streams.episode_seed(episode))

    obs, noise, health_before = [], [], []  # health_before: each episode's health at its last step (damage_penalty)
    for i in range(n):
        first_obs, first_info = reset(i, position.episodes + i, position.step)
        obs.append(first_obs)
        health_before.append(first_info.get("health"))
        noise.append(new_noise(position.episodes + i))
    next_episode = position.episodes + n
    noise_state = jax.tree.map(lambda *xs: jnp.stack(xs), *noise)
    episode_return, episode_length = [0.0] * n, [0] * n
    returns, lengths = [], []
    add = [buffer.add] if n == 1 else [functools.partial(buffer.add, i) for i in range(n)]
    end = [buffer.end_episode] if n == 1 else [functools.partial(buffer.end_episode, i) for i in range(n)]
    for end_open_episode in end:  # an episode left open by an earlier loop on this buffer: its engine was reset
        end_open_episode()
    newest_frame = buffer.newest_frame
    # The schedule as plain locals: attribute reads in this loop add up over a million steps.
    total_steps, train_freq, batch_size = schedule.total_steps, schedule.train_freq, schedule.batch_size
    learning_starts, log_every, checkpoint_every = schedule.learning_starts, schedule.log_every_updates, schedule.checkpoint_every
    reward_scale, kill_reward, damage_penalty = schedule.reward_scale, schedule.kill_reward, schedule.damage_penalty
    kills_so_far = [0.0] * n  # each episode's kill count at its last step, for the kill_reward shaping
    total_episodes = schedule.total_episodes if schedule.total_episodes is not None else float("inf")
    step, updates = position.step, position.updates
    rate_step, rate_time = step, time.perf_counter()
    result = LoopResult(None, position, returns, lengths)
    # Prioritized replay: the newest update's (sampled indices, TD errors), sent to the buffer before the next
    # sample (when they are ready, so the host does not wait for the update), a checkpoint, or the loop's end.
    prioritized, pending = getattr(buffer, "prioritized", False), None

    def update_priorities(pending):
        if pending is not None:
            buffer.update_priorities(pending[0], np.asarray(pending[1]))
        return None

    while step < total_steps and position.episodes < total_episodes:
        action, noise_state = act(learner.acting, np.stack(obs), noise_state, np.int32(step))
        discrete, continuous = np.asarray(action.discrete), np.asarray(action.continuous)  # the one fetch
        if not np.isfinite(continuous).all():  # finite updates can still diverge (a learning rate far too large)
            result.failure = (f"the policy's continuous action is {continuous.tolist()} at step {step}: its "
                              f"parameters have diverged")
            result.state_is_sound = False
            break
        env_actions = [agent.to_env_action(int(discrete[i]), continuous[i]) for i in range(n)]
        try:
            results = envs.step(env_actions)
        except EngineFailure as error:
            result.failure = f"{error}; stopped at step {step}"
            break
        if callbacks.on_action is not None:
            callbacks.on_action(np.concatenate([a_c for _, a_c in env_actions]))
        done_envs = []
        for i, (next_obs, reward, terminated, truncated, info) in enumerate(results):
            if step >= total_steps or position.episodes >= total_episodes:
                break  # the last step's other engines: their transitions would overshoot the budget
            if info.get("engine_restart"):
                # The engine died: this step is a placeholder (the old observation, reward 0), not a
                # transition. The episode ends on the last real observation, as a truncation does.
                end[i](newest_frame(obs[i]))
            else:
                stored = reward
                if kill_reward:
                    kills = float(info["kills"])
                    stored += kill_reward * (kills - kills_so_far[i])
                    kills_so_far[i] = kills
                if damage_penalty:
                    health = max(float(info["health"]), 0.0)  # the engine reports a dead player's health below 0
                    if health_before[i] is not None:
                        stored -= damage_penalty * max(health_before[i] - health, 0.0)  # pickups are not paid
                    health_before[i] = health
                add[i](newest_frame(obs[i]), int(discrete[i]), continuous[i], stored * reward_scale, terminated,
                       truncated, newest_frame(next_obs))
            step += 1
            obs[i] = next_obs
            episode_return[i] += reward
            episode_length[i] += 1
            if terminated or truncated:
                position.episodes += 1
                returns.append(episode_return[i])
                lengths.append(episode_length[i])
                if callbacks.on_episode is not None:
                    callbacks.on_episode(EpisodeEnd(step, position.episodes, i, episode_return[i], episode_length[i], info))
                try:
                    obs[i], reset_info = reset(i, next_episode, step)
                    health_before[i] = reset_info.get("health")
                except EngineFailure as error:
                    result.failure = f"{error}; stopped at step {step}"
                    break
                done_envs.append((i, next_episode))
                next_episode += 1
                episode_return[i], episode_length[i], kills_so_far[i] = 0.0, 0, 0.0
            if update_due(step, learning_starts, train_freq, buffer):
                if prioritized:  # the update before this one is done by now: its TD errors set its priorities
                    pending = update_priorities(pending)
                metrics = learner.update(buffer.sample(batch_size))
                if prioritized:
                    pending = (buffer.last_sampled, metrics.pop("td_error"))
                updates += 1  # counted here: reading learner.state.step would wait for the update
                if callbacks.on_update is not None:
                    callbacks.on_update(updates, metrics)
                if updates % log_every == 0 and callbacks.on_log is not None:
                    now = time.perf_counter()
                    rate = (step - rate_step) / max(now - rate_time, 1e-9)
                    rate_step, rate_time = step, now
                    position.step, position.updates = step, updates
                    callbacks.on_log(step, updates, metrics, rate)
            if checkpoint_every and step % checkpoint_every == 0 and callbacks.on_checkpoint is not None:
                pending = update_priorities(pending)
                position.step, position.updates = step, updates
                callbacks.on_checkpoint(step)
        position.step, position.updates = step, updates
        if result.failure is not None:
            break
        for i, episode in done_envs:  # a fresh noise process for each new episode
            noise_state = jax.tree.map(lambda all_, new: all_.at[i].set(new), noise_state, new_noise(episode))
        if callbacks.on_step is not None:
            callbacks.on_step(step)
        if callbacks.should_stop is not None and callbacks.should_stop():
            result.stopped = True
            break
    update_priorities(pending)
    position.step, position.updates = step, updates
    result.state = learner.state
    return result


def collect_and_learn(env: gym.Env, agent: Agent, state: Any, buffer, seed: int, total_steps: int,
                      learning_starts: int, train_freq: int, batch_size: int, overlap: bool = False,
                      log_every_updates: int = 100, callbacks: Callbacks | None = None) -> LoopResult:
    """:func:`run_loop` over one environment from ``state``, the streams of root ``seed``; the result
    lists the episodes' returns and lengths. ``overlap``: act on parameters one update old while the
    newest update runs (see :class:`Learner`)."""
    schedule = Schedule(total_steps, learning_starts, train_freq, batch_size, log_every_updates)
    learner = Learner(agent, state, overlap)
    return run_loop(SingleEnv(env), agent, learner, buffer, SeedStreams(seed), schedule, callbacks)


# The engine seeds of greedy episodes: evaluate plays episode i on TEST_SEED + i; the evaluations in training
# (train.eval_every_steps) play VALIDATION_SEED + i, so that the checkpoint they pick is tested on other episodes.
TEST_SEED = 10_000
VALIDATION_SEED = 20_000


def greedy_episodes(env: gym.Env, agent: Agent, state: Any, episodes: int, seed: int = TEST_SEED,
                    record_first: bool = False, check_stop: Callable[[], None] | None = None,
                    on_step: Callable[[int, tuple, dict], None] | None = None
                    ) -> tuple[list[dict], list[np.ndarray]]:
    """Run ``episodes`` episodes of the greedy policy (no noise, argmax discrete action).

    Returns one dict per episode (``return``, ``length`` and ``kills`` where the env reports them)
    and, with ``record_first``, the first episode's frames from ``env.render()``. ``check_stop`` is
    called before every step (:meth:`dacan_jax.faults.StopSignals.check`): a stop that landed inside code
    whose exceptions Python ignores (a garbage collector callback) is delivered again by ``StopSignals``, and
    the request it recorded is honoured here at the latest. ``on_step(episode, env_action, info)`` is called
    after every step with the action the environment took and the info it returned.
    """
    key = jax.random.key(seed)
    noise_state = agent.init_noise(key)
    results, frames = [], []
    for episode in range(episodes):
        obs, info = env.reset(seed=seed + episode)
        record = record_first and episode == 0
        if record:
            frames.append(env.render())
        done, total, length = False, 0.0, 0
        while not done:
            if check_stop is not None:
                check_stop()
            action, noise_state = agent.act(state, obs, noise_state, key, False)
            env_action = agent.to_env_action(int(action.discrete), np.asarray(action.continuous))
            obs, reward, terminated, truncated, info = env.step(env_action)
            if on_step is not None:
                on_step(episode, env_action, info)
            total += float(reward)
            length += 1
            done = terminated or truncated
            if record:
                frames.append(env.render())
        results.append({"return": total, "length": length, **({"kills": info["kills"]} if "kills" in info else {})})
    return results, frames


def evaluate_greedy(env: gym.Env, agent: Agent, state: Any, episodes: int, seed: int = TEST_SEED) -> np.ndarray:
    """Returns of ``episodes`` episodes of the greedy policy."""
    results, _ = greedy_episodes(env, agent, state, episodes, seed)
    return np.asarray([r["return"] for r in results])

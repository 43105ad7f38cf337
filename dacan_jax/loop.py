"""The host loop: step a hybrid-action environment with the jitted ``act``, fill the NumPy replay
buffer, and run the jitted ``update_step`` every ``train_freq`` steps after ``learning_starts``.

The device is asked for the action each step and for nothing else; metrics stay on the device
and are returned as a list of device dicts for the caller to fetch when it wants them.
"""

from __future__ import annotations

import dataclasses
import os
import warnings
from typing import Any, Callable, NamedTuple

import gymnasium as gym
import jax
import jax.numpy as jnp
import numpy as np

from dacan_jax.agents.base import Agent
from dacan_jax.replay import ReplayBuffer


class StepResult(NamedTuple):
    next_obs: np.ndarray
    reward: float
    terminated: bool
    truncated: bool
    info: dict
    noise_state: Any


def act_and_store(agent: Agent, state: Any, env: gym.Env, buffer: ReplayBuffer, obs, noise_state, key) -> StepResult:
    """One exploring agent step: the jitted ``act`` (the only device fetch), ``env.step``, ``buffer.add``."""
    action, noise_state = agent.act(state, obs, noise_state, key, True)
    discrete, continuous = int(action.discrete), np.asarray(action.continuous)
    next_obs, reward, terminated, truncated, info = env.step(agent.to_env_action(discrete, continuous))
    buffer.add(buffer.newest_frame(obs), discrete, continuous, reward, terminated, truncated, buffer.newest_frame(next_obs))
    return StepResult(next_obs, reward, terminated, truncated, info, noise_state)


@jax.jit
def split_key(key: jax.Array) -> tuple[jax.Array, jax.Array]:
    """``key, subkey = jax.random.split(key)`` as one compiled call, the same keys: 12 us a step, where
    the eager split and its unpacking take 65."""
    key, subkey = jax.random.split(key)
    return key, subkey


def update_due(step: int, learning_starts: int, train_freq: int, buffer: ReplayBuffer) -> bool:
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
        # The agents' state contract: ``params`` (OnlineAndTarget), ``step`` and ``key``, whatever the
        # other fields (optimizer states) are called; ``act`` reads only these.
        online = jax.tree.map(jnp.copy, state.params.online)
        others = {name: None for name in state._fields if name not in ("params", "step", "key")}
        return state._replace(params=state.params._replace(online=online, target=None), step=jnp.copy(state.step),
                              key=jnp.copy(state.key), **others)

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


@dataclasses.dataclass
class LoopResult:
    state: Any
    episode_returns: list[float]
    episode_lengths: list[int]
    metrics: list[dict]  # device values from the last update of each logging interval
    steps: int


def collect_and_learn(
    env: gym.Env,
    agent: Agent,
    state: Any,
    buffer: ReplayBuffer,
    key: jax.Array,
    total_steps: int,
    learning_starts: int,
    train_freq: int,
    batch_size: int,
    metrics_every: int = 100,
    seed: int = 0,
    on_episode: Callable[[int, float, int, dict], None] | None = None,
    overlap: bool = False,
) -> LoopResult:
    """Train for ``total_steps`` environment steps; returns the new state and per-episode returns.
    ``overlap``: act on parameters one update old while the newest update runs (see :class:`Learner`)."""
    learner = Learner(agent, state, overlap)
    obs, info = env.reset(seed=seed)
    key, k_noise = split_key(learner.place(key))
    noise_state = learner.init_noise(k_noise)
    episode_return, episode_length = 0.0, 0
    returns, lengths, logged = [], [], []
    updates = 0
    for step in range(total_steps):
        key, k_act = split_key(key)
        next_obs, reward, terminated, truncated, info, noise_state = act_and_store(
            agent, learner.acting, env, buffer, obs, noise_state, k_act
        )
        episode_return += reward
        episode_length += 1
        obs = next_obs
        if terminated or truncated:
            returns.append(episode_return)
            lengths.append(episode_length)
            if on_episode is not None:
                on_episode(step + 1, episode_return, episode_length, info)
            obs, info = env.reset()
            key, k_noise = split_key(key)
            noise_state = learner.init_noise(k_noise)
            episode_return, episode_length = 0.0, 0
        if update_due(step + 1, learning_starts, train_freq, buffer):
            metrics = learner.update(buffer.sample(batch_size))
            updates += 1
            if updates % metrics_every == 0:
                logged.append(metrics)
    return LoopResult(learner.state, returns, lengths, logged, total_steps)


def greedy_episodes(env: gym.Env, agent: Agent, state: Any, episodes: int, seed: int = 10_000,
                    record_first: bool = False) -> tuple[list[dict], list[np.ndarray]]:
    """Run ``episodes`` episodes of the greedy policy (no noise, argmax discrete action).

    Returns one dict per episode (``return``, ``length`` and ``kills`` where the env reports them)
    and, with ``record_first``, the first episode's frames from ``env.render()``.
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
            action, noise_state = agent.act(state, obs, noise_state, key, False)
            obs, reward, terminated, truncated, info = env.step(agent.to_env_action(int(action.discrete), np.asarray(action.continuous)))
            total += float(reward)
            length += 1
            done = terminated or truncated
            if record:
                frames.append(env.render())
        results.append({"return": total, "length": length, **({"kills": info["kills"]} if "kills" in info else {})})
    return results, frames


def evaluate_greedy(env: gym.Env, agent: Agent, state: Any, episodes: int, seed: int = 10_000) -> np.ndarray:
    """Returns of ``episodes`` episodes of the greedy policy."""
    results, _ = greedy_episodes(env, agent, state, episodes, seed)
    return np.asarray([r["return"] for r in results])

"""Any gymnasium environment with a hybrid action space, as the agents see one.

:class:`HybridActionAdapter` wraps an environment whose action space is

- ``Tuple(Discrete(k), Box(n))``: one continuous vector shared by every discrete action, or
- ``Tuple(Discrete(k), Tuple(Box(n_1), ..., Box(n_k)))``: a parameter block per discrete action, as
  Platform's (Masson, Ranchod and Konidaris 2016) run, hop and leap each take one parameter,

and gives the agents the action space they all take, ``Tuple(Discrete(k), Box(-1, 1, (n,)))`` with
n = n_1 + ... + n_k: the blocks are concatenated (:attr:`parameter_blocks` says which of the n entries
belong to which discrete action, for MP-DQN), and each entry in [-1, 1] is scaled affinely to its Box's
bounds on the way to the environment, which gets every block (and uses the chosen one).

Observations: a ``Box`` observation becomes a float32 vector (flattened), scaled to [-1, 1] where its
bounds are finite; a ``Tuple`` observation keeps its Box parts, concatenated, and drops its Discrete
parts (Platform's second part is the number of simulation steps the last action took, which the
literature's agents do not read either); the dropped parts are named in :attr:`dropped`. Any other
space is refused before training with :class:`UnsupportedSpace`, one line that names it.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from dacan_jax.types import EnvSpec


class UnsupportedSpace(ValueError):
    """An action or observation space the adapter cannot give the agents."""


def _finite_box(space: gym.spaces.Box) -> bool:
    return bool(np.all(np.isfinite(space.low)) and np.all(np.isfinite(space.high)))


class HybridActionAdapter(gym.Wrapper):
    def __init__(self, env: gym.Env, name: str | None = None):
        super().__init__(env)
        name = name or str(getattr(env.spec, "id", type(env).__name__))
        self.name = name
        space = env.action_space
        if not (isinstance(space, gym.spaces.Tuple) and len(space.spaces) == 2
                and isinstance(space.spaces[0], gym.spaces.Discrete)):
            raise UnsupportedSpace(f"{name}: action space {space} is not hybrid; dacan_jax takes Tuple(Discrete(k), "
                                   f"Box(n)) or Tuple(Discrete(k), Tuple(Box, ..., Box)) (one parameter block per action)")
        discrete, parameters = space.spaces
        self.num_discrete = int(discrete.n)
        if isinstance(parameters, gym.spaces.Box):
            boxes, self.blocked = [parameters], False
        elif isinstance(parameters, gym.spaces.Tuple) and all(isinstance(b, gym.spaces.Box) for b in parameters.spaces):
            boxes, self.blocked = list(parameters.spaces), True
            if len(boxes) != self.num_discrete:
                raise UnsupportedSpace(f"{name}: action space {space} has {len(boxes)} parameter blocks for "
                                       f"{self.num_discrete} discrete actions; it needs one block per action")
        else:
            raise UnsupportedSpace(f"{name}: the continuous part of action space {space} is neither a Box nor a Tuple of Boxes")
        for box in boxes:
            if not _finite_box(box):
                raise UnsupportedSpace(f"{name}: parameter space {box} has an infinite bound; the agents' actions in "
                                       f"[-1, 1] are scaled to finite bounds")
        self.boxes = boxes
        self.block_sizes = [int(np.prod(b.shape)) for b in boxes]
        offsets = np.cumsum([0] + self.block_sizes)
        if self.blocked:
            self.parameter_blocks = tuple(tuple(range(offsets[i], offsets[i + 1])) for i in range(len(boxes)))
        else:
            self.parameter_blocks = None
        self.low = np.concatenate([np.asarray(b.low, np.float64).ravel() for b in boxes])
        self.high = np.concatenate([np.asarray(b.high, np.float64).ravel() for b in boxes])
        self.num_continuous = int(offsets[-1])
        self.action_space = gym.spaces.Tuple((gym.spaces.Discrete(self.num_discrete),
                                              gym.spaces.Box(-1.0, 1.0, (self.num_continuous,), np.float32)))

        obs = env.observation_space
        parts = list(obs.spaces) if isinstance(obs, gym.spaces.Tuple) else [obs]
        self.keep = [i for i, p in enumerate(parts) if isinstance(p, gym.spaces.Box)]
        self.dropped = [f"{i}: {p}" for i, p in enumerate(parts) if not isinstance(p, gym.spaces.Box)]
        if not self.keep or any(not isinstance(parts[i], (gym.spaces.Box, gym.spaces.Discrete)) for i in range(len(parts))):
            raise UnsupportedSpace(f"{name}: observation space {obs} is not supported; dacan_jax takes a Box, or a Tuple "
                                   f"of Boxes and Discretes (the Discretes are dropped)")
        self.tuple_obs = isinstance(obs, gym.spaces.Tuple)
        kept = [parts[i] for i in self.keep]
        obs_low = np.concatenate([np.asarray(p.low, np.float64).ravel() for p in kept])
        obs_high = np.concatenate([np.asarray(p.high, np.float64).ravel() for p in kept])
        finite = np.isfinite(obs_low) & np.isfinite(obs_high) & (obs_high > obs_low)
        # x -> 2 (x - low) / (high - low) - 1 where the bounds are finite, x elsewhere
        self.obs_scale = np.where(finite, 2.0 / np.where(finite, obs_high - obs_low, 1.0), 1.0).astype(np.float32)
        self.obs_shift = np.where(finite, -1.0 - obs_low * self.obs_scale, 0.0).astype(np.float32)
        dim = obs_low.size
        self.observation_space = gym.spaces.Box(np.where(finite, -1.0, -np.inf).astype(np.float32),
                                                np.where(finite, 1.0, np.inf).astype(np.float32), (dim,), np.float32)
        self._seed: int | None = None

    # -- the spec the agents are built from --------------------------------------------------------

    def spec_for_agents(self) -> EnvSpec:
        return EnvSpec(tuple(self.observation_space.shape), self.num_discrete, self.num_continuous,
                       parameter_blocks=self.parameter_blocks)

    # -- the two maps ------------------------------------------------------------------------------

    def observation(self, obs) -> np.ndarray:
        parts = obs if self.tuple_obs else (obs,)
        flat = np.concatenate([np.asarray(parts[i], np.float32).ravel() for i in self.keep])
        return flat * self.obs_scale + self.obs_shift

    def to_bounds(self, continuous: np.ndarray) -> np.ndarray:
        """The agents' n entries in [-1, 1] scaled to the parameter spaces' bounds (clipped to them first)."""
        a = np.clip(np.asarray(continuous, np.float64), -1.0, 1.0)
        return self.low + (a + 1.0) * 0.5 * (self.high - self.low)

    def from_bounds(self, parameters: np.ndarray) -> np.ndarray:
        """The inverse of :meth:`to_bounds`: parameters in their bounds to [-1, 1]."""
        span = np.where(self.high > self.low, self.high - self.low, 1.0)
        return (2.0 * (np.asarray(parameters, np.float64) - self.low) / span - 1.0).astype(np.float32)

    def env_action(self, discrete: int, continuous: np.ndarray):
        """The wrapped environment's action for the agents' ``(a_d, a_c)``."""
        scaled = self.to_bounds(continuous)
        if not self.blocked:
            return int(discrete), scaled.astype(self.boxes[0].dtype).reshape(self.boxes[0].shape)
        blocks, start = [], 0
        for box, size in zip(self.boxes, self.block_sizes):
            blocks.append(scaled[start:start + size].astype(box.dtype).reshape(box.shape))
            start += size
        return int(discrete), tuple(blocks)

    # -- gymnasium ---------------------------------------------------------------------------------

    def seed_next_reset(self, seed: int) -> None:
        """The seed the next ``reset()`` without one uses (the trainer seeds every episode itself)."""
        self._seed = int(seed)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        if seed is None and self._seed is not None:
            seed, self._seed = self._seed, None
        obs, info = self.env.reset(seed=seed, options=options)
        return self.observation(obs), info

    def step(self, action):
        discrete, continuous = action
        obs, reward, terminated, truncated, info = self.env.step(self.env_action(discrete, continuous))
        return self.observation(obs), float(reward), bool(terminated), bool(truncated), info


def check_registered(env_id: str) -> None:
    """Raise a one-line ``ValueError`` when ``env_id`` is not a registered gymnasium id (``module:Id``
    imports the module first, as ``gymnasium.make`` does)."""
    if not env_id:
        raise ValueError("env.id is empty; give a registered gymnasium id, e.g. env.id=gym_platform:Platform-v0")
    module, _, name = env_id.rpartition(":")
    if module:
        import importlib

        try:
            importlib.import_module(module)
        except ImportError as error:
            extra = ' (pip install -e ".[platform]")' if module == "gym_platform" else ""
            raise ValueError(f"env.id={env_id!r}: cannot import module {module!r}{extra}: {error}") from None
    import dacan_jax.registration  # noqa: F401  the project's own ids

    dacan_jax.registration.register()
    if name not in gym.registry:
        close = [k for k in gym.registry if name.lower().split("-")[0] in k.lower()][:5]
        raise ValueError(f"env.id={env_id!r} is not a registered gymnasium id" + (f"; similar: {', '.join(close)}" if close else ""))


def make_gymnasium(env_id: str, kwargs: dict | None = None, seed: int | None = None,
                   render_mode: str | None = None) -> HybridActionAdapter:
    """``gymnasium.make(env_id, **kwargs)`` wrapped in :class:`HybridActionAdapter`; ``seed`` seeds its
    first reset and its action space."""
    check_registered(env_id)
    extra = {"render_mode": render_mode} if render_mode is not None else {}
    env = gym.make(env_id, disable_env_checker=True, **dict(kwargs or {}), **extra)
    adapter = HybridActionAdapter(env, env_id)
    if seed is not None:
        adapter.seed_next_reset(seed)
        adapter.action_space.seed(seed)
    return adapter

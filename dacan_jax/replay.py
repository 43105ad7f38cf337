"""A NumPy replay ring buffer that stores each frame once (paper section 4: experience replay).

A slot holds the newest frame of an observation ``s_t`` together with the transition taken from it
(``a_d, a_c, r, terminated``). The stacked ``s_t`` is rebuilt from slots ``t - stack + 1 .. t`` and
``s_{t+1}`` from ``t - stack + 2 .. t + 1``, never reaching back across an episode start: frames
before it are replaced by the episode's first frame, as the environment pads its stack at reset.
When an episode ends, its final observation takes one extra slot that holds no transition, so a
slot costs one 80x80 frame plus a few bytes (about 6.4 KB) instead of the ~51 KB of storing
``obs`` and ``next_obs`` stacks.

With ``n_step = N > 1`` a sampled transition is the N-step one (Sutton and Barto, section 7.1; as
Dopamine's replay computes it): ``reward`` = sum_{j<k} gamma^j r_{t+j}, ``next_obs`` = s_{t+k} and
``discount`` = gamma^k, where k <= N stops early at the episode's end (a termination, a truncation,
or a run cut by a resume). ``terminated`` is that of step t+k-1, so a terminal inside the window
ends the bootstrap; a truncation bootstraps from its final frame with gamma^k. Nothing more is
stored: the window is read from the slots that follow t.
"""

from __future__ import annotations

import numpy as np

from dacan_jax.types import Batch


class ReplayBuffer:
    """Uniform replay over ``capacity`` frame slots.

    ``add`` takes one transition with the newest frames of ``obs`` and ``next_obs``; the buffer
    decides what to store. Sampling draws from its own seeded ``np.random.Generator``.
    ``n_step`` and ``gamma`` (the agent's) make the sampled transitions n-step ones (module docstring).
    """

    prioritized = False  # PrioritizedReplayBuffer: the learner sends its TD errors back (update_priorities)

    def __init__(self, capacity: int, frame_shape: tuple[int, int], frame_stack: int, num_continuous: int, seed: int = 0,
                 n_step: int = 1, gamma: float = 0.99):
        if not isinstance(capacity, (int, np.integer)) or capacity < frame_stack + 2:
            raise ValueError(f"capacity={capacity!r}; it must be an integer >= frame_stack + 2 = {frame_stack + 2}")
        if frame_stack < 1:
            raise ValueError(f"frame_stack={frame_stack!r}; it must be >= 1")
        self.capacity = int(capacity)
        self.frame_shape = tuple(frame_shape)
        self.frame_stack = int(frame_stack)
        self.num_continuous = int(num_continuous)
        if not isinstance(n_step, (int, np.integer)) or n_step < 1:
            raise ValueError(f"n_step={n_step!r}; it must be an integer >= 1")
        if not 0.0 <= gamma <= 1.0:
            raise ValueError(f"gamma={gamma!r}; it must lie in [0, 1]")
        self.n_step = int(n_step)
        self.gamma = float(gamma)
        self.rng = np.random.default_rng(seed)

        c = self.capacity
        self.frames = np.zeros((c, *self.frame_shape), dtype=np.uint8)
        self.action_discrete = np.zeros(c, dtype=np.int32)
        self.action_continuous = np.zeros((c, self.num_continuous), dtype=np.float32)
        self.reward = np.zeros(c, dtype=np.float32)
        self.terminated = np.zeros(c, dtype=np.bool_)
        self.has_transition = np.zeros(c, dtype=np.bool_)  # False for an episode's final-frame slot
        self.episode_start = np.zeros(c, dtype=np.int64)  # absolute index of the episode's first slot

        self.total = 0  # slots ever written (absolute index of the next slot)
        self.transitions_added = 0
        self.transitions_stored = 0  # slots in the ring that hold a transition now (ReplayPool weighs by it)
        self._episode_start = 0
        self._in_episode = False

    # -- writing --------------------------------------------------------------------------------

    def _write(self, frame, has_transition, action_discrete=0, action_continuous=None, reward=0.0, terminated=False):
        slot = self.total % self.capacity
        self.transitions_stored += int(has_transition) - int(self.total >= self.capacity and self.has_transition[slot])
        self.frames[slot] = frame
        self.has_transition[slot] = has_transition
        self.action_discrete[slot] = action_discrete
        self.action_continuous[slot] = 0.0 if action_continuous is None else action_continuous
        self.reward[slot] = reward
        self.terminated[slot] = terminated
        self.episode_start[slot] = self._episode_start
        self.total += 1

    def add(self, obs_frame, action_discrete, action_continuous, reward, terminated, truncated, next_obs_frame) -> None:
        """Store ``(s_t, a_t, r_t, terminated_t, s_{t+1})`` given the newest frame of ``s_t`` and ``s_{t+1}``.

        Transitions of one episode must arrive in order; ``terminated`` or ``truncated`` ends it.
        """
        if np.shape(obs_frame) != self.frame_shape or np.shape(next_obs_frame) != self.frame_shape:
            raise ValueError(
                f"frames have shapes {np.shape(obs_frame)} and {np.shape(next_obs_frame)}; expected {self.frame_shape}"
            )
        if not self._in_episode:
            self._episode_start = self.total
            self._in_episode = True
        self._write(obs_frame, True, action_discrete, action_continuous, reward, terminated)
        self.transitions_added += 1
        if terminated or truncated:
            self._write(next_obs_frame, False)
            self._in_episode = False

    @property
    def in_episode(self) -> bool:
        """Whether an episode is open: transitions added since the last that ended one."""
        return self._in_episode

    def end_episode(self, final_frame=None) -> None:
        """End the open episode, if there is one, so that the next ``add`` starts a new one and nothing
        is read across the two. With ``final_frame`` (the newest frame of the last observation) the
        episode ends as a truncation does: its last transition bootstraps from that frame. Without it
        the last transition has no next state and is never sampled (as on a resume)."""
        if not self._in_episode:
            return
        if final_frame is not None:
            if np.shape(final_frame) != self.frame_shape:
                raise ValueError(f"final frame has shape {np.shape(final_frame)}; expected {self.frame_shape}")
            self._write(final_frame, False)
        elif self.total > 0:
            self._unmark((self.total - 1) % self.capacity)
        self._in_episode = False

    def _unmark(self, slot: int) -> None:
        if self.has_transition[slot]:
            self.has_transition[slot] = False
            self.transitions_stored -= 1

    # -- reading --------------------------------------------------------------------------------

    def __len__(self) -> int:
        """Transitions that can be sampled now."""
        lo, hi = self._sampleable_range()
        if hi <= lo:
            return 0
        absolute = np.arange(lo, hi)
        return int(self.has_transition[absolute % self.capacity].sum())

    @property
    def nbytes(self) -> int:
        return sum(
            a.nbytes
            for a in (
                self.frames,
                self.action_discrete,
                self.action_continuous,
                self.reward,
                self.terminated,
                self.has_transition,
                self.episode_start,
            )
        )

    def _sampleable_range(self) -> tuple[int, int]:
        # A slot t is sampleable when its stack (t - stack + 1 .. t) is still stored and its next
        # slot t + 1 has been written; the episode's first frame then lies in that range too.
        oldest = max(0, self.total - self.capacity)
        lo = oldest + self.frame_stack - 1 if oldest > 0 else 0
        return lo, self.total - 1

    def can_sample(self) -> bool:
        """Whether a transition can be sampled now: O(1), unlike ``len``, for the hot path."""
        lo, hi = self._sampleable_range()
        # A final-frame slot always follows a transition slot, so two slots hold at least one.
        return hi - lo >= 2 or (hi - lo == 1 and bool(self.has_transition[lo % self.capacity]))

    def sample_indices(self, batch_size: int) -> np.ndarray:
        """Absolute slot indices of ``batch_size`` transitions, uniform over the sampleable ones."""
        if not self.can_sample():
            raise ValueError("the replay buffer holds no complete transition yet; add more before sampling")
        lo, hi = self._sampleable_range()
        out = np.empty(0, dtype=np.int64)
        # Final-frame slots are about one in an episode's length: rejection costs little.
        while out.size < batch_size:
            draw = self.rng.integers(lo, hi, size=2 * (batch_size - out.size) + 8)
            out = np.concatenate([out, draw[self.has_transition[draw % self.capacity]]])
        return out[:batch_size]

    def _stack(self, newest: np.ndarray, episode_start: np.ndarray) -> np.ndarray:
        """(B, H, W, S) stacks whose newest frames are at ``newest``, padded at the episode start
        ((B, H, W, S C) for frames of C channels, frame-major as the environment stacks them)."""
        lags = np.arange(self.frame_stack - 1, -1, -1)  # oldest frame first
        idx = np.maximum(newest[:, None] - lags[None, :], episode_start[:, None])
        frames = self.frames[idx % self.capacity]  # (B, S, H, W[, C])
        if frames.ndim == 4:
            return np.moveaxis(frames, 1, -1)
        return np.moveaxis(frames, 1, -2).reshape(*frames.shape[:1], *frames.shape[2:4], -1)

    def newest_frame(self, obs: np.ndarray) -> np.ndarray:
        """The newest frame of a stacked observation (H, W, S[ C]), as ``add`` takes it."""
        return obs[..., -1] if len(self.frame_shape) == 2 else obs[..., -self.frame_shape[-1]:]

    def gather(self, absolute: np.ndarray) -> Batch:
        """The batch of transitions at absolute slot indices (as returned by ``sample_indices``)."""
        absolute = np.asarray(absolute, dtype=np.int64)
        slots = absolute % self.capacity
        # s_{t+1} belongs to the same episode as s_t, so both pad with that episode's first frame.
        start = self.episode_start[slots]
        if self.n_step == 1:
            return Batch(
                obs=self._stack(absolute, start),
                action_discrete=self.action_discrete[slots],
                action_continuous=self.action_continuous[slots],
                reward=self.reward[slots],
                terminated=self.terminated[slots].astype(np.float32),
                next_obs=self._stack(absolute + 1, start),
            )
        reward, terminated, steps = self._n_step_window(absolute, start)
        return Batch(
            obs=self._stack(absolute, start),
            action_discrete=self.action_discrete[slots],
            action_continuous=self.action_continuous[slots],
            reward=reward,
            terminated=terminated,
            next_obs=self._stack(absolute + steps, start),
            discount=(self.gamma ** steps).astype(np.float32),
        )

    def _n_step_window(self, absolute: np.ndarray, start: np.ndarray):
        """(discounted reward sum, terminated, k) of the n-step windows starting at ``absolute``."""
        reward = self.reward[absolute % self.capacity].astype(np.float64)
        terminated = self.terminated[absolute % self.capacity].copy()
        steps = np.ones(absolute.shape, dtype=np.int64)
        newest = self.total - 1  # a transition at slot u is complete once slot u + 1 is written: u < newest
        # The window goes on at slot u = t + j while the previous step did not end the episode (its next
        # slot holds a transition of the same episode) and u's own next slot is written.
        going = ~terminated
        for j in range(1, self.n_step):
            u = absolute + j
            slot = u % self.capacity
            going &= (u < newest) & self.has_transition[slot] & (self.episode_start[slot] == start)
            reward = np.where(going, reward + self.gamma**j * self.reward[slot], reward)
            terminated = np.where(going, self.terminated[slot], terminated)
            steps = np.where(going, j + 1, steps)
            going &= ~self.terminated[slot]
        return reward.astype(np.float32), terminated.astype(np.float32), steps

    # -- checkpointing ----------------------------------------------------------------------------

    _ARRAYS = ("frames", "action_discrete", "action_continuous", "reward", "terminated", "has_transition", "episode_start")

    def state_dict(self) -> dict:
        """Arrays and counters to checkpoint (the sampling Generator's state is ``rng_state``)."""
        return {
            "arrays": {name: getattr(self, name) for name in self._ARRAYS},
            "counters": {"total": self.total, "transitions_added": self.transitions_added,
                         "episode_start": self._episode_start, "in_episode": self._in_episode},
            "rng_state": self.rng.bit_generator.state,
        }

    def load_state_dict(self, state: dict) -> None:
        for name in self._ARRAYS:
            getattr(self, name)[...] = state["arrays"][name]
        counters = state["counters"]
        self.total = int(counters["total"])
        self.transitions_added = int(counters["transitions_added"])
        self._episode_start = int(counters["episode_start"])
        self.rng.bit_generator.state = state["rng_state"]
        self.transitions_stored = int(self.has_transition.sum())
        # The episode in progress is cut: its last transition would read the next episode's first
        # frame as s_{t+1}, so it is never sampled.
        self._in_episode = bool(counters["in_episode"])
        self.end_episode()

    def sample(self, batch_size: int) -> Batch:
        return self.gather(self.sample_indices(batch_size))


class VectorReplayBuffer(ReplayBuffer):
    """The same ring buffer, sampling, n-step windows and checkpoints for float32 state vectors (Platform,
    any gymnasium Box observation): a slot holds the state s_t itself (no stack to rebuild), and an
    episode's final state takes one extra slot, as a final frame does above."""

    def __init__(self, capacity: int, obs_shape: tuple[int, ...], num_continuous: int, seed: int = 0,
                 n_step: int = 1, gamma: float = 0.99):
        super().__init__(capacity, (1,), 1, num_continuous, seed=seed, n_step=n_step, gamma=gamma)
        self.frame_shape = tuple(obs_shape)
        self.frames = np.zeros((self.capacity, *self.frame_shape), dtype=np.float32)

    def _stack(self, newest: np.ndarray, episode_start: np.ndarray) -> np.ndarray:
        return self.frames[newest % self.capacity]

    def newest_frame(self, obs: np.ndarray) -> np.ndarray:
        return obs


class PrioritizedReplayBuffer(ReplayBuffer):
    """The same ring buffer, sampled in proportion to each transition's last TD error (Schaul et al. 2016,
    "Prioritized Experience Replay", the proportional variant).

    Transition i is drawn with probability P(i) = p_i^alpha / sum_j p_j^alpha, p_i = |delta_i| + epsilon, and
    the batch carries the importance-sampling weights w_i = (N P(i))^-beta / max_batch w (``Batch.weight``),
    beta rising linearly from ``beta`` to 1 over ``beta_steps`` transitions added. A new transition enters
    with the largest p seen so far, so that each is replayed at least once soon after it is stored; the
    learner's TD errors come back through :meth:`update_priorities` with the absolute indices that
    :meth:`sample` left in ``last_sampled``. p^alpha is stored per slot (an episode's final-frame slot and
    an unmarked one hold 0), and each sample takes a cumulative sum over the ring (``python -m
    dacan_jax.benchmark`` times it against uniform sampling).
    """

    def __init__(self, capacity: int, frame_shape: tuple[int, int], frame_stack: int, num_continuous: int, seed: int = 0,
                 n_step: int = 1, gamma: float = 0.99, alpha: float = 0.6, beta: float = 0.4, beta_steps: int = 1,
                 epsilon: float = 1e-6):
        check_priority_options(alpha, beta, epsilon)
        if not isinstance(beta_steps, (int, np.integer)) or beta_steps < 1:
            raise ValueError(f"beta_steps={beta_steps!r}; it must be an integer >= 1")
        super().__init__(capacity, frame_shape, frame_stack, num_continuous, seed=seed, n_step=n_step, gamma=gamma)
        self.alpha, self.beta0, self.beta_steps, self.epsilon = float(alpha), float(beta), int(beta_steps), float(epsilon)
        self.priority = np.zeros(self.capacity, dtype=np.float64)  # p^alpha per slot
        self.max_priority = 1.0  # the largest p = |delta| + epsilon so far (before the exponent)
        self.last_sampled = np.empty(0, dtype=np.int64)

    prioritized = True
    _ARRAYS = ReplayBuffer._ARRAYS + ("priority",)

    @property
    def beta(self) -> float:
        """The importance-sampling exponent now: ``beta`` at the start, 1 after ``beta_steps`` transitions."""
        return self.beta0 + (1.0 - self.beta0) * min(1.0, self.transitions_added / self.beta_steps)

    def _write(self, frame, has_transition, *args, **kwargs):
        slot = self.total % self.capacity
        super()._write(frame, has_transition, *args, **kwargs)
        self.priority[slot] = self.max_priority**self.alpha if has_transition else 0.0

    def _unmark(self, slot: int) -> None:
        super()._unmark(slot)
        self.priority[slot] = 0.0

    @property
    def nbytes(self) -> int:
        return super().nbytes + self.priority.nbytes

    def _sampling_mass(self) -> np.ndarray:
        """p^alpha per slot, 0 where no transition can be sampled now (see ``_sampleable_range``)."""
        mass = self.priority.copy()
        lo, hi = self._sampleable_range()
        mass[(self.total - 1) % self.capacity] = 0.0  # the newest slot: its next frame is not written yet
        oldest = max(0, self.total - self.capacity)
        if oldest > 0:  # the oldest slots whose stacks reach past the ring's end
            mass[np.arange(oldest, lo) % self.capacity] = 0.0
        return mass

    def sample_indices(self, batch_size: int) -> np.ndarray:
        """Absolute slot indices of ``batch_size`` transitions, drawn in proportion to p^alpha."""
        if not self.can_sample():
            raise ValueError("the replay buffer holds no complete transition yet; add more before sampling")
        mass = self._sampling_mass()
        cumulative = np.cumsum(mass)
        slots = np.searchsorted(cumulative, self.rng.uniform(0.0, cumulative[-1], size=batch_size), side="right")
        slots = np.minimum(slots, self.capacity - 1)
        oldest = max(0, self.total - self.capacity)
        self._probabilities = mass[slots] / cumulative[-1]
        self._population = int(np.count_nonzero(mass))
        return oldest + (slots - oldest) % self.capacity

    def sample(self, batch_size: int) -> Batch:
        absolute = self.sample_indices(batch_size)
        weight = (self._population * self._probabilities) ** -self.beta
        self.last_sampled = absolute
        return self.gather(absolute)._replace(weight=(weight / weight.max()).astype(np.float32))

    def update_priorities(self, absolute: np.ndarray, td_error) -> None:
        """p_i = |delta_i| + epsilon for the transitions at ``absolute`` that are still stored (a slot written
        over since it was sampled keeps its new transition's priority)."""
        absolute = np.asarray(absolute, dtype=np.int64)
        p = np.abs(np.asarray(td_error, dtype=np.float64)) + self.epsilon
        if p.shape != absolute.shape:
            raise ValueError(f"{p.shape[0] if p.ndim else p} TD errors for {absolute.shape[0]} sampled transitions")
        slots = absolute % self.capacity
        keep = (absolute >= self.total - self.capacity) & self.has_transition[slots] & np.isfinite(p)
        self.priority[slots[keep]] = p[keep] ** self.alpha
        if keep.any():
            self.max_priority = max(self.max_priority, float(p[keep].max()))

    def state_dict(self) -> dict:
        state = super().state_dict()
        state["counters"]["max_priority"] = self.max_priority
        return state

    def load_state_dict(self, state: dict) -> None:
        arrays = dict(state["arrays"])
        if "priority" not in arrays:  # a checkpoint of uniform replay: every stored transition at priority 1
            arrays["priority"] = np.where(np.asarray(arrays["has_transition"]), 1.0, 0.0)
        super().load_state_dict({**state, "arrays": arrays})
        self.max_priority = float(state["counters"].get("max_priority", 1.0))
        self.priority[~self.has_transition] = 0.0


def check_priority_options(alpha: float, beta: float, epsilon: float) -> None:
    """One-line ``ValueError`` naming a bad prioritized-replay option (``buffer.priority_*``)."""
    if not (np.isfinite(alpha) and alpha >= 0):
        raise ValueError(f"buffer.priority_alpha={alpha!r}; it must be a finite number >= 0 (0: uniform)")
    if not (np.isfinite(beta) and 0.0 <= beta <= 1.0):
        raise ValueError(f"buffer.priority_beta={beta!r}; it must lie in [0, 1]")
    if not (np.isfinite(epsilon) and epsilon > 0):
        raise ValueError(f"buffer.priority_epsilon={epsilon!r}; it must be a finite number > 0")


def make_buffer(num_envs: int, capacity: int, frame_shape: tuple[int, ...], frame_stack: int, num_continuous: int,
                vector: bool = False, prioritized: dict | None = None, **kwargs):
    """The trainer's buffer: a :class:`VectorReplayBuffer` for state vectors, else a frame-sharing
    :class:`ReplayBuffer` for one engine or a :class:`ReplayPool` for several. ``prioritized`` (alpha, beta,
    beta_steps, epsilon): a :class:`PrioritizedReplayBuffer` (one engine, frames)."""
    if prioritized is not None:
        if vector:
            raise ValueError("buffer.prioritized=true needs frames; this environment gives state vectors")
        if num_envs != 1:
            raise ValueError(f"buffer.prioritized=true needs one engine; got env.num_envs={num_envs}")
        return PrioritizedReplayBuffer(capacity, frame_shape, frame_stack, num_continuous, **prioritized, **kwargs)
    if vector:
        return VectorReplayBuffer(capacity, frame_shape, num_continuous, **kwargs)
    if num_envs == 1:
        return ReplayBuffer(capacity, frame_shape, frame_stack, num_continuous, **kwargs)
    return ReplayPool(num_envs, capacity, frame_shape, frame_stack, num_continuous, **kwargs)


class ReplayPool:
    """One :class:`ReplayBuffer` per environment of ``env.num_envs`` (each keeps its episodes contiguous,
    which the frame stacks need), sampled as one: a batch draws from each buffer in proportion to the
    transitions it holds (not its slots, which count each episode's final frame too), so that every
    stored transition is equally likely. ``add(env_index, ...)`` and ``end_episode(env_index, ...)`` take
    the same arguments as ``ReplayBuffer``'s after it.
    """

    prioritized = False

    def __init__(self, num_envs: int, capacity: int, frame_shape: tuple[int, int], frame_stack: int,
                 num_continuous: int, seed: int = 0, n_step: int = 1, gamma: float = 0.99):
        if num_envs < 1 or capacity // num_envs < frame_stack + 2:
            raise ValueError(f"capacity={capacity} over num_envs={num_envs} leaves {capacity // max(num_envs, 1)} "
                             f"slots per environment; each needs >= frame_stack + 2 = {frame_stack + 2}")
        self.buffers = [ReplayBuffer(capacity // num_envs, frame_shape, frame_stack, num_continuous, seed=seed + 1 + i,
                                     n_step=n_step, gamma=gamma)
                        for i in range(num_envs)]
        self.capacity = sum(b.capacity for b in self.buffers)
        self.rng = np.random.default_rng(seed)

    def add(self, env_index: int, *transition) -> None:
        self.buffers[env_index].add(*transition)

    def end_episode(self, env_index: int, final_frame=None) -> None:
        self.buffers[env_index].end_episode(final_frame)

    def newest_frame(self, obs: np.ndarray) -> np.ndarray:
        return self.buffers[0].newest_frame(obs)

    @property
    def transitions_added(self) -> int:
        return sum(b.transitions_added for b in self.buffers)

    @property
    def nbytes(self) -> int:
        return sum(b.nbytes for b in self.buffers)

    def __len__(self) -> int:
        return sum(len(b) for b in self.buffers)

    def can_sample(self) -> bool:
        return any(b.can_sample() for b in self.buffers)

    def sample(self, batch_size: int) -> Batch:
        ready = [b for b in self.buffers if b.can_sample()]
        if not ready:
            raise ValueError("the replay buffers hold no complete transition yet; add more before sampling")
        stored = np.array([b.transitions_stored for b in ready], dtype=np.float64)  # O(1) weights
        counts = self.rng.multinomial(batch_size, stored / stored.sum())
        parts = [b.sample(int(c)) for b, c in zip(ready, counts) if c]
        return Batch(*(None if field[0] is None else np.concatenate(field) for field in zip(*parts)))

    def state_dict(self) -> dict:
        states = [b.state_dict() for b in self.buffers]
        return {
            "arrays": {f"env{i}_{name}": array for i, s in enumerate(states) for name, array in s["arrays"].items()},
            "counters": {"per_env": [s["counters"] for s in states]},
            "rng_state": {"pool": self.rng.bit_generator.state, "per_env": [s["rng_state"] for s in states]},
        }

    def load_state_dict(self, state: dict) -> None:
        if len(state["counters"]["per_env"]) != len(self.buffers):
            raise ValueError(f"the checkpoint holds {len(state['counters']['per_env'])} replay buffers; this run has "
                             f"env.num_envs={len(self.buffers)}")
        for i, buffer in enumerate(self.buffers):
            prefix = f"env{i}_"
            buffer.load_state_dict({
                "arrays": {k[len(prefix):]: v for k, v in state["arrays"].items() if k.startswith(prefix)},
                "counters": state["counters"]["per_env"][i],
                "rng_state": state["rng_state"]["per_env"][i],
            })
        self.rng.bit_generator.state = state["rng_state"]["pool"]

"""Train an agent on ViZDoom: ``python -m dacan_jax.train experiment=defend_the_center``.

Any value can be overridden (``seed=3 train.total_steps=200000 buffer.capacity=50000``), and
``resume=RUN_DIR`` continues a run from its newest checkpoint, in the same run directory.

The run directory (Hydra's output directory; ``hydra.run.dir=PATH`` moves it) holds the composed
config (``.hydra/``), ``metrics.csv``, TensorBoard events (``tensorboard/``), ``learning_curve.png``
and ``checkpoints/``.
"""

from __future__ import annotations

if __name__ == "__main__":  # first of all: a stop signal during the imports below is recorded, not a traceback
    from dacan_jax.faults import StopSignals

    _SIGNALS = StopSignals(immediate=False)

import collections
import contextlib
import csv
import errno
import functools
import logging
import os
import re
import shutil
import sys
import tempfile
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import orbax.checkpoint as ocp
import yaml

from dacan_jax import seeding
from dacan_jax.replay import Batch
from dacan_jax.seeding import SeedStreams

CONF_DIR = Path(__file__).parent / "conf"
CSV_FIELDS = (
    "kind", "step", "wall_time", "episode", "return", "kills", "length", "updates", "critic_loss",
    "continuous_actor_loss", "discrete_actor_loss", "discrete_q_loss", "q_mean", "advantage_mean", "entropy",
    "epsilon", "alpha_discrete", "alpha_continuous", "steps_per_s",
    # added later: a metrics.csv of an earlier run gains these columns when it is resumed
    "ammo", "health", "td_target_mean", "continuous_abs_mean", "continuous_saturated_frac", "q_overestimation",
    "observed_return_mean", "engine_restarts", "skipped_updates",
)
# Each agent reports the ones it has (DDQN: critic_loss, q_mean, epsilon; DACAN: no epsilon; ...).
LOGGED_METRICS = ("critic_loss", "continuous_actor_loss", "discrete_actor_loss", "discrete_q_loss", "q_mean",
                  "td_target_mean", "advantage_mean", "entropy", "epsilon", "alpha_discrete", "alpha_continuous")
SATURATED = 0.99  # |a_c| above this counts as saturated (continuous_saturated_frac)
OVERESTIMATION_EPISODES, OVERESTIMATION_BATCH = 10, 256


class Diagnostics:
    """Host-side numbers of the acting policy and the critic, logged on ``train`` rows.

    - ``continuous_abs_mean`` and ``continuous_saturated_frac``: mean |a_c| and the fraction of
      |a_c| > 0.99 among the continuous actions the environment executed since the last row (after
      ``to_env_action``: DDQN's table turns and DDPG's turn, not its button values);
    - ``q_overestimation``: mean Q(s_t, a_t) of the online critic over mean G_t, the discounted
      return (the agent's gamma, rewards as stored, so scaled) actually observed from s_t, over the
      steps of the last 10 completed episodes (256 of them, drawn with their own Generator);
      ``observed_return_mean`` is that mean G_t. A timeout's G_t lacks its tail: slightly high then.
    """

    def __init__(self, agent, buffers, gamma: float, seed: int):
        self.agent, self.buffers, self.gamma = agent, buffers, gamma
        self.episodes = collections.deque(maxlen=OVERESTIMATION_EPISODES)  # (buffer, first, last) absolute
        self.rng = np.random.default_rng(seed)
        self.abs_sum, self.saturated, self.count = 0.0, 0, 0

    def on_action(self, continuous: np.ndarray) -> None:
        magnitude = np.abs(continuous)
        self.abs_sum += float(magnitude.sum())
        self.saturated += int((magnitude > SATURATED).sum())
        self.count += magnitude.size

    def on_episode_end(self, env_index: int) -> None:
        buffer = self.buffers[env_index]
        last = buffer.total - 2  # the episode's final frame took slot total - 1
        self.episodes.append((env_index, int(buffer.episode_start[last % buffer.capacity]), last))

    def row(self, state) -> dict:
        values = {}
        if self.count:
            values["continuous_abs_mean"] = self.abs_sum / self.count
            values["continuous_saturated_frac"] = self.saturated / self.count
        self.abs_sum, self.saturated, self.count = 0.0, 0, 0
        if self.agent.q_taken is None or not self.episodes:
            return values
        where, returns = [], []  # (engine, absolute slot) of each step, and its G_t
        for env_index, first, last in self.episodes:
            buffer = self.buffers[env_index]
            if first < buffer.total - buffer.capacity + buffer.frame_stack:
                continue  # overwritten since
            rewards = buffer.reward[np.arange(first, last + 1) % buffer.capacity].astype(np.float64)
            g, running = np.zeros_like(rewards), 0.0
            for t in range(len(rewards) - 1, -1, -1):  # G_t = r_t + gamma G_{t+1}
                running = rewards[t] + self.gamma * running
                g[t] = running
            where += [(env_index, a) for a in range(first, last + 1)]
            returns.append(g)
        if not where:
            return values
        pick = self.rng.integers(0, len(where), OVERESTIMATION_BATCH)  # a fixed size: one compiled q_taken
        engines = np.array([where[i][0] for i in pick])
        slots = np.array([where[i][1] for i in pick])
        parts = [self.buffers[e].gather(slots[engines == e]) for e in np.unique(engines)]
        batch = Batch(*(None if f[0] is None else np.concatenate(f) for f in zip(*parts)))
        q = float(np.mean(np.asarray(self.agent.q_taken(state, batch._replace(discount=None)))))
        g = float(np.mean(np.concatenate(returns)[pick]))
        values["observed_return_mean"] = g
        values["q_overestimation"] = q / g if abs(g) > 1e-6 else float("nan")
        return values


class UsageError(Exception):
    """A bad value on the command line or in the config: reported in one line, exit code 2."""


class RunFailed(Exception):
    """The run could not go on (a non-finite learner, an engine that keeps failing, a final
    checkpoint that could not be written): reported in one line, exit code 1."""


@contextlib.contextmanager
def quiet_logging():
    """No log records within (orbax logs each failed write of its threads with a traceback)."""
    logging.disable(logging.CRITICAL)
    try:
        yield
    finally:
        logging.disable(logging.NOTSET)


def describe_write_error(error: Exception) -> str:
    """A short reason for a failed write: the OS error where one is named (orbax reports ENOSPC as a
    ValueError whose text ends in ``[os_error_code='28']``), else the error's first line, cut short."""
    if isinstance(error, OSError) and error.errno:
        return f"{errno.errorcode.get(error.errno, error.errno)}: {os.strerror(error.errno)}"
    found = re.search(r"os_error_code='(\d+)'", str(error))
    if found:
        code = int(found.group(1))
        return f"{errno.errorcode.get(code, code)}: {os.strerror(code)}"
    first = (str(error).splitlines() or [""])[0]
    return f"{type(error).__name__}: {first[:160]}"


@jax.jit
def all_finite(tree) -> jax.Array:
    return jnp.all(jnp.stack([jnp.all(jnp.isfinite(x)) for x in jax.tree.leaves(tree)
                              if jnp.issubdtype(x.dtype, jnp.floating)] or [jnp.bool_(True)]))


def group_choices(group: str) -> list[str]:
    return sorted(p.stem for p in (CONF_DIR / group).glob("*.yaml"))


def saved_seeding(checkpointer) -> int:
    """The seeding version of the newest checkpoint's run (1 for one saved before versions existed)."""
    step = checkpointer.manager.latest_step()
    try:
        meta = checkpointer.manager.restore(step, args=ocp.args.Composite(meta=ocp.args.JsonRestore()))["meta"]
    except Exception:  # unreadable: the restore proper reports it
        return 1
    return int(meta.get("seeding", 1))


def checkpoint_steps(run_dir: Path) -> list[int]:
    directory = run_dir / "checkpoints"
    if not directory.is_dir():
        return []
    return sorted(int(p.name) for p in directory.iterdir() if p.is_dir() and p.name.isdigit())


MULTIRUN_FLAGS = ("-m", "--multirun")
MULTIRUN_DIR = "runs/multirun"  # conf/config.yaml: hydra.sweep.dir; each job's folder is named from its overrides


def prepare_argv(argv: list[str]) -> list[str]:
    """Check group choices and ``resume=`` before Hydra or any engine starts; expand ``resume``."""
    for group in ("experiment", "agent"):
        for arg in argv:
            if arg.startswith(group + "="):
                for value in arg.split("=", 1)[1].split(","):  # a multirun sweeps a comma-separated list
                    if value not in group_choices(group):
                        raise UsageError(f"unknown {group} {value!r}; valid choices: {', '.join(group_choices(group))}")
    resume = [arg.split("=", 1)[1] for arg in argv if arg.startswith("resume=")]
    if not resume or not resume[-1]:
        return argv
    run_dir = Path(resume[-1]).resolve()
    if not checkpoint_steps(run_dir):
        raise UsageError(f"resume={resume[-1]!r} has no checkpoint (expected {run_dir / 'checkpoints'}/<step>/)")
    saved = run_dir / ".hydra" / "overrides.yaml"
    previous = yaml.safe_load(saved.read_text()) if saved.exists() else []
    previous = [o for o in previous if not o.startswith(("resume=", "hydra.run.dir="))]
    given = [a for a in argv if not a.startswith("resume=")]
    # The run's own overrides first, then the new ones (a larger train.total_steps, say).
    return previous + given + [f"resume={run_dir}", f"hydra.run.dir={run_dir}"]


def sweep_jobs(argv: list[str]) -> list[list[str]]:
    """The override lists of a multirun's jobs, as Hydra's basic sweeper forms them: the cartesian
    product of every swept value (``seed=0,1,2``, ``seed=range(3)``), in the order given."""
    import itertools

    from hydra.core.override_parser.overrides_parser import OverridesParser

    try:
        parsed = OverridesParser.create().parse_overrides(argv)
    except Exception as error:
        raise UsageError(f"cannot parse the overrides: {(str(error).splitlines() or [''])[0]}") from None
    choices = []
    for override in parsed:
        if override.is_sweep_override():
            key = override.get_key_element()
            choices.append([f"{key}={value}" for value in override.sweep_string_iterator()])
        else:
            choices.append([override.input_line])
    return [list(job) for job in itertools.product(*choices)]


def check_multirun(argv: list[str]) -> int:
    """Compose and validate every job of a multirun before the first starts: a bad value in any job
    is one line naming the job. Returns the number of jobs."""
    from dacan_jax import config as config_lib

    ours = [a for a in argv if not a.lstrip("+~").startswith("hydra")]  # the launcher's settings are Hydra's to check
    jobs = sweep_jobs(ours)
    for job in jobs:
        cfg = check_composition(job)
        try:
            config_lib.validate(cfg)
        except ValueError as error:
            swept = [o for o in job if o not in ours]
            raise UsageError(f"job {' '.join(swept) or ' '.join(job)}: {error}") from None
    return len(jobs)


def check_composition(argv: list[str]):
    """Compose the config once up front so that a wrong type, an unknown key or an unparsable
    override is one line naming it, not Hydra's multi-line report. Returns the composed config."""
    import hydra
    from omegaconf import OmegaConf

    try:
        with hydra.initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
            return hydra.compose("config", overrides=argv)
    except Exception as error:
        cause = error
        while cause.__cause__ is not None and getattr(cause, "full_key", None) is None:
            cause = cause.__cause__
        key = getattr(cause, "full_key", None)
        first = (str(cause).splitlines() or [""])[0]
        if key and type(cause).__name__ in ("ConfigAttributeError", "ConfigKeyError"):
            parent, _, name = key.rpartition(".")
            where = f"in {parent}" if parent else "at the top level"
            try:  # the valid keys: compose again without the bad override and look there
                with hydra.initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
                    composed = hydra.compose("config", overrides=[a for a in argv if not a.lstrip("+~").startswith(key + "=")])
                node = OmegaConf.select(composed, parent) if parent else composed
                valid = f"; valid keys {where}: {', '.join(node.keys())}"
            except Exception:
                valid = ""
            raise UsageError(f"unknown key {key!r}{valid}") from None
        if key:
            value = next((a.split("=", 1)[1] for a in argv if a.startswith(key + "=")), None)
            raise UsageError(f"{key}={value!r}: {first}" if value is not None else f"{key}: {first}") from None
        if type(error).__name__ == "OverrideParseException":
            raise UsageError(f"cannot parse the overrides: {first}") from None
        raise UsageError(f"{(str(error).splitlines() or [''])[0]}: {first}" if cause is not error else first) from None


class MetricsLog:
    """``metrics.csv`` (appended to, so a resumed run writes on; flushed on every row) and the same
    numbers as TensorBoard scalars under ``tensorboard/`` (``tensorboard --logdir RUN_DIR``)."""

    def __init__(self, run_dir: Path, resume_step: int | None = None):
        """``resume_step``: drop what was logged after that checkpoint step (a run killed after its last
        checkpoint logged steps that the resumed run replays), in the CSV and in TensorBoard."""
        from tensorboardX import SummaryWriter

        path = run_dir / "metrics.csv"
        new = not path.exists()
        rows = []
        if not new:
            with open(path, newline="") as f:
                rows = list(csv.DictReader(f))
        if not new and rows and set(rows[0]) != set(CSV_FIELDS):
            resume_step = resume_step if resume_step is not None else max(int(r["step"]) for r in rows)
        if resume_step is not None and not new:
            rows = [row for row in rows if int(row["step"]) <= resume_step]
            tmp = path.with_suffix(".csv.tmp")
            with open(tmp, "w", newline="") as f:
                writer = csv.DictWriter(f, fieldnames=CSV_FIELDS, restval="")
                writer.writeheader()
                writer.writerows(rows)
            os.replace(tmp, path)  # atomic: a crash here leaves the old file whole
        # The last 100 episodes logged so far: a resumed run's last-100 means go on from them.
        self.last_episodes = [row for row in rows if row["kind"] == "episode"][-100:]
        self.file = open(path, "a", newline="")
        self.writer = csv.DictWriter(self.file, fieldnames=CSV_FIELDS)
        if new:
            self.writer.writeheader()
        self.board = SummaryWriter(str(run_dir / "tensorboard"), flush_secs=30,
                                   purge_step=None if resume_step is None else resume_step + 1)

    def write(self, **row) -> None:
        self.writer.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in row.items()})
        self.file.flush()
        kind, step = row["kind"], row["step"]
        for key, value in row.items():
            if key not in ("kind", "step", "wall_time", "episode", "updates") and value is not None:
                self.board.add_scalar(f"{kind}/{key}", float(value), global_step=step)

    def close(self) -> None:
        self.file.close()
        self.board.close()


def plot_learning_curve(csv_path: Path, png_path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    with open(csv_path) as f:
        rows = [r for r in csv.DictReader(f) if r["kind"] == "episode"]
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    if rows:
        steps = np.array([float(r["step"]) for r in rows])
        for ax, key in zip(axes, ("return", "kills")):
            values = np.array([float(r[key] or "nan") for r in rows])
            ax.plot(steps, values, ".", alpha=0.3, label="episode")
            window = min(100, len(values))
            smooth = np.convolve(values, np.ones(window) / window, mode="valid")
            ax.plot(steps[window - 1 :], smooth, label=f"mean of last {window}")
            ax.set_xlabel("agent steps")
            ax.set_ylabel(key)
            ax.legend()
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(png_path, dpi=100)
    plt.close(fig)


class Checkpointer:
    """orbax ``CheckpointManager`` over the training state, the replay buffer and host counters.

    Orbax writes each step into a temporary directory and renames it when complete, so a crash
    during a write leaves the previous checkpoint restorable.
    """

    def __init__(self, directory: Path, keep: int, save_buffer: bool):
        self.save_buffer = save_buffer
        options = ocp.CheckpointManagerOptions(max_to_keep=keep, enable_async_checkpointing=False)
        self.manager = ocp.CheckpointManager(directory.resolve(), options=options)

    def save(self, step: int, state, buffer, meta: dict) -> None:
        items = {"state": ocp.args.StandardSave(state._replace(key=jax.random.key_data(state.key)))}
        if self.save_buffer:
            buffer_state = buffer.state_dict()
            meta = dict(meta, buffer_counters=buffer_state["counters"], buffer_rng=buffer_state["rng_state"])
            # Orbax cannot write zero-size arrays (DDQN stores no continuous action): they are rebuilt.
            items["buffer"] = ocp.args.StandardSave({k: v for k, v in buffer_state["arrays"].items() if v.size})
        items["meta"] = ocp.args.JsonSave(meta)
        self.manager.save(step, args=ocp.args.Composite(**items), force=True)
        self.manager.wait_until_finished()

    def try_save(self, step: int, state, buffer, meta: dict) -> bool:
        """:meth:`save`, but a failed write (disk full, permissions) is one warning line and False:
        the previous checkpoints stay as they were, the unfinished directory is removed, and the
        caller tries again later. Orbax's own report of the failure (tracebacks from its writer
        threads) goes to ``checkpoint_errors.log`` beside the checkpoints, not to the terminal."""
        if not bool(all_finite(state.params)):
            print(f"warning: not saving checkpoint {step}: the training state is not finite", file=sys.stderr, flush=True)
            return False
        directory = Path(self.manager.directory)
        needed = sum(getattr(x, "nbytes", 0) for x in jax.tree.leaves(state))
        if self.save_buffer:
            needed += sum(getattr(v, "nbytes", 0) for v in jax.tree.leaves(buffer.state_dict()["arrays"]))
        free = shutil.disk_usage(directory).free
        if free < needed:  # a full disk, found before orbax starts writing (and fails in its threads)
            print(f"warning: checkpoint {step} was not written (ENOSPC: {free / 2**20:.0f} MiB free in {directory}, "
                  f"about {needed / 2**20:.0f} MiB needed); training goes on and the next interval tries again; "
                  f"the newest on disk is {self.manager.latest_step()}", file=sys.stderr, flush=True)
            return False
        with tempfile.TemporaryFile() as captured, quiet_logging():
            sys.stderr.flush()
            saved_fd = os.dup(2)
            os.dup2(captured.fileno(), 2)
            try:
                self.save(step, state, buffer, meta)
                error = None
            except Exception as exc:  # orbax reports an OSError as its own ValueError
                error = exc
            finally:
                sys.stderr.flush()
                os.dup2(saved_fd, 2)
                os.close(saved_fd)
            captured.seek(0)
            report = captured.read()
        if error is None:
            sys.stderr.buffer.write(report)
            return True
        with contextlib.suppress(OSError):
            (directory.parent / "checkpoint_errors.log").write_bytes(report + f"{type(error).__name__}: {error}\n".encode())
        for unfinished in directory.glob(f"{step}.orbax-checkpoint-tmp*"):
            shutil.rmtree(unfinished, ignore_errors=True)
        with contextlib.suppress(Exception):
            self.manager.reload()
        print(f"warning: checkpoint {step} was not written ({describe_write_error(error)}); training goes on and the "
              f"next interval tries again; the newest on disk is {self.manager.latest_step()} "
              f"(details in {directory.parent / 'checkpoint_errors.log'})", file=sys.stderr, flush=True)
        return False

    def restore(self, state_template, buffer=None, step: int | None = None):
        """Restore checkpoint ``step`` (default: the newest) into the structure of ``state_template``;
        fill ``buffer`` from it when one is given and the checkpoint holds one. Returns (state, meta)."""
        from dacan_jax import migrate

        step = self.manager.latest_step() if step is None else step
        template = state_template._replace(key=jax.random.key_data(state_template.key))
        items = {"state": ocp.args.StandardRestore(jax.tree.map(ocp.utils.to_shape_dtype_struct, template)),
                 "meta": ocp.args.JsonRestore()}
        has_buffer = buffer is not None and (Path(self.manager.directory) / str(step) / "buffer").exists()
        if has_buffer:
            items["buffer"] = ocp.args.StandardRestore()
        try:
            restored = self.manager.restore(step, args=ocp.args.Composite(**items))
            state = restored["state"]
        except Exception:  # an earlier layout of the parameters (dacan_jax.migrate), or another agent's run
            items["state"] = ocp.args.StandardRestore()
            restored = self.manager.restore(step, args=ocp.args.Composite(**items))
            state = migrate.to_template(restored["state"], template)
        state = state._replace(key=jax.random.wrap_key_data(state.key))
        meta = restored["meta"]
        if has_buffer:
            empty = {k: v for k, v in buffer.state_dict()["arrays"].items() if not v.size}
            buffer.load_state_dict({"arrays": {**empty, **restored["buffer"]}, "counters": meta["buffer_counters"],
                                    "rng_state": meta["buffer_rng"]})
        return state, meta


def train(cfg, run_dir: Path, signals=None, resume: bool = False) -> int:
    """Train as ``cfg`` says, into ``run_dir``; the exit code (0, or 130 / 143 when stopped by
    SIGINT / SIGTERM after saving). ``signals``: a :class:`dacan_jax.faults.StopSignals` already
    installed (the CLI installs one before anything else), else one is installed here. ``resume``:
    continue from the newest checkpoint in ``run_dir`` (as ``cfg.resume`` does; a multirun job
    whose directory holds one)."""
    import dataclasses

    from dacan_jax import config as config_lib
    from dacan_jax import faults
    from dacan_jax.agents import make
    from dacan_jax.envs import HybridDoomEnv, doom_spec
    from dacan_jax.envs.vector import ThreadedEnvs
    from dacan_jax.replay import ReplayBuffer, ReplayPool

    # Hydra routes INFO logs to the console: orbax logs every file it renames, jax its backends.
    for name in ("absl", "jax"):
        logging.getLogger(name).setLevel(logging.WARNING)
    config_lib.validate(cfg)
    if cfg.train.overlap:  # before the first JAX operation (the checkpointer's included)
        from dacan_jax.loop import request_acting_device

        request_acting_device()
    resuming = cfg.resume is not None or resume
    checkpointer = Checkpointer(run_dir / "checkpoints", cfg.checkpoint.keep, cfg.checkpoint.save_buffer)
    if resuming:
        print(f"resuming {run_dir} from checkpoint step {checkpointer.manager.latest_step()}, writing on into it", flush=True)
    else:
        print(f"training {cfg.agent.name} on {cfg.env.scenario}; run directory {run_dir}", flush=True)

    # A resumed run keeps the seeding its checkpoint was made with (dacan_jax.seeding).
    streams = SeedStreams(cfg.seed, saved_seeding(checkpointer) if resuming else seeding.VERSION)
    env_config = config_lib.to_env_config(cfg.env, streams.engine_seed(0))
    agent_config = config_lib.to_agent_config(cfg.agent)
    agent = make(cfg.agent.name, doom_spec(env_config), agent_config)  # before the engine
    num_envs = cfg.env.num_envs
    frame_shape = env_config.frame_shape
    # The buffer forms n-step transitions with the agent's own gamma.
    n_step = {"n_step": getattr(agent_config, "n_step", 1), "gamma": getattr(agent_config, "gamma", 0.99)}
    if num_envs == 1:
        buffer = ReplayBuffer(cfg.buffer.capacity, frame_shape, env_config.frame_stack, agent.action_spec.num_continuous,
                              seed=streams.replay_seed(), **n_step)
    else:
        buffer = ReplayPool(num_envs, cfg.buffer.capacity, frame_shape, env_config.frame_stack,
                            agent.action_spec.num_continuous, seed=streams.replay_seed(), **n_step)
    own_signals = signals is None
    signals = faults.StopSignals() if own_signals else signals
    faults.EngineWatchdog.start()  # ends the engines even if this process is SIGKILLed
    envs = None
    try:
        envs = ThreadedEnvs(lambda i: HybridDoomEnv(dataclasses.replace(env_config, seed=streams.engine_seed(i))), num_envs)
        # Compiled as one program: the same bits as op-by-op init (tested), 3.5 s less startup
        # (an 8-step run 9.1-9.9 s against 12.2-13.9, three runs each, alternating).
        state = jax.jit(agent.init)(streams.init_key())
        meta = {"env_step": 0, "episodes": 0, "wall_time": 0.0}
        if resuming:
            try:
                state, meta = checkpointer.restore(state, buffer)
            except Exception as error:  # a corrupted or incompatible checkpoint
                raise UsageError(f"cannot restore the checkpoint in {run_dir / 'checkpoints'}: {type(error).__name__}: "
                                 f"{str(error).splitlines()[0] if str(error) else ''}") from None
        return run_loop(cfg, run_dir, envs, agent, state, buffer, checkpointer, meta, signals, resuming, streams)
    finally:
        if envs is not None:
            envs.close()
        faults.EngineWatchdog.stop()
        if own_signals:
            signals.restore()


def run_loop(cfg, run_dir, envs, agent, state, buffer, checkpointer, meta, signals, resuming: bool = False,
             streams: SeedStreams | None = None) -> int:
    """Step ``len(envs)`` engines with one batched ``act`` per step until ``train.total_steps``
    agent steps (transitions, summed over engines); update every ``train_freq`` of them.

    A stop signal ends the loop after the current step with a checkpoint (exit 130 / 143); a
    checkpoint that cannot be written is a warning and is tried again at the next interval."""
    from dacan_jax import faults
    from dacan_jax.envs.vizdoom_env import EngineFailure
    from dacan_jax.faults import NonFiniteUpdates, NonFiniteWatch
    from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

    from dacan_jax.agents.base import jit
    from dacan_jax.loop import Learner, update_due

    columns = (TextColumn("{task.description}"), BarColumn(), TextColumn("{task.completed}/{task.total}"),
               TextColumn("{task.fields[info]}"), TimeRemainingColumn())
    step, episodes = int(meta["env_step"]), int(meta["episodes"])
    log = MetricsLog(run_dir, resume_step=step if resuming else None)
    wall_offset = float(meta["wall_time"])
    start = time.perf_counter()
    title = f"{cfg.agent.name} on {cfg.env.scenario} (seed {cfg.seed})"
    learner = Learner(agent, state, overlap=cfg.train.overlap)
    if learner.acting_device is not None:
        print(f"train.overlap: acting on {learner.acting_device} while {learner.update_device} updates", flush=True)
    updates = int(state.step)
    streams = streams if streams is not None else SeedStreams(cfg.seed)
    act_key = streams.act_key()
    noise_key = learner.place(streams.noise_key())  # fold_in runs where act runs
    n = len(envs)
    # The loop's settings as plain ints: an OmegaConf attribute read costs 20 us, and the reads in the
    # loop were 8% of a py-spy profile of training; steps/s did not move measurably (README, Speed and memory).
    total_steps = int(cfg.train.total_steps)
    train_freq, batch_size = int(cfg.train.train_freq), int(cfg.train.batch_size)
    log_every_updates, checkpoint_every = int(cfg.train.log_every_updates), int(cfg.checkpoint.every_steps)
    reward_scale = float(cfg.env.reward_scale)
    newest_frame = buffer.newest_frame
    diagnostics = Diagnostics(agent, [buffer] if n == 1 else buffer.buffers,
                              float(getattr(agent.config, "gamma", 0.99)), streams.diagnostics_seed())

    @jit
    def act(state, obs, noise_state, step):
        """One act for all engines: the agent's act vmapped over observations, noise states and keys.
        The keys derive from the step counter (so a resumed run draws the same streams), in here
        because PRNG ops run eagerly outside jit cost about a millisecond each on the host."""
        keys = jax.random.split(jax.random.fold_in(act_key, step), n)
        return jax.vmap(agent.pure_act, in_axes=(None, 0, 0, 0, None))(state, obs, noise_state, keys, True)

    def wall() -> float:
        return wall_offset + time.perf_counter() - start

    saved = {"step": checkpointer.manager.latest_step()}

    def save(at_step: int) -> bool:
        """True when checkpoint ``at_step`` is on disk (written now, or already)."""
        if saved["step"] == at_step:
            return True  # this step is on disk already (the last periodic save, or the restored one)
        watch.check()  # a run of non-finite updates stops here, before its state is saved
        with signals.deferred():  # a signal during the write waits for it
            counters = {"env_step": at_step, "episodes": episodes, "wall_time": wall(), "seeding": streams.version,
                        "engine_restarts": engine_restarts(), "skipped_updates": skipped_updates()}
            if not checkpointer.try_save(at_step, learner.state, buffer, counters):
                return False
        saved["step"] = at_step
        plot_learning_curve(run_dir / "metrics.csv", run_dir / "learning_curve.png", title)
        return True

    watch = NonFiniteWatch(int(cfg.train.max_nonfinite_updates))

    def newest_checkpoint() -> str:
        latest = checkpointer.manager.latest_step()
        if latest is None:
            return f"{run_dir / 'checkpoints'} holds no checkpoint yet"
        return f"the newest checkpoint is {run_dir / 'checkpoints' / str(latest)} (resume=RUN_DIR resumes from it)"

    restarts_before = sum(getattr(env, "engine_restarts", 0) for env in envs.envs)

    def engine_restarts() -> int:
        """Engines replaced in this run, resumed parts included."""
        return sum(getattr(env, "engine_restarts", 0) for env in envs.envs) - restarts_before + int(meta.get("engine_restarts", 0))

    def skipped_updates() -> int:
        """Updates not applied as non-finite in this run, resumed parts included."""
        return watch.skipped + int(meta.get("skipped_updates", 0))

    # A run resumed without its buffer (checkpoint.save_buffer=false) fills it again before updating.
    if resuming and len(buffer) == 0 and step > 0:
        learning_starts_at = step + int(cfg.train.learning_starts)
        print(f"the checkpoint holds no replay buffer: collecting {int(cfg.train.learning_starts)} transitions "
              f"before the first update", flush=True)
    else:
        learning_starts_at = int(cfg.train.learning_starts)

    def new_noise(episode: int):
        return learner.init_noise(jax.random.fold_in(noise_key, episode))

    # Engine i starts episode number ``episodes + i``; every new episode takes the next free number.
    obs, noise = [], []
    for i, env in enumerate(envs.envs):
        obs.append(env.reset(seed=streams.episode_seed(episodes + i))[0])
        noise.append(new_noise(episodes + i))
    next_episode_seed = episodes + n
    noise_state = jax.tree.map(lambda *xs: jnp.stack(xs), *noise)
    episode_return, episode_length = [0.0] * n, [0] * n
    # Engine i's transitions go to its own buffer when there are several.
    add_transition = [buffer.add] if n == 1 else [functools.partial(buffer.add, i) for i in range(n)]
    recent_returns = collections.deque((float(r["return"]) for r in log.last_episodes), maxlen=100)
    recent_kills = collections.deque((float(r["kills"]) for r in log.last_episodes), maxlen=100)
    rate_step, rate_time = step, time.perf_counter()
    interrupted, failure, save_on_failure = False, None, True
    try:
        with signals.deferred(), Progress(*columns, disable=not sys.stdout.isatty()) as progress:
            task = progress.add_task(title, total=total_steps, completed=step, info="")
            while step < total_steps:
                action, noise_state = act(learner.acting, np.stack(obs), noise_state, np.int32(step))
                discrete, continuous = np.asarray(action.discrete), np.asarray(action.continuous)  # the one fetch
                if not np.isfinite(continuous).all():  # finite updates can still diverge (a learning rate far too large)
                    failure, save_on_failure = (f"the policy's continuous action is {continuous.tolist()} at step {step}: its "
                                                f"parameters have diverged ({watch.skipped} updates skipped as non-finite)"), False
                    break
                env_actions = [agent.to_env_action(int(discrete[i]), continuous[i]) for i in range(n)]
                try:
                    results = envs.step(env_actions)
                except EngineFailure as error:
                    failure, save_on_failure = f"{error}; stopped at step {step}", True
                    break
                diagnostics.on_action(np.concatenate([a_c for _, a_c in env_actions]))
                done_envs = []
                for i, (next_obs, reward, terminated, truncated, info) in enumerate(results):
                    if step >= total_steps:
                        break  # the last step's other engines: their transitions would overshoot the budget
                    add_transition[i](newest_frame(obs[i]), int(discrete[i]), continuous[i], reward * reward_scale,
                                      terminated, truncated, newest_frame(next_obs))
                    step += 1
                    obs[i] = next_obs
                    episode_return[i] += reward
                    episode_length[i] += 1
                    if terminated or truncated:
                        episodes += 1
                        log.write(kind="episode", step=step, wall_time=wall(), episode=episodes,
                                  **{"return": episode_return[i]}, kills=info["kills"], length=episode_length[i],
                                  ammo=info.get("ammo"), health=info.get("health"),
                                  engine_restarts=engine_restarts())
                        diagnostics.on_episode_end(i)
                        recent_returns.append(episode_return[i])
                        recent_kills.append(info["kills"])
                        try:
                            obs[i] = envs.envs[i].reset(seed=streams.episode_seed(next_episode_seed))[0]
                        except EngineFailure as error:
                            failure, save_on_failure = f"{error}; stopped at step {step}", True
                            break
                        done_envs.append((i, next_episode_seed))
                        next_episode_seed += 1
                        episode_return[i], episode_length[i] = 0.0, 0
                    if update_due(step, learning_starts_at, train_freq, buffer):
                        metrics = learner.update(buffer.sample(batch_size))
                        updates += 1  # counted here: reading learner.state.step would wait for the update
                        watch.push(updates, metrics)
                        if updates % log_every_updates == 0:
                            now = time.perf_counter()
                            rate = (step - rate_step) / max(now - rate_time, 1e-9)
                            rate_step, rate_time = step, now
                            values = {k: float(metrics[k]) for k in LOGGED_METRICS if k in metrics}  # fetched here only
                            values.update(diagnostics.row(learner.state))
                            watch.check()
                            values["skipped_updates"] = skipped_updates()
                            log.write(kind="train", step=step, wall_time=wall(), updates=updates,
                                      steps_per_s=rate, **values)
                            line = (f"step {step} | {rate:.0f} steps/s | return {np.mean(recent_returns or [0]):.2f} "
                                    f"| kills {np.mean(recent_kills or [0]):.2f} | critic loss {values['critic_loss']:.4f}")
                            progress.update(task, info=line)
                            if not sys.stdout.isatty():
                                print(line, flush=True)
                    if step % checkpoint_every == 0:
                        save(step)
                if failure is not None:
                    break
                for i, seed in done_envs:  # a fresh noise process for each new episode
                    noise_state = jax.tree.map(lambda all_, new: all_.at[i].set(new), noise_state, new_noise(seed))
                progress.update(task, completed=step)
                if signals.requested is not None:
                    interrupted = True
                    break
            final_saved = save(step) if save_on_failure else False
    except NonFiniteUpdates as error:
        raise RunFailed(f"{error}; stopped at step {step} without saving; {newest_checkpoint()}") from None
    finally:
        log.close()
    if failure is not None:
        raise RunFailed(f"{failure}; " + (f"checkpoint {step} saved. Resume with: python -m dacan_jax.train resume={run_dir}"
                                          if final_saved else f"not saved; {newest_checkpoint()}"))
    if interrupted and final_saved:
        print(f"stopped by {signals.requested} at step {step}; checkpoint saved in {run_dir / 'checkpoints' / str(step)}. "
              f"Resume with: python -m dacan_jax.train resume={run_dir}", flush=True)
    mean_kills = np.mean(recent_kills) if recent_kills else float("nan")
    print(f"done: {step} steps, {episodes} episodes, {wall():.0f}s; mean return of the last {len(recent_returns)} "
          f"episodes {np.mean(recent_returns or [float('nan')]):.2f}, mean kills {mean_kills:.2f}", flush=True)
    if not final_saved:
        raise RunFailed(f"the final checkpoint (step {step}) could not be written; {newest_checkpoint()}")
    return faults.exit_code(signals.requested) if interrupted else 0


def main(signals=None) -> int:
    from dacan_jax import faults

    signals = signals if signals is not None else faults.StopSignals(immediate=False)
    signals.immediate = True  # until training begins there is nothing to save: a signal stops at once
    code = {"rc": 0}
    try:
        signals.check()  # one that arrived while the modules were imported
        import hydra
        from hydra.core.hydra_config import HydraConfig

        from dacan_jax import config as config_lib

        try:
            given = sys.argv[1:]
            multirun = any(flag in given for flag in MULTIRUN_FLAGS)
            if multirun and any(a.startswith("resume=") for a in given):
                raise UsageError("resume= does not go with -m: rerunning the multirun command resumes its unfinished runs")
            argv = prepare_argv([a for a in given if a not in MULTIRUN_FLAGS])
            config_lib.register()
            if multirun:
                jobs = check_multirun(argv)
                on_ray = any(a.startswith("hydra/launcher=ray") for a in argv)
                if on_ray and not any("hydra.launcher.ray.remote.max_calls" in a for a in argv):
                    argv = argv + ["+hydra.launcher.ray.remote.max_calls=1"]  # a fresh worker process per job: JAX starts fresh
                how = "in parallel on Ray" if on_ray else "one after another"
                print(f"multirun: {jobs} jobs, {how}, under {MULTIRUN_DIR}/", flush=True)
            else:
                check_composition(argv)
        except UsageError as error:
            print(f"error: {error}", file=sys.stderr)
            return 2
        codes = []

        @hydra.main(version_base="1.3", config_path="conf", config_name="config")
        def _entry(cfg) -> None:
            if signals.requested is not None:
                return  # a multirun stopped by a signal starts no further job
            run_dir = Path(HydraConfig.get().runtime.output_dir)
            resume = False
            if multirun:  # rerunning the grid: finished runs are skipped, unfinished ones resumed
                done = checkpoint_steps(run_dir)
                if done and done[-1] >= cfg.train.total_steps:
                    print(f"skipping {run_dir}: finished (checkpoint {done[-1]} of train.total_steps={cfg.train.total_steps})",
                          flush=True)
                    codes.append(0)
                    return
                resume = bool(done)
            try:
                codes.append(train(cfg, run_dir, signals, resume=resume))
            except (UsageError, ValueError) as error:
                print(f"error: {error}", file=sys.stderr)
                codes.append(2)
            except RunFailed as error:
                print(f"error: {error}", file=sys.stderr)
                codes.append(1)
            except faults.Stopped as stop:
                code["stopped"] = stop

        sys.argv = [sys.argv[0]] + (["--multirun"] if multirun else []) + argv
        try:
            _entry()
        except SystemExit as exit_:
            codes.append(int(exit_.code or 0))
        if "stopped" in code:
            raise code["stopped"]
        return next((c for c in codes if c), 0)
    except faults.Stopped as stop:
        print(f"stopped by {stop.signal_name} before training began; nothing new to save", flush=True)
        return faults.exit_code(stop.signal_name)
    finally:
        signals.restore()


if __name__ == "__main__":
    os.environ.setdefault("HYDRA_FULL_ERROR", "0")
    raise SystemExit(main(_SIGNALS))

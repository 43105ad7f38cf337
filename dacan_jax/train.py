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
import logging
import os
import shlex
import sys
import time
from pathlib import Path

import jax
import numpy as np
import yaml

from dacan_jax import rundir, seeding
from dacan_jax.checkpointing import Checkpointer, checkpoint_meta, checkpoint_steps, restore_newest, saved_seeding
from dacan_jax.errors import RunFailed, UsageError
from dacan_jax.runlog import (
    LOGGED_METRICS,
    Diagnostics,
    MetricsLog,
    plot_learning_curve,
    record_provenance,
)
from dacan_jax.seeding import SeedStreams

CONF_DIR = Path(__file__).parent / "conf"


def group_choices(group: str) -> list[str]:
    return sorted(p.stem for p in (CONF_DIR / group).glob("*.yaml"))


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
    resume = [unquoted(arg.split("=", 1)[1]) for arg in argv if arg.startswith("resume=")]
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
    return previous + given + [f"resume={quoted(run_dir)}", f"hydra.run.dir={quoted(run_dir)}"]


def quoted(path) -> str:
    """``path`` as one Hydra override value: a multirun job's folder holds ``=`` and ``,``."""
    return "'" + str(path).replace("'", "\\'") + "'"


def unquoted(value: str) -> str:
    """A value as given on the command line, without the quotes Hydra would take off."""
    return value[1:-1] if len(value) >= 2 and value[0] == value[-1] and value[0] in "'\"" else value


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
    from omegaconf import OmegaConf

    from dacan_jax.config import compose

    try:
        return compose(argv)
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
                composed = compose([a for a in argv if not a.lstrip("+~").startswith(key + "=")])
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


def given_run_dir(argv: list[str]) -> Path | None:
    """The run directory that ``hydra.run.dir=`` names (the last one given), or None: Hydra's own."""
    given = [a.split("=", 1)[1] for a in argv if a.startswith("hydra.run.dir=")]
    return Path(unquoted(given[-1])).resolve() if given else None


def finished_budget(run_dir: Path, steps: list[int], train_cfg) -> str | None:
    """Why the run in ``run_dir`` (its checkpoint ``steps``) has used the budget of ``train_cfg``, or None:
    its newest checkpoint is at ``total_steps``, or holds ``total_episodes`` finished episodes."""
    if not steps:
        return None
    if steps[-1] >= train_cfg.total_steps:
        return f"checkpoint {steps[-1]} of train.total_steps={train_cfg.total_steps}"
    if train_cfg.total_episodes is not None:
        episodes = checkpoint_meta(run_dir, steps[-1]).get("episodes", 0)
        if episodes >= train_cfg.total_episodes:
            return f"checkpoint {steps[-1]} holds {episodes} episodes of train.total_episodes={train_cfg.total_episodes}"
    return None


def train(cfg, run_dir: Path, signals=None, resume: bool = False) -> int:
    """Train as ``cfg`` says, into ``run_dir``; the exit code (0, or 130 / 143 when stopped by
    SIGINT / SIGTERM after saving). ``signals``: a :class:`dacan_jax.faults.StopSignals` already
    installed (the CLI installs one before anything else), else one is installed here. ``resume``:
    continue from the newest checkpoint in ``run_dir`` (as ``cfg.resume`` does; a multirun job
    whose directory holds one)."""

    from dacan_jax import config as config_lib
    from dacan_jax import faults
    from dacan_jax.agents import make
    from dacan_jax.envs.factory import env_name, environment
    from dacan_jax.envs.vector import ThreadedEnvs
    from dacan_jax.networks import is_vector
    from dacan_jax.replay import make_buffer

    # Hydra routes INFO logs to the console: orbax logs every file it renames, jax its backends.
    for name in ("absl", "jax"):
        logging.getLogger(name).setLevel(logging.WARNING)
    config_lib.validate(cfg)
    if cfg.train.overlap:  # before the first JAX operation (the checkpointer's included)
        from dacan_jax.loop import request_acting_device

        request_acting_device()
    resuming = cfg.resume is not None or resume
    checkpointer = Checkpointer(run_dir / "checkpoints", cfg.checkpoint.keep, cfg.checkpoint.save_buffer)
    if not resuming:
        print(f"training {cfg.agent.name} on {env_name(cfg.env)}; run directory {run_dir}", flush=True)

    # A resumed run keeps the seeding its checkpoint was made with (dacan_jax.seeding).
    streams = SeedStreams(cfg.seed, saved_seeding(checkpointer) if resuming else seeding.VERSION)
    env = environment(cfg.env, streams.engine_seed(0))
    agent_config = config_lib.to_agent_config(cfg.agent)
    agent = make(cfg.agent.name, env.spec, agent_config)  # before the engine
    num_envs = cfg.env.num_envs
    # The buffer forms n-step transitions with the agent's own gamma.
    n_step = {"n_step": getattr(agent_config, "n_step", 1), "gamma": getattr(agent_config, "gamma", 0.99)}
    b = cfg.buffer
    prioritized = (dict(alpha=b.priority_alpha, beta=b.priority_beta, epsilon=b.priority_epsilon,
                        beta_steps=cfg.train.total_steps) if b.prioritized else None)
    buffer = make_buffer(num_envs, b.capacity, env.frame_shape, env.frame_stack, agent.action_spec.num_continuous,
                         vector=is_vector(env.spec.obs_shape), seed=streams.replay_seed(), prioritized=prioritized,
                         **n_step)
    own_signals = signals is None
    signals = faults.StopSignals() if own_signals else signals
    faults.EngineWatchdog.start()  # ends the engines even if this process is SIGKILLed
    envs = None
    try:
        envs = ThreadedEnvs(lambda i: env.make(streams.engine_seed(i)), num_envs)
        # Compiled as one program: the same bits as op-by-op init (tested), seconds less startup.
        state = jax.jit(agent.init)(streams.init_key())
        meta = {"env_step": 0, "episodes": 0, "wall_time": 0.0}
        if resuming:
            state, meta, step = restore_newest(checkpointer, state, buffer, run_dir)
            meta["restored_step"] = step
            print(f"resuming {run_dir} from checkpoint step {step}, writing on into it", flush=True)
        record_provenance(run_dir, streams.version, int(meta["env_step"]))
        from dacan_jax.loop import VALIDATION_SEED

        return run_training(cfg, run_dir, envs, agent, state, buffer, checkpointer, meta, signals, resuming, streams,
                            make_eval_env=lambda: env.make(VALIDATION_SEED))
    finally:
        if envs is not None:
            envs.close()
        faults.EngineWatchdog.stop()
        if own_signals:
            signals.restore()


def run_training(cfg, run_dir, envs, agent, state, buffer, checkpointer, meta, signals, resuming: bool = False,
                 streams: SeedStreams | None = None, make_eval_env=None) -> int:
    """:func:`dacan_jax.loop.run_loop` with the trainer's callbacks: the run log, the diagnostics,
    the non-finite watch, periodic checkpoints, the evaluations in training (``train.eval_every_steps``, each on a
    fresh engine from ``make_eval_env()``), the progress bar and the stop signals.

    A stop signal ends the loop after the current step with a checkpoint (exit 130 / 143); a
    checkpoint that cannot be written is a warning and is tried again at the next interval. A stop during an
    evaluation abandons it; resumed from a step whose evaluation is not logged, the run evaluates it first."""
    from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

    from dacan_jax import faults
    from dacan_jax.envs.factory import env_name
    from dacan_jax.faults import NonFiniteUpdates, NonFiniteWatch
    from dacan_jax.loop import VALIDATION_SEED, Callbacks, Learner, Position, Schedule, greedy_episodes, run_loop

    columns = (TextColumn("{task.description}"), BarColumn(), TextColumn("{task.completed}/{task.total}"),
               TextColumn("{task.fields[info]}"), TimeRemainingColumn())
    position = Position(int(meta["env_step"]), int(meta["episodes"]), int(state.step))
    wandb = None
    if cfg.logger == "wandb":
        from omegaconf import OmegaConf

        wandb = {"project": cfg.wandb.project, "entity": cfg.wandb.entity, "group": cfg.wandb.group,
                 "config": OmegaConf.to_container(cfg, resolve=True)}
    log = MetricsLog(run_dir, resume_step=position.step if resuming else None, wandb=wandb)
    wall_offset = float(meta["wall_time"])
    start = time.perf_counter()
    title = f"{cfg.agent.name} on {env_name(cfg.env)} (seed {cfg.seed})"
    learner = Learner(agent, state, overlap=cfg.train.overlap)
    if learner.acting_device is not None:
        print(f"train.overlap: acting on {learner.acting_device} while {learner.update_device} updates", flush=True)
    streams = streams if streams is not None else SeedStreams(cfg.seed)
    learning_starts = int(cfg.train.learning_starts)
    if resuming and len(buffer) == 0 and position.step > 0:  # resumed without its buffer: fill it again first
        print(f"the checkpoint holds no replay buffer: collecting {learning_starts} transitions before the first update",
              flush=True)
        learning_starts += position.step
    schedule = Schedule(total_steps=int(cfg.train.total_steps), learning_starts=learning_starts,
                        train_freq=int(cfg.train.train_freq), batch_size=int(cfg.train.batch_size),
                        log_every_updates=int(cfg.train.log_every_updates),
                        checkpoint_every=int(cfg.checkpoint.every_steps), reward_scale=float(cfg.env.reward_scale),
                        kill_reward=float(cfg.env.kill_reward), damage_penalty=float(cfg.env.damage_penalty),
                        skill_curriculum=tuple(int(k) for k in cfg.env.get("skill_curriculum", ())),
                        skill_stage_steps=int(cfg.env.get("skill_stage_steps", 0)),
                        total_episodes=None if cfg.train.total_episodes is None else int(cfg.train.total_episodes))
    diagnostics = Diagnostics(agent, [buffer] if len(envs) == 1 else buffer.buffers,
                              float(getattr(agent.config, "gamma", 0.99)), streams.diagnostics_seed())
    watch = NonFiniteWatch(int(cfg.train.max_nonfinite_updates))
    restarts_before = sum(getattr(env, "engine_restarts", 0) for env in envs.envs)
    recent_returns = collections.deque((float(r["return"]) for r in log.last_episodes), maxlen=100)
    recent_kills = collections.deque((float(r["kills"]) for r in log.last_episodes if r.get("kills") not in (None, "")),
                                     maxlen=100)  # none where the environment counts no kills (Platform)
    saved = {"step": meta.get("restored_step", checkpointer.manager.latest_step())}

    def wall() -> float:
        return wall_offset + time.perf_counter() - start

    def engine_restarts() -> int:
        """Engines replaced in this run, resumed parts included."""
        return sum(getattr(env, "engine_restarts", 0) for env in envs.envs) - restarts_before + int(meta.get("engine_restarts", 0))

    def skipped_updates() -> int:
        """Updates not applied as non-finite in this run, resumed parts included."""
        return watch.skipped + int(meta.get("skipped_updates", 0))

    def newest_checkpoint() -> str:
        latest = checkpointer.manager.latest_step()
        if latest is None:
            return f"{run_dir / 'checkpoints'} holds no checkpoint yet"
        return f"the newest checkpoint is {run_dir / 'checkpoints' / str(latest)} (resume=RUN_DIR resumes from it)"

    def save(at_step: int) -> bool:
        """True when checkpoint ``at_step`` is on disk (written now, or already)."""
        if saved["step"] == at_step:
            return True  # this step is on disk already (the last periodic save, or the restored one)
        watch.check()  # a run of non-finite updates stops here, before its state is saved
        with signals.deferred():  # a signal during the write waits for it
            counters = {"env_step": at_step, "episodes": position.episodes, "wall_time": wall(), "seeding": streams.version,
                        "engine_restarts": engine_restarts(), "skipped_updates": skipped_updates()}
            if not checkpointer.try_save(at_step, learner.state, buffer, counters):
                return False
        saved["step"] = at_step
        plot_learning_curve(run_dir / "metrics.csv", run_dir / "learning_curve.png", title)
        return True

    def on_episode(end) -> None:
        info = end.info
        log.write(kind="episode", step=end.step, wall_time=wall(), episode=end.episode,
                  **{"return": end.episode_return}, kills=info.get("kills"), length=end.length,
                  ammo=info.get("ammo"), health=info.get("health"), engine_restarts=engine_restarts(),
                  position_x=info.get("position_x"), position_y=info.get("position_y"),
                  doom_skill=getattr(envs.envs[end.env_index], "doom_skill", None))
        diagnostics.on_episode_end(end.env_index)
        recent_returns.append(end.episode_return)
        if "kills" in info:
            recent_kills.append(info["kills"])

    def on_log(step: int, updates: int, metrics: dict, rate: float) -> None:
        values = {k: float(metrics[k]) for k in LOGGED_METRICS if k in metrics}  # fetched here only
        values.update(diagnostics.row(learner.state))
        watch.check()
        values["skipped_updates"] = skipped_updates()
        log.write(kind="train", step=step, wall_time=wall(), updates=updates, steps_per_s=rate, **values)
        kills = f"| kills {np.mean(recent_kills):.2f} " if recent_kills else ""
        line = (f"step {step} | {rate:.0f} steps/s | return {np.mean(recent_returns or [0]):.2f} "
                f"{kills}| critic loss {values['critic_loss']:.4f}")
        progress.update(task, info=line)
        if not sys.stdout.isatty():
            print(line, flush=True)

    eval_every, eval_episodes = int(cfg.train.get("eval_every_steps", 0)), int(cfg.train.get("eval_episodes", 10))
    best = Best(run_dir / "best", position.step if resuming else 0) if eval_every else None
    next_eval = {"step": (position.step // eval_every + 1) * eval_every if eval_every else None}

    def check_eval_stop() -> None:
        if signals.requested is not None:
            raise EvaluationStopped

    def evaluate_in_training(step: int) -> None:
        """``eval_episodes`` greedy episodes on the validation seeds: an eval row, and best/ when it is the best."""
        # A fresh engine each time, as evaluate plays: an engine replays an episode seed the same way only after
        # the same episodes before it (its earlier episodes, under other parameters, shift later ones a little).
        env = make_eval_env()
        try:
            results, _ = greedy_episodes(env, agent, learner.state, eval_episodes, seed=VALIDATION_SEED,
                                         check_stop=check_eval_stop)
        except EvaluationStopped:
            return  # the loop stops after this step, with a checkpoint; the evaluation is not logged
        except faults.EngineFailure as error:
            print(f"warning: no evaluation at step {step} ({error}); training goes on", file=sys.stderr, flush=True)
            return
        finally:
            env.close()
        returns = np.array([r["return"] for r in results], float)
        kills = [r["kills"] for r in results if "kills" in r]
        log.write(kind="eval", step=step, wall_time=wall(), **{"return": float(returns.mean())},
                  return_std=float(returns.std()), kills=float(np.mean(kills)) if kills else None,
                  length=float(np.mean([r["length"] for r in results])))
        counters = {"env_step": step, "episodes": position.episodes, "wall_time": wall(), "seeding": streams.version,
                    "eval_return": float(returns.mean()), "eval_episodes": eval_episodes, "eval_seed": VALIDATION_SEED}
        saved_best = best.offer(step, float(returns.mean()), learner.state, counters, signals)
        line = (f"eval at step {step}: greedy return {returns.mean():.2f} +- {returns.std():.2f} over {eval_episodes} "
                f"episodes" + (f", kills {np.mean(kills):.2f}" if kills else "") +
                ("; the best so far, saved in best/" if saved_best else f"; the best is {best.value:.2f} at step {best.step}"))
        if sys.stdout.isatty():
            progress.console.print(line)
        else:
            print(line, flush=True)

    by_episodes = schedule.total_episodes is not None  # the bar counts what the budget counts

    def on_step(step: int) -> None:
        progress.update(task, completed=position.episodes if by_episodes else step)
        if eval_every and step >= next_eval["step"]:
            next_eval["step"] = (step // eval_every + 1) * eval_every
            evaluate_in_training(step)

    callbacks = Callbacks(on_action=diagnostics.on_action, on_episode=on_episode, on_update=watch.push, on_log=on_log,
                          on_checkpoint=save, on_step=on_step,
                          should_stop=lambda: signals.requested is not None)
    try:
        with signals.deferred(), Progress(*columns, disable=not sys.stdout.isatty()) as progress:
            if by_episodes:
                task = progress.add_task(f"{title}, episodes", total=schedule.total_episodes, completed=position.episodes,
                                         info="")
            else:
                task = progress.add_task(title, total=schedule.total_steps, completed=position.step, info="")
            if eval_every and resuming and position.step and position.step % eval_every == 0 \
                    and position.step not in log.eval_steps:
                evaluate_in_training(position.step)  # the restored step's, stopped or never run: as the loop would
            result = run_loop(envs, agent, learner, buffer, streams, schedule, callbacks, position)
            final_saved = save(position.step) if result.state_is_sound else False
    except NonFiniteUpdates as error:
        raise RunFailed(f"{error}; stopped at step {position.step} without saving; {newest_checkpoint()}") from None
    finally:
        log.close()
    step, episodes = position.step, position.episodes
    if result.failure is not None:
        failure = result.failure if result.state_is_sound else f"{result.failure} ({watch.skipped} updates skipped as non-finite)"
        raise RunFailed(f"{failure}; " + (f"checkpoint {step} saved. Resume with: python -m dacan_jax.train {shlex.quote(f'resume={run_dir}')}"
                                          if final_saved else f"not saved; {newest_checkpoint()}"))
    if result.stopped and final_saved:
        print(f"stopped by {signals.requested} at step {step}; checkpoint saved in {run_dir / 'checkpoints' / str(step)}. "
              f"Resume with: python -m dacan_jax.train {shlex.quote(f'resume={run_dir}')}", flush=True)
    kills = f", mean kills {np.mean(recent_kills):.2f}" if recent_kills else ""
    print(f"done: {step} steps, {episodes} episodes, {wall():.0f}s; mean return of the last {len(recent_returns)} "
          f"episodes {np.mean(recent_returns or [float('nan')]):.3f}{kills}", flush=True)
    if best is not None and best.step is not None:
        print(f"best validation return {best.value:.2f} at step {best.step}: {run_dir / 'best' / str(best.step)} "
              f"(python -m dacan_jax.evaluate run=RUN_DIR checkpoint=best)", flush=True)
    if not final_saved:
        raise RunFailed(f"the final checkpoint (step {step}) could not be written; {newest_checkpoint()}")
    return faults.exit_code(signals.requested) if result.stopped else 0


class EvaluationStopped(Exception):
    """A stop signal arrived during an evaluation in training: it is not finished, the loop stops."""


class Best:
    """``RUN_DIR/best/<step>/``: the checkpoint (no replay buffer) whose validation mean is the highest so far, with
    that mean in its counters (``eval_return``). Resumed from step ``resume_step``, a best saved after it is removed:
    the resumed run replays those steps, as its metrics.csv does."""

    def __init__(self, directory: Path, resume_step: int):
        import json
        import shutil

        self.directory, self.value, self.step, self.checkpointer = directory, float("-inf"), None, None
        for path in sorted(directory.glob("[0-9]*")) if directory.is_dir() else []:
            if not path.name.isdigit():
                continue
            if int(path.name) > resume_step:
                shutil.rmtree(path, ignore_errors=True)
                continue
            try:
                value = float(json.loads((path / "meta" / "metadata").read_text())["eval_return"])
            except (OSError, ValueError, KeyError):
                continue
            if value > self.value:
                self.value, self.step = value, int(path.name)

    def offer(self, step: int, value: float, state, counters: dict, signals) -> bool:
        """Save ``state`` as the best when ``value`` beats the best so far; True when it was saved."""
        if not value > self.value:
            return False
        if self.checkpointer is None:
            self.checkpointer = Checkpointer(self.directory, keep=1, save_buffer=False)
        with signals.deferred():
            if not self.checkpointer.try_save(step, state, None, counters):
                return False
        self.value, self.step = value, step
        return True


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

        grid_stop = None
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
                address = os.environ.get("RAY_ADDRESS") or next(
                    (a.split("=", 1)[1] for a in argv if a.lstrip("+").startswith("hydra.launcher.ray.init.address=")), None)
                if on_ray and address not in (None, "", "null", "local") and \
                        not any("hydra.launcher.ray.init.object_store_memory" in a for a in argv):
                    # The launcher sizes the object store of the local cluster it starts (75 MB); ray.init
                    # refuses any size when it joins an existing cluster, whose own size stands.
                    argv = argv + ["+hydra.launcher.ray.init.object_store_memory=null"]
                how = "in parallel on Ray" if on_ray else "one after another"
                sweep_dir = next((a.split("=", 1)[1] for a in argv if a.startswith("hydra.sweep.dir=")), MULTIRUN_DIR)
                print(f"multirun: {jobs} jobs, {how}, under {sweep_dir.rstrip('/')}/", flush=True)
                if on_ray:  # the jobs run in Ray's workers: a stop signal reaches them through a file
                    grid_stop = faults.GridStop(sweep_dir)
                    grid_stop.clear()  # a rerun resumes the grid
            else:
                cfg = check_composition(argv)
                resuming = any(a.startswith("resume=") for a in argv)
                if not resuming:  # a bad value is refused before Hydra makes the run's directory
                    try:
                        config_lib.validate(cfg)
                    except ValueError as error:
                        raise UsageError(str(error)) from None
                run_dir = given_run_dir(argv)
                if run_dir is not None:  # before Hydra writes its files into it
                    if resuming:
                        from omegaconf import OmegaConf

                        saved = yaml.safe_load((run_dir / ".hydra" / "config.yaml").read_text()) \
                            if (run_dir / ".hydra" / "config.yaml").exists() else {}
                        rundir.refuse_conflicts(saved or {}, OmegaConf.to_container(cfg, resolve=True))
                    else:
                        rundir.refuse_a_new_run_in(run_dir)
                    rundir.lock(run_dir)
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
                finished = finished_budget(run_dir, done, cfg.train)
                if finished:
                    print(f"skipping {run_dir}: finished ({finished})", flush=True)
                    codes.append(0)
                    return
                resume = bool(done)
            try:
                rundir.lock(run_dir)  # a grid job, or a run in Hydra's own timestamped directory
            except UsageError as error:
                print(f"error: {error}", file=sys.stderr)
                codes.append(2)
                return
            job_stop = None
            if signals.pid != os.getpid():
                # A Ray worker: ``signals`` is an unpickled copy of the driver's, not installed here. The
                # job gets the worker's own, so that SIGINT or SIGTERM to the worker, or the driver's
                # (through GridStop), stop it with a checkpoint, as in a run of its own.
                job_stop = faults.GridStop(HydraConfig.get().sweep.dir)
                if job_stop.requested() is not None:
                    print(f"not starting {run_dir}: the grid was stopped by {job_stop.requested()}", flush=True)
                    return
            try:
                with job_stop.in_worker() if job_stop is not None else contextlib.nullcontext(signals) as job_signals:
                    codes.append(train(cfg, run_dir, job_signals, resume=resume))
            except (UsageError, ValueError) as error:
                print(f"error: {error}", file=sys.stderr)
                codes.append(2)
            except RunFailed as error:
                print(f"error: {error}", file=sys.stderr)
                codes.append(1)
            except faults.Stopped as stop:
                if job_stop is not None:  # in a worker: the driver goes on to its own message
                    print(f"stopped {run_dir} by {stop.signal_name} before training began; nothing new to save",
                          flush=True)
                else:
                    code["stopped"] = stop

        sys.argv = [sys.argv[0]] + (["--multirun"] if multirun else []) + argv
        if grid_stop is not None:
            signals.immediate = False  # the driver passes a signal on and waits for its jobs to save
        try:
            with grid_stop.requested_on(signals) if grid_stop is not None else contextlib.nullcontext():
                _entry()
        except SystemExit as exit_:
            codes.append(int(exit_.code or 0))
        if grid_stop is not None and signals.requested is not None:
            print(f"grid stopped by {signals.requested}: its running jobs saved a checkpoint and no further job "
                  "started; rerun the same command to resume it", flush=True)
            return faults.exit_code(signals.requested)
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

"""Every way a run stops or breaks: real signals to real trainer processes on the real engine, an
engine killed under the trainer, learning rates that blow up, a real full disk, bad config values."""

import csv
import errno
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import jax
import numpy as np
import psutil
import pytest

from dacan_jax.agents import (
    DacanConfig,
    DdpgConfig,
    DdqnConfig,
    HybridSacConfig,
    MaddpgConfig,
    NncConfig,
    make,
)
from dacan_jax.checkpointing import checkpoint_steps
from dacan_jax.envs import EnvSpec
from dacan_jax.replay import Batch

TINY = ["train.learning_starts=64", "buffer.capacity=1500", "train.log_every_updates=10", "train.batch_size=16"]


def trainer(*args, **popen):
    """A trainer in a session of its own: a signal to its process group reaches it and its children
    (as Ctrl-C in a terminal does), not pytest."""
    return subprocess.Popen([sys.executable, "-m", "dacan_jax.train", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True, **popen)


def run_train(*args, timeout=240):
    return subprocess.run([sys.executable, "-m", "dacan_jax.train", *args], capture_output=True, text=True, timeout=timeout)


def read_rows(run_dir):
    with open(run_dir / "metrics.csv") as f:
        return list(csv.DictReader(f))


def engines_of(pid):
    try:
        return [p for p in psutil.Process(pid).children(recursive=True) if "vizdoom" in " ".join(p.cmdline())]
    except psutil.NoSuchProcess:
        return []


def wait_for(condition, timeout=180, every=0.3):
    deadline = time.time() + timeout
    while time.time() < deadline:
        if condition():
            return True
        time.sleep(every)
    return False


def learning(run_dir):
    return (run_dir / "metrics.csv").exists() and any(r["kind"] == "train" for r in read_rows(run_dir))


def gone(processes, timeout=10):
    return wait_for(lambda: not any(p.is_running() and p.status() != psutil.STATUS_ZOMBIE for p in processes),
                    timeout, 0.1)


# -- stop signals --------------------------------------------------------------------------------------


def test_ctrl_c_to_the_process_group_saves_where_it_stopped_and_resume_fills_the_buffer_first(tmp_path):
    """SIGINT to the whole process group, the engine included, as a terminal's Ctrl-C sends it: the
    engine keeps running until the trainer has saved, then the trainer ends it. The run saves no
    buffer, so the resumed one collects learning_starts transitions before its first update."""
    run_dir = tmp_path / "run"
    proc = trainer("train.total_steps=100000", "checkpoint.every_steps=100000", "checkpoint.save_buffer=false", *TINY,
                   f"hydra.run.dir={run_dir}")
    assert wait_for(lambda: learning(run_dir)), proc.communicate(timeout=5)
    engines = engines_of(proc.pid)
    assert engines
    os.killpg(proc.pid, signal.SIGINT)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err[-2000:]
    assert "Traceback" not in err and "Error" not in err, err[-2000:]
    (stopped_at,) = checkpoint_steps(run_dir)
    assert stopped_at > 64
    assert f"stopped by SIGINT at step {stopped_at}; checkpoint saved in {run_dir / 'checkpoints' / str(stopped_at)}. " \
           f"Resume with: python -m dacan_jax.train resume={run_dir}" in out
    assert gone(engines)

    result = run_train(f"resume={run_dir}", f"train.total_steps={stopped_at + 150}", "train.learning_starts=100")
    assert result.returncode == 0, result.stderr[-2000:]
    assert "the checkpoint holds no replay buffer: collecting 100 transitions before the first update" in result.stdout
    resumed = [int(r["step"]) for r in read_rows(run_dir) if r["kind"] == "train" and int(r["step"]) > stopped_at]
    assert resumed and min(resumed) >= stopped_at + 100
    assert checkpoint_steps(run_dir)[-1] == stopped_at + 150


def test_sigint_while_starting_up_exits_cleanly(tmp_path):
    """A signal as soon as the trainer says it starts (building and compiling the agent, starting the
    engine): nothing to save, one line, exit code 130, no engine left behind."""
    run_dir = tmp_path / "run"
    proc = trainer("train.total_steps=1000", *TINY, f"hydra.run.dir={run_dir}")
    first = proc.stdout.readline()
    assert first.startswith("training dacan on defend_the_center")
    children = psutil.Process(proc.pid).children(recursive=True)
    os.killpg(proc.pid, signal.SIGINT)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err[-2000:]
    assert "Traceback" not in err, err[-2000:]
    assert "stopped by SIGINT" in out
    assert gone([p for p in children if "vizdoom" in " ".join(p.cmdline())] + engines_of(proc.pid))


def test_a_signal_landing_inside_a_library_still_stops_with_its_name():
    """A real SIGINT delivered while OmegaConf is reading a config value (as when the trainer reads its
    config at start-up): the library's ``except Exception`` must not catch the stop and raise something
    else of its own (the stop's name lost in its message, as CI once saw)."""
    from omegaconf import OmegaConf

    from dacan_jax import faults

    def interrupted():
        os.kill(os.getpid(), signal.SIGINT)  # the handler runs in this thread, inside OmegaConf's resolution
        time.sleep(5)
        return 0.15

    OmegaConf.register_new_resolver("interrupted_read", interrupted, replace=True)
    signals = faults.StopSignals(immediate=True)
    try:
        cfg = OmegaConf.create({"agent": {"noise": {"ou_theta": "${interrupted_read:}"}}})
        with pytest.raises(faults.Stopped) as stop:
            cfg.agent.noise.ou_theta
    finally:
        signals.restore()
        OmegaConf.clear_resolver("interrupted_read")
    assert stop.value.signal_name == "SIGINT"
    assert faults.exit_code(stop.value.signal_name) == 130


@pytest.mark.parametrize("where", ["gc callback", "__del__"])
def test_a_signal_landing_where_python_ignores_exceptions_stops_after_it(where, monkeypatch):
    """A real SIGINT whose handler runs inside a garbage-collector callback (as JAX's ``_xla_gc_callback``
    at start-up, which CI once saw) or a ``__del__``: Python would print the stop as "Exception ignored"
    and go on. It stops once that code has returned, and nothing is reported as unraisable."""
    import gc

    from dacan_jax import faults

    unraisable = []
    monkeypatch.setattr(sys, "unraisablehook", unraisable.append)
    ran = []

    def interrupted(*args):
        os.kill(os.getpid(), signal.SIGINT)  # the handler runs in this thread, inside this function
        sum(range(1000))
        ran.append("to its end")

    class Dying:
        def __del__(self):
            interrupted()

    signals = faults.StopSignals(immediate=True)
    try:
        with pytest.raises(faults.Stopped) as stop:
            if where == "gc callback":
                gc.callbacks.append(interrupted)
                try:
                    gc.collect()
                finally:
                    gc.callbacks.remove(interrupted)
            else:
                Dying()
            time.sleep(5)  # not reached: the stop lands before
    finally:
        signals.restore()
    assert stop.value.signal_name == "SIGINT" and ran and not unraisable


def test_sigkill_leaves_no_engine_behind(tmp_path):
    run_dir = tmp_path / "run"
    proc = trainer("train.total_steps=100000", *TINY, f"hydra.run.dir={run_dir}")
    assert wait_for(lambda: learning(run_dir))
    engines = engines_of(proc.pid)
    assert engines
    proc.kill()
    proc.communicate(timeout=60)
    assert gone(engines, timeout=10), "the engine outlived its SIGKILLed trainer"


# -- the engine dying mid-run ---------------------------------------------------------------------------


def test_an_engine_killed_mid_run_is_restarted_and_counted(tmp_path):
    run_dir = tmp_path / "run"
    proc = trainer("train.total_steps=600", "checkpoint.every_steps=600", *TINY, f"hydra.run.dir={run_dir}")
    assert wait_for(lambda: learning(run_dir))
    (engine,) = engines_of(proc.pid)
    engine.kill()
    out, err = proc.communicate(timeout=180)
    assert proc.returncode == 0, err[-2000:]
    assert "done: 600 steps" in out
    episodes = [r for r in read_rows(run_dir) if r["kind"] == "episode"]
    assert int(episodes[-1]["engine_restarts"]) == 1
    assert engine.pid not in [p.pid for p in engines_of(proc.pid)]

    # Evaluation stops as cleanly: Ctrl-C to its process group while it plays.
    evaluation = subprocess.Popen([sys.executable, "-m", "dacan_jax.evaluate", f"run={run_dir}", "episodes=1000"],
                                  stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    assert evaluation.stdout.readline().startswith("evaluating dacan")
    assert wait_for(lambda: engines_of(evaluation.pid), timeout=60)
    engines = engines_of(evaluation.pid)
    time.sleep(1.0)
    os.killpg(evaluation.pid, signal.SIGINT)
    out, err = evaluation.communicate(timeout=180)  # it may be compiling the policy: the handler runs after
    assert evaluation.returncode == 130, err[-2000:]
    assert "stopped by SIGINT during the evaluation; nothing written" in out
    assert "Traceback" not in err
    assert gone(engines)


def test_an_engine_that_keeps_failing_is_an_engine_failure():
    from dacan_jax.envs import DoomEnvConfig, HybridDoomEnv
    from dacan_jax.envs.vizdoom_env import MAX_CONSECUTIVE_RESTARTS, EngineFailure

    env = HybridDoomEnv(DoomEnvConfig())
    try:
        env.reset(seed=0)
        for restart in range(1, MAX_CONSECUTIVE_RESTARTS + 1):
            os.kill(next(iter(env.engine_pids)), signal.SIGKILL)
            time.sleep(0.2)
            _, reward, terminated, truncated, info = env.step((0, np.zeros(1)))
            assert (reward, terminated, truncated, info["engine_restart"]) == (0.0, False, True, True)
            assert env.engine_restarts == restart
            env.reset(seed=restart)  # plays on the new engine
            env.step((0, np.zeros(1)))
        os.kill(next(iter(env.engine_pids)), signal.SIGKILL)
        time.sleep(0.2)
        with pytest.raises(EngineFailure, match=f"failed {MAX_CONSECUTIVE_RESTARTS + 1} times in a row"):
            env.step((0, np.zeros(1)))
    finally:
        env.close()


# -- non-finite updates --------------------------------------------------------------------------------

SPEC = EnvSpec((36, 36, 2), 4, 1, ("NoOp", "Shoot", "WalkAndShoot", "Walk"), 10.0, (-8.0, -4.0, -2.0, 2.0, 4.0, 8.0))
SMALL = dict(torso_features=32, actor_to_critic=32)
CONFIGS = {"dacan": DacanConfig(**SMALL, critic_trunk=16), "ddqn": DdqnConfig(torso_features=32),
           "ddpg": DdpgConfig(**SMALL), "maddpg": MaddpgConfig(**SMALL), "nnc": NncConfig(**SMALL),
           "hybrid_sac": HybridSacConfig(**SMALL)}


def batch_of(agent, reward):
    rng = np.random.default_rng(0)
    k, m = agent.action_spec
    return Batch(rng.integers(0, 256, (8, 36, 36, 2), dtype=np.uint8), rng.integers(0, k, 8).astype(np.int32),
                 rng.uniform(-1, 1, (8, m)).astype(np.float32), np.full(8, reward, np.float32), np.zeros(8, np.float32),
                 rng.integers(0, 256, (8, 36, 36, 2), dtype=np.uint8))


@pytest.mark.parametrize("name", sorted(CONFIGS))
def test_a_non_finite_update_is_not_applied(name):
    """A NaN reward makes every loss NaN: update_ok is False and the parameters, the targets and the
    optimizer states are as they were; a finite batch is applied as before."""
    agent = make(name, SPEC, CONFIGS[name])
    state = agent.init(jax.random.key(0))
    before = jax.tree.map(np.asarray, (state.params, state[1]))
    bad, metrics = agent.pure_update_step(state, batch_of(agent, np.nan))
    assert not bool(metrics["update_ok"])
    jax.tree.map(np.testing.assert_array_equal, jax.tree.map(np.asarray, (bad.params, bad[1])), before)
    good, metrics = agent.pure_update_step(state, batch_of(agent, 1.0))
    assert bool(metrics["update_ok"])
    changed = jax.tree.map(lambda a, b: not np.array_equal(np.asarray(a), b), good.params.online, before[0].online)
    assert any(jax.tree.leaves(changed))


@pytest.mark.parametrize("agent, rate", [("dacan", ["agent.critic_learning_rate=1e30", "agent.actor_learning_rate=1e30"]),
                                         ("ddqn", ["agent.learning_rate=1e30"])])
def test_a_learning_rate_that_blows_up_stops_the_run_with_finite_checkpoints(tmp_path, agent, rate):
    from dacan_jax.checkpointing import all_finite
    from dacan_jax.evaluate import load_run

    run_dir = tmp_path / "run"
    result = run_train(f"agent={agent}", "train.total_steps=3000", "checkpoint.every_steps=50", *TINY, *rate,
                       f"hydra.run.dir={run_dir}")
    assert result.returncode == 1, result.stderr[-2000:]
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), result.stderr[-2000:]
    assert ("non-finite critic_loss and were not applied" in lines[0]) or ("parameters have diverged" in lines[0])
    assert f"the newest checkpoint is {run_dir / 'checkpoints'}" in lines[0]
    steps = checkpoint_steps(run_dir)
    assert steps and max(steps) < 3000
    for step in steps:
        assert bool(all_finite(load_run(run_dir, step).state))


# -- a checkpoint that cannot be written ----------------------------------------------------------------


def mount_tmpfs(path: Path, size: str) -> bool:
    path.mkdir(parents=True)
    try:
        return subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(path)],
                              capture_output=True).returncode == 0
    except OSError:
        return False


def test_a_full_disk_is_a_warning_training_goes_on_and_the_older_checkpoint_restores(tmp_path):
    """checkpoints/ on an 80 MiB tmpfs that holds one checkpoint (a run directory on a full disk)."""
    from dacan_jax.evaluate import load_run

    run_dir = tmp_path / "run"
    if not mount_tmpfs(run_dir / "checkpoints", "80m"):
        pytest.skip("cannot mount a tmpfs here (test_a_failing_write_is_a_warning covers the writer raising ENOSPC)")
    try:
        result = run_train("train.total_steps=700", "checkpoint.every_steps=200", *TINY, f"hydra.run.dir={run_dir}")
        assert result.returncode == 1, result.stderr[-2000:]
        assert "done: 700 steps" in result.stdout  # trained to the end
        warnings = [line for line in result.stderr.splitlines() if line.startswith("warning: checkpoint")]
        assert [w.split()[2] for w in warnings] == ["400", "600", "700"]
        assert all("(ENOSPC" in w and "training goes on" in w for w in warnings)
        assert result.stderr.splitlines()[-1] == (f"error: the final checkpoint (step 700) could not be written; the newest "
                                                  f"checkpoint is {run_dir / 'checkpoints' / '200'} (resume=RUN_DIR resumes from it)")
        assert "Traceback" not in result.stderr
        assert checkpoint_steps(run_dir) == [200] and load_run(run_dir, 200).step == 200
    finally:
        subprocess.run(["umount", str(run_dir / "checkpoints")], capture_output=True)


def test_a_failing_write_is_a_warning_and_the_older_checkpoint_restores(tmp_path, capsys, monkeypatch):
    from dacan_jax.checkpointing import Checkpointer
    from dacan_jax.replay import ReplayBuffer

    agent = make("ddqn", SPEC, CONFIGS["ddqn"])
    state = agent.init(jax.random.key(0))
    buffer = ReplayBuffer(16, (36, 36), 2, 0)
    checkpointer = Checkpointer(tmp_path / "checkpoints", keep=2, save_buffer=False)
    assert checkpointer.try_save(10, state, buffer, {"env_step": 10})

    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(checkpointer.manager, "save", full)
    capsys.readouterr()
    assert not checkpointer.try_save(20, state, buffer, {"env_step": 20})
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith("warning: checkpoint 20 was not written (ENOSPC: No space left on device)")
    monkeypatch.undo()
    restored, meta = checkpointer.restore(state)
    assert meta["env_step"] == 10
    jax.tree.map(np.testing.assert_array_equal, jax.tree.map(np.asarray, restored.params), jax.tree.map(np.asarray, state.params))


# -- values that pass the types but would break mid-run ------------------------------------------------


@pytest.mark.parametrize("args, message", [
    (["agent.noise.ou_dt=-1"], "ou_dt=-1.0; it must be a finite number > 0"),
    (["agent.entropy_coef=nan"], "entropy_coef=nan; it must be a finite number"),
    (["agent=hybrid_sac", "agent.initial_alpha=inf"], "initial_alpha=inf; it must be a finite number"),
    (["agent.torso_features=0"], "torso_features=0; it must be an integer >= 1"),
    (["seed=-1"], "seed=-1; it must be an integer >= 0"),
    (["train.max_nonfinite_updates=0"], "train.max_nonfinite_updates=0; it must be a positive integer"),
])
def test_bad_values_are_one_line_before_any_engine_starts(tmp_path, args, message):
    result = run_train(*args, f"hydra.run.dir={tmp_path / 'run'}", timeout=120)
    assert result.returncode == 2
    assert [line for line in result.stderr.splitlines() if line.strip()] == [f"error: {message}"], result.stderr[-1500:]

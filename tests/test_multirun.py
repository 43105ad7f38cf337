"""Hydra's multirun through the real CLI: one directory per job named from its overrides, every job
validated before the first starts, and a rerun of the same command that skips finished runs and
resumes unfinished ones."""

import json
import os
import re
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

from dacan_jax.checkpointing import checkpoint_steps

TINY = ["train.total_steps=150", "checkpoint.every_steps=100", "train.learning_starts=64", "buffer.capacity=1500",
        "train.log_every_updates=10", "train.batch_size=16"]


# Ray folds similar lines of several workers into one ("[repeated 2x across cluster]").
ENV = {**os.environ, "RAY_DEDUP_LOGS": "0"}


def multirun(*args, timeout=600):
    return subprocess.run([sys.executable, "-m", "dacan_jax.train", "-m", *args], capture_output=True, text=True,
                          timeout=timeout, env=ENV)


def test_a_grid_runs_every_job_and_a_rerun_skips_finished_and_resumes_unfinished(tmp_path):
    sweep = tmp_path / "multirun"
    result = multirun("seed=0,1", *TINY, f"hydra.sweep.dir={sweep}")
    assert result.returncode == 0, result.stderr[-2000:]
    assert result.stdout.splitlines()[0] == f"multirun: 2 jobs, one after another, under {sweep}/"
    runs = sorted(p for p in sweep.iterdir() if p.is_dir())
    names = ("buffer.capacity=1500,checkpoint.every_steps=100,seed={},train.batch_size=16,train.learning_starts=64,"
             "train.log_every_updates=10")
    assert [p.name for p in runs] == [names.format(0), names.format(1)]  # the budget is not in the name
    assert [checkpoint_steps(p) for p in runs] == [[100, 150], [100, 150]]
    meta = json.loads((runs[0] / "checkpoints" / "150" / "meta" / "metadata").read_text())
    assert meta["seeding"] == 2  # new runs draw every stream from SeedSequence(seed) (dacan_jax.seeding)

    shutil.rmtree(runs[1] / "checkpoints" / "150")  # as if the grid had been stopped during seed 1
    result = multirun("seed=0,1", *TINY, f"hydra.sweep.dir={sweep}")
    assert result.returncode == 0, result.stderr[-2000:]
    assert f"skipping {runs[0]}: finished (checkpoint 150 of train.total_steps=150)" in result.stdout
    assert f"resuming {runs[1]} from checkpoint step 100, writing on into it" in result.stdout
    assert result.stdout.count("done: 150 steps") == 1
    assert checkpoint_steps(runs[1]) == [100, 150]


def test_a_grid_with_an_episode_budget_skips_a_run_that_has_it_and_extends_it_when_it_grows(tmp_path):
    sweep = tmp_path / "multirun"
    grid = ("experiment=deadly_corridor", "seed=0", "train.total_steps=5000", *TINY[1:], f"hydra.sweep.dir={sweep}")
    result = multirun(*grid, "train.total_episodes=2")
    assert result.returncode == 0, result.stderr[-2000:]
    (run,) = [p for p in sweep.iterdir() if p.is_dir()]
    assert "total_episodes" not in run.name and "total_steps" not in run.name  # budgets are left out of the name
    (step,) = checkpoint_steps(run)
    result = multirun(*grid, "train.total_episodes=2")
    assert result.returncode == 0, result.stderr[-2000:]
    assert f"skipping {run}: finished (checkpoint {step} holds 2 episodes of train.total_episodes=2)" in result.stdout
    result = multirun(*grid, "train.total_episodes=3")
    assert result.returncode == 0, result.stderr[-2000:]
    assert f"resuming {run} from checkpoint step {step}" in result.stdout and ", 3 episodes" in result.stdout
    assert json.loads((run / "checkpoints" / str(checkpoint_steps(run)[-1]) / "meta" / "metadata").read_text())["episodes"] == 3


def test_a_bad_value_in_any_job_is_one_line_before_any_job_starts(tmp_path):
    result = multirun("seed=0,-1", "agent=dacan,ddqn", f"hydra.sweep.dir={tmp_path / 'multirun'}", timeout=120)
    assert result.returncode == 2
    assert result.stderr.strip() == "error: job seed=-1 agent=dacan: seed=-1; it must be an integer >= 0"
    assert not (tmp_path / "multirun").exists()
    result = multirun("agent=dacan,sac", f"hydra.sweep.dir={tmp_path / 'multirun'}", timeout=120)
    assert result.returncode == 2
    assert result.stderr.startswith("error: unknown agent 'sac'; valid choices: dacan,")
    result = multirun("resume=runs/x", timeout=120)
    assert result.returncode == 2 and "resume= does not go with -m" in result.stderr


def test_ctrl_c_stops_a_ray_grid_with_a_checkpoint_per_running_job_and_a_rerun_resumes_it(tmp_path):
    """A grid on a local Ray cluster (``pip install -e ".[ray]"``): two jobs run at once, each in a Ray
    worker process of its own. SIGINT to the driver's process group, as a terminal's Ctrl-C: Ray's workers
    are in groups of their own, so the request reaches them through ``stop_requested`` in the sweep
    directory. The two running jobs save and stop, the queued third does not start, and the rerun clears
    the file and runs the third to its budget on Ray."""
    pytest.importorskip("hydra_plugins.hydra_ray_launcher")
    sweep = tmp_path / "multirun"
    out = tmp_path / "driver.log"
    args = ["hydra/launcher=ray", "+hydra.launcher.ray.remote.num_cpus=1", "seed=0,1,2", *TINY,
            f"hydra.sweep.dir={sweep}"]
    with open(out, "w") as log:
        driver = subprocess.Popen([sys.executable, "-m", "dacan_jax.train", "-m", *args, "train.total_steps=100000"],
                                  stdout=log, stderr=subprocess.STDOUT, text=True, start_new_session=True, env=ENV)
    try:
        deadline = time.monotonic() + 600
        while time.monotonic() < deadline and driver.poll() is None:  # both running jobs past step 200
            steps = {}
            for pid, step in re.findall(r"pid=(\d+)\).*?step (\d+) \|", out.read_text()):
                steps[pid] = max(steps.get(pid, 0), int(step))
            if len(steps) == 2 and min(steps.values()) >= 200:
                break
            time.sleep(1)
        assert driver.poll() is None, out.read_text()[-3000:]
        os.killpg(driver.pid, signal.SIGINT)
        assert driver.wait(timeout=180) == 130, out.read_text()[-3000:]
    finally:
        if driver.poll() is None:
            os.killpg(driver.pid, signal.SIGKILL)
    text = out.read_text()
    assert f"multirun: 3 jobs, in parallel on Ray, under {sweep}/" in text.splitlines()
    assert "grid stopped by SIGINT: its running jobs saved a checkpoint" in text
    runs = {int(re.search(r"seed=(\d)", p.name).group(1)): p for p in sweep.iterdir() if p.is_dir()}
    saved = {seed: checkpoint_steps(run) for seed, run in runs.items()}
    started = [seed for seed, steps in saved.items() if steps]
    assert len(started) == 2, saved  # the third job did not start
    for seed in started:
        stopped_at = int(re.search(rf"stopped by SIGINT at step (\d+); checkpoint saved in {re.escape(str(runs[seed]))}",
                                   text).group(1))
        assert saved[seed][-1] == stopped_at >= 200
    assert (sweep / "stop_requested").read_text().strip() == "SIGINT"

    result = multirun(*args, "train.total_steps=150", timeout=600)  # the stopped jobs are past 150: finished
    assert result.returncode == 0, result.stderr[-2000:]
    assert result.stdout.splitlines()[0] == f"multirun: 3 jobs, in parallel on Ray, under {sweep}/"
    assert not (sweep / "stop_requested").exists()
    assert result.stdout.count("skipping ") == 2
    runs = {int(re.search(r"seed=(\d)", p.name).group(1)): p for p in sweep.iterdir() if p.is_dir()}
    (queued,) = {0, 1, 2} - set(started)
    assert checkpoint_steps(runs[queued]) == [100, 150]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def listening(port: int) -> bool:
    with socket.socket() as s:
        return s.connect_ex(("127.0.0.1", port)) == 0


def test_a_grid_on_an_existing_ray_cluster_named_by_ray_address(tmp_path):
    """The README's cluster command, against a head node started here (``ray start --head``), by its
    GCS address (the one ``ray start`` prints for joining): the job runs on that cluster's worker and
    completes. (Its Ray Client address, ``ray://``, spawns a client server per driver, which failed to
    start in CI and, by hand with Ray 2.61, whenever token authentication was on: the README says so.)"""
    pytest.importorskip("hydra_plugins.hydra_ray_launcher")
    gcs, client = free_port(), free_port()  # its own client-server port too, so a default one in use cannot clash
    # Its own temp dir (short: Ray's socket paths must fit 107 bytes), so that its address file, which
    # a killed head leaves behind, is not the one a later local ray.init finds in /tmp/ray.
    temp = tempfile.mkdtemp(prefix="rayhead", dir="/tmp")
    # Ray's token authentication (on by default in Ray 2.61): the head and every driver read the
    # cluster's token; here from a file of this test's, not the user's ~/.ray/auth_token.
    token = Path(temp) / "auth_token"
    token.write_text(secrets.token_hex(32))
    env = {**ENV, "RAY_AUTH_TOKEN_PATH": str(token)}
    head_log = tmp_path / "head.log"
    with head_log.open("w") as log:  # the head writes to its own copy of the descriptor
        head = subprocess.Popen([os.path.join(os.path.dirname(sys.executable), "ray"), "start", "--head", "--block",
                                 "--num-cpus=1", f"--port={gcs}", f"--ray-client-server-port={client}",
                                 f"--temp-dir={temp}", "--include-dashboard=false", "--disable-usage-stats"],
                                stdout=log, stderr=subprocess.STDOUT, start_new_session=True, env=env)
    try:
        sweep = tmp_path / "multirun"
        deadline = time.monotonic() + 120
        while not listening(gcs) and head.poll() is None and time.monotonic() < deadline:  # the head takes some seconds to start
            time.sleep(1)
        assert head.poll() is None and listening(gcs), head_log.read_text()[-2000:]
        result = subprocess.run([sys.executable, "-m", "dacan_jax.train", "-m", "hydra/launcher=ray",
                                 "+hydra.launcher.ray.remote.num_cpus=1", "seed=0", *TINY, f"hydra.sweep.dir={sweep}"],
                                capture_output=True, text=True, timeout=600,
                                env={**env, "RAY_ADDRESS": f"127.0.0.1:{gcs}"})
        assert result.returncode == 0, (result.stdout + result.stderr)[-3000:]
        (run,) = [p for p in sweep.iterdir() if p.is_dir()]
        assert checkpoint_steps(run) == [100, 150]
    finally:
        os.killpg(head.pid, signal.SIGTERM)
        try:
            head.wait(timeout=30)
        except subprocess.TimeoutExpired:
            os.killpg(head.pid, signal.SIGKILL)
        shutil.rmtree(temp, ignore_errors=True)

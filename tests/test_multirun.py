"""Hydra's multirun through the real CLI: one directory per job named from its overrides, every job
validated before the first starts, and a rerun of the same command that skips finished runs and
resumes unfinished ones."""

import json
import shutil
import subprocess
import sys

import pytest

from dacan_jax.checkpointing import checkpoint_steps

TINY = ["train.total_steps=150", "checkpoint.every_steps=100", "train.learning_starts=64", "buffer.capacity=1500",
        "train.log_every_updates=10", "train.batch_size=16"]


def multirun(*args, timeout=600):
    return subprocess.run([sys.executable, "-m", "dacan_jax.train", "-m", *args], capture_output=True, text=True,
                          timeout=timeout)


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


def test_a_grid_on_a_local_ray_cluster(tmp_path):
    """``pip install -e ".[ray]"``: the jobs run at once, each in a fresh Ray worker process."""
    pytest.importorskip("hydra_plugins.hydra_ray_launcher")
    sweep = tmp_path / "multirun"
    result = multirun("hydra/launcher=ray", "+hydra.launcher.ray.remote.num_cpus=1", "seed=0,1", *TINY,
                      f"hydra.sweep.dir={sweep}", timeout=900)
    assert result.returncode == 0, result.stderr[-2000:]
    assert result.stdout.splitlines()[0] == f"multirun: 2 jobs, in parallel on Ray, under {sweep}/"
    runs = sorted(p for p in sweep.iterdir() if p.is_dir())
    assert len(runs) == 2 and all(checkpoint_steps(p) == [100, 150] for p in runs)

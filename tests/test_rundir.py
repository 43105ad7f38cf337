"""One run per run directory, through the real CLI in subprocesses: a new run is refused where one is, a
second trainer is refused while the first holds the directory (and a SIGKILLed one leaves nothing that
blocks a resume), a damaged newest checkpoint is skipped for the one before it, and a resume that would
change what the checkpoint holds names the key."""

import json
import subprocess
import sys
import time

import pytest

from dacan_jax.checkpointing import checkpoint_steps

TINY = ["checkpoint.every_steps=100", "train.learning_starts=64", "buffer.capacity=1500", "train.log_every_updates=10",
        "train.batch_size=16"]


def run_train(*args, timeout=300):
    return subprocess.run([sys.executable, "-m", "dacan_jax.train", *args], capture_output=True, text=True, timeout=timeout)


def one_line(stderr: str) -> str:
    lines = [line for line in stderr.splitlines() if line.strip()]
    assert len(lines) == 1, stderr[-2000:]
    return lines[0]


def files_of(run_dir):
    return {str(p.relative_to(run_dir)): p.read_bytes() for p in sorted(run_dir.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory):
    """A 100-step run that the tests below try to write into; none of them changes it."""
    run_dir = tmp_path_factory.mktemp("rundir") / "run"
    first = run_train("train.total_steps=100", *TINY, f"hydra.run.dir={run_dir}")
    assert first.returncode == 0, first.stderr[-2000:]
    return run_dir


def test_the_same_command_twice_is_refused_and_leaves_the_first_run_as_it_was(finished_run):
    run_dir = finished_run
    before = files_of(run_dir)
    again = run_train("train.total_steps=100", "seed=5", *TINY, f"hydra.run.dir={run_dir}")
    assert again.returncode == 2
    assert one_line(again.stderr) == (f"error: {run_dir} holds a run (its newest checkpoint is 100); resume it with: "
                                      f"python -m dacan_jax.train resume={run_dir}, or give another hydra.run.dir")
    assert files_of(run_dir) == before  # byte for byte: the config, metrics.csv, the checkpoints


def test_a_second_trainer_is_refused_while_the_first_runs_and_a_resume_works_after_a_sigkill(tmp_path):
    run_dir = tmp_path / "run"
    first = subprocess.Popen([sys.executable, "-m", "dacan_jax.train", "train.total_steps=100000", *TINY,
                              f"hydra.run.dir={run_dir}"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.time() + 240
        while not checkpoint_steps(run_dir) and time.time() < deadline and first.poll() is None:
            time.sleep(1)
        assert checkpoint_steps(run_dir), "the first trainer wrote no checkpoint"
        second = run_train(f"resume={run_dir}", timeout=120)
        assert second.returncode == 2
        assert one_line(second.stderr) == (f"error: {run_dir} is in use by process {first.pid} (it holds "
                                           f"{run_dir / '.lock'}); wait for it to finish or stop it first")
    finally:
        first.kill()  # SIGKILL: the kernel drops its lock with its descriptors
        first.wait(timeout=60)
    newest = checkpoint_steps(run_dir)[-1]
    resumed = run_train(f"resume={run_dir}", f"train.total_steps={newest + 100}")
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    assert f"resuming {run_dir} from checkpoint step {newest}" in resumed.stdout


def test_a_damaged_newest_checkpoint_is_skipped_for_the_one_before_it(tmp_path):
    run_dir = tmp_path / "run"
    assert run_train("train.total_steps=200", *TINY, f"hydra.run.dir={run_dir}").returncode == 0
    assert checkpoint_steps(run_dir) == [100, 200]
    damaged = max((p for p in (run_dir / "checkpoints" / "200" / "state").rglob("*") if p.is_file()),
                  key=lambda p: p.stat().st_size)
    damaged.write_bytes(damaged.read_bytes()[: damaged.stat().st_size // 2])  # an array file cut in half
    kept = damaged.read_bytes()

    evaluation = subprocess.run([sys.executable, "-m", "dacan_jax.evaluate", f"run={run_dir}", "episodes=1"],
                                capture_output=True, text=True, timeout=300)
    assert evaluation.returncode == 0, evaluation.stderr[-2000:]
    warning = f"warning: checkpoint 200 in {run_dir / 'checkpoints'} does not restore ("
    assert one_line(evaluation.stderr).startswith(warning)  # orbax's own reports of the failed reads stay out of it
    assert evaluation.stderr.rstrip().endswith("left on disk as it is; using checkpoint 100")
    assert "restoring checkpoint 200" in (run_dir / "checkpoints" / ".." / "checkpoint_errors.log").resolve().read_text()
    assert "at step 100, 1 greedy episodes" in evaluation.stdout
    assert damaged.read_bytes() == kept

    resumed = run_train(f"resume={run_dir}", "train.total_steps=300")
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    assert warning in resumed.stderr and f"resuming {run_dir} from checkpoint step 100" in resumed.stdout
    lines = (run_dir / "metrics.csv").read_text().splitlines()
    steps = [int(line.split(",")[1]) for line in lines[1:]]
    assert steps == sorted(steps) and steps[-1] <= 300  # the rows past step 100 were dropped, then logged again
    assert 300 in checkpoint_steps(run_dir)
    meta = json.loads((run_dir / "checkpoints" / "300" / "meta" / "metadata").read_text())
    assert meta["env_step"] == 300


def test_a_resume_that_would_change_what_the_checkpoint_holds_names_the_key(finished_run):
    run_dir = finished_run
    before = files_of(run_dir)
    for override, line in (("agent=ddqn", "agent.name is 'dacan' in the run and 'ddqn' was asked for"),
                           ("buffer.capacity=7", "buffer.capacity is 1500 in the run and 7 was asked for"),
                           ("env.frame_stack=2", "env.frame_stack is 4 in the run and 2 was asked for")):
        result = run_train(f"resume={run_dir}", override, timeout=120)
        assert result.returncode == 2
        assert one_line(result.stderr).startswith(f"error: resume: {line}; a resume keeps what the checkpoint was made "
                                                  "with and may change only train.*, checkpoint.*, wandb.* and logger")
    assert files_of(run_dir) == before  # refused before Hydra or the trainer wrote anything

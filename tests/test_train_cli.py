"""The trainer through its real command line, on the real engine, in a subprocess."""

import csv
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

TINY = ["train.learning_starts=64", "buffer.capacity=1500", "train.log_every_updates=10", "train.batch_size=16"]


def run_train(*args, timeout=240):
    return subprocess.run([sys.executable, "-m", "dacan_jax.train", *args], capture_output=True, text=True, timeout=timeout)


def read_rows(run_dir):
    with open(run_dir / "metrics.csv") as f:
        return list(csv.DictReader(f))


@pytest.mark.parametrize("experiment", ["defend_the_center", "deadly_corridor"])
def test_tiny_training_run_writes_metrics_checkpoint_and_plot(tmp_path, experiment):
    run_dir = tmp_path / "run"
    result = run_train(f"experiment={experiment}", "train.total_steps=300", "checkpoint.every_steps=200",
                       *TINY, f"hydra.run.dir={run_dir}")
    assert result.returncode == 0, result.stderr[-2000:]
    rows = read_rows(run_dir)
    assert list(rows[0].keys())[:7] == ["kind", "step", "wall_time", "episode", "return", "kills", "length"]
    episodes = [r for r in rows if r["kind"] == "episode"]
    train_rows = [r for r in rows if r["kind"] == "train"]
    assert episodes and all(int(r["length"]) > 0 for r in episodes)
    assert train_rows and all(float(r["steps_per_s"]) > 0 and r["critic_loss"] for r in train_rows)
    assert sorted(int(p.name) for p in (run_dir / "checkpoints").iterdir()) == [200, 300]
    assert (run_dir / "learning_curve.png").stat().st_size > 10_000
    assert (run_dir / ".hydra" / "config.yaml").exists()
    assert f"scenario: {experiment}" in (run_dir / ".hydra" / "config.yaml").read_text()
    assert "done: 300 steps" in result.stdout


def test_sigterm_then_resume_continues_the_step_counter(tmp_path):
    run_dir = tmp_path / "run"
    cmd = [sys.executable, "-m", "dacan_jax.train", "experiment=defend_the_center", "train.total_steps=100000",
           "checkpoint.every_steps=100000", *TINY, f"hydra.run.dir={run_dir}"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 180
    while time.time() < deadline:  # wait until it is learning
        if (run_dir / "metrics.csv").exists() and any(r["kind"] == "train" for r in read_rows(run_dir)):
            break
        time.sleep(0.5)
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err[-2000:]
    assert "stopped by SIGTERM" in out
    stopped_at = max(int(p.name) for p in (run_dir / "checkpoints").iterdir())
    assert 64 < stopped_at < 100000
    episodes_before = [r for r in read_rows(run_dir) if r["kind"] == "episode"]

    result = run_train(f"resume={run_dir}", f"train.total_steps={stopped_at + 150}")
    assert result.returncode == 0, result.stderr[-2000:]
    assert result.stdout.splitlines()[0] == f"resuming {run_dir} from checkpoint step {stopped_at}, writing on into it"
    assert f"done: {stopped_at + 150} steps" in result.stdout
    rows = read_rows(run_dir)
    train_steps = [int(r["step"]) for r in rows if r["kind"] == "train"]
    assert train_steps == sorted(train_steps) and train_steps[-1] > stopped_at  # continued, not restarted
    episodes = [r for r in rows if r["kind"] == "episode"]
    assert [int(r["episode"]) for r in episodes] == list(range(1, len(episodes) + 1))
    assert len(episodes) >= len(episodes_before)
    assert max(int(p.name) for p in (run_dir / "checkpoints").iterdir()) == stopped_at + 150


@pytest.mark.parametrize(
    "args, message",
    [
        (["experiment=defend_the_centre"], "unknown experiment 'defend_the_centre'; valid choices: deadly_corridor, defend_the_center"),
        (["agent=sac"], "unknown agent 'sac'; valid choices: dacan, dacan_paper"),
        (["train.total_steps=0"], "train.total_steps=0; it must be a positive integer"),
        (["train.learning_starts=500", "train.total_steps=100"], "train.learning_starts=500 is larger than train.total_steps=100"),
        (["train.batch_size=64", "buffer.capacity=32"], "train.batch_size=64 is larger than buffer.capacity=32"),
        (["resume=/nonexistent/run"], "resume='/nonexistent/run' has no checkpoint"),
        (["env.frame_skip=0"], "frame_skip=0; it must be a positive integer"),
    ],
)
def test_bad_input_is_one_line_and_non_zero(tmp_path, args, message):
    result = run_train(*args, f"hydra.run.dir={tmp_path / 'run'}", timeout=120)
    assert result.returncode == 2
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert lines == [f"error: {message}"] or (len(lines) == 1 and message in lines[0]), result.stderr[-1500:]


def test_corrupted_checkpoint_is_a_clear_error(tmp_path):
    run_dir = tmp_path / "run"
    assert run_train("train.total_steps=100", "checkpoint.every_steps=100", *TINY, f"hydra.run.dir={run_dir}").returncode == 0
    for path in (run_dir / "checkpoints" / "100" / "state").rglob("*"):
        if path.is_file():
            path.write_bytes(b"garbage")
    result = run_train(f"resume={run_dir}", "train.total_steps=200")
    assert result.returncode == 2
    assert "error: cannot restore the checkpoint" in result.stderr
    assert "Traceback" not in result.stderr

"""One run per run directory: a new run is refused where one already is, one trainer at a time holds a
directory (an OS file lock, released by the kernel however the process ends, SIGKILL included), and a
resume may change only what does not alter what a checkpoint holds.

Everything here runs before Hydra writes into the directory and before any engine starts.
"""

from __future__ import annotations

import csv
import fcntl
import os
import shlex
from pathlib import Path

from dacan_jax.errors import UsageError

LOCK_FILE = ".lock"
# What a resume may change: budgets, the update schedule, logging and checkpointing. Everything else
# (the agent and its networks, the environment and its frames, the buffer, the seed) is what the
# checkpoint was made with, and a resume that asks for another value is refused.
RESUMABLE_SECTIONS = ("train", "checkpoint", "wandb")
RESUMABLE_KEYS = ("logger", "resume")


def holds_a_run(run_dir: Path) -> bool:
    """Whether ``run_dir`` holds a run: a checkpoint, or a ``metrics.csv`` with at least one row."""
    checkpoints = run_dir / "checkpoints"
    if checkpoints.is_dir() and any(p.name.isdigit() for p in checkpoints.iterdir()):
        return True
    try:
        with open(run_dir / "metrics.csv", newline="") as f:
            rows = csv.reader(f)
            return next(rows, None) is not None and next(rows, None) is not None  # the header, then a row
    except OSError:
        return False


def refuse_a_new_run_in(run_dir: Path) -> None:
    """A new run (no ``resume=``) into a directory that holds one: one line naming it, its newest
    checkpoint and the command that resumes it."""
    from dacan_jax.checkpointing import checkpoint_steps

    if not holds_a_run(run_dir):
        return
    steps = checkpoint_steps(run_dir)
    newest = f"its newest checkpoint is {steps[-1]}" if steps else "it has no checkpoint"
    raise UsageError(f"{run_dir} holds a run ({newest}); resume it with: python -m dacan_jax.train "
                     f"{shlex.quote(f'resume={run_dir}')}, or give another hydra.run.dir")


_HELD: dict[Path, "RunLock"] = {}  # this process's locks: flock would refuse a second one of our own


def lock(run_dir: Path) -> "RunLock":
    """This process's lock on ``run_dir``, taken now unless it already holds it."""
    key = Path(run_dir).resolve()
    if key not in _HELD:
        _HELD[key] = RunLock(key)
    return _HELD[key]


class RunLock:
    """An exclusive ``flock`` on ``RUN_DIR/.lock`` for as long as this process lives (or until
    :meth:`release`); the file names the process that holds it."""

    def __init__(self, run_dir: Path):
        self.run_dir = Path(run_dir)
        self.run_dir.mkdir(parents=True, exist_ok=True)
        self.path = self.run_dir / LOCK_FILE
        self.fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(self.fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(self.fd, 200, 0).decode(errors="replace").strip() or "another process"
            os.close(self.fd)
            self.fd = None
            raise UsageError(f"{self.run_dir} is in use by process {holder} (it holds {self.path}); "
                             "wait for it to finish or stop it first") from None
        os.ftruncate(self.fd, 0)
        os.pwrite(self.fd, f"{os.getpid()}\n".encode(), 0)

    def release(self) -> None:
        if self.fd is not None:
            os.close(self.fd)  # closing the descriptor drops the lock
            self.fd = None
        _HELD.pop(self.run_dir.resolve(), None)


def flat(node, prefix: str = "") -> dict:
    if isinstance(node, dict):
        out = {}
        for key, value in node.items():
            out.update(flat(value, f"{prefix}{key}."))
        return out
    return {prefix[:-1]: node}


def refuse_conflicts(saved: dict, composed: dict) -> None:
    """Refuse a resume whose composed config differs from the run's ``saved`` one in a key that a
    resume may not change: one line naming the key, the run's value and the one asked for. A key the
    saved config lacks (a run made before the field existed) is not compared."""
    old, new = flat(saved), flat(composed)
    for key, value in old.items():
        if key.split(".")[0] in RESUMABLE_SECTIONS or key in RESUMABLE_KEYS or key not in new:
            continue
        if new[key] != value:
            raise UsageError(f"resume: {key} is {value!r} in the run and {new[key]!r} was asked for; a resume keeps "
                             f"what the checkpoint was made with and may change only "
                             f"{', '.join(section + '.*' for section in RESUMABLE_SECTIONS)} and logger "
                             f"(start a new run for another {key})")

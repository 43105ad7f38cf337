"""Checkpoints of a training run: the agent's state, the replay buffer and the host counters, with
orbax, in ``RUN_DIR/checkpoints/<step>/``.

Orbax writes each step into a temporary directory and renames it when complete, so a crash during a
write leaves the previous checkpoint restorable; a write that fails (a full disk, permissions) is a
warning and the next interval tries again (:meth:`Checkpointer.try_save`).
"""

from __future__ import annotations

import contextlib
import errno
import gc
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
import orbax.checkpoint as ocp

from dacan_jax.errors import UsageError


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


class RestoreFailure(Exception):
    """Why a checkpoint did not restore, as text: the error itself would keep orbax's failed reads alive."""


FAILED_READ = "_read_array_index_and_device_put"  # orbax's coroutine of one array read


def without_failed_reads(hook):
    """``hook`` (a ``sys.unraisablehook``) less the "Exception ignored" reports of orbax's failed array reads,
    which Python makes whenever their coroutines are collected, long after the restore that failed."""
    if getattr(hook, "drops_failed_reads", False):
        return hook

    def quiet(unraisable):
        if FAILED_READ not in repr(unraisable.object):
            hook(unraisable)

    quiet.drops_failed_reads = True
    return quiet


class Captured:
    data: bytes = b""


@contextlib.contextmanager
def stderr_kept_aside():
    """File descriptor 2 goes to a temporary file within, with logging off; yields a :class:`Captured`
    whose ``data`` holds what was written there, once the block is left, for the caller to print or log."""
    held = Captured()
    with tempfile.TemporaryFile() as captured, quiet_logging():
        sys.stderr.flush()
        saved_fd = os.dup(2)
        os.dup2(captured.fileno(), 2)
        try:
            yield held
        finally:
            sys.stderr.flush()
            os.dup2(saved_fd, 2)
            os.close(saved_fd)
            captured.seek(0)
            held.data = captured.read()


@jax.jit
def all_finite(tree) -> jax.Array:
    return jnp.all(jnp.stack([jnp.all(jnp.isfinite(x)) for x in jax.tree.leaves(tree)
                              if jnp.issubdtype(x.dtype, jnp.floating)] or [jnp.bool_(True)]))


def saved_seeding(checkpointer) -> int:
    """The seeding version of the run whose checkpoints these are, from the newest one whose counters read
    (every checkpoint of a run has the same; 1 for a run saved before versions existed)."""
    directory = Path(checkpointer.manager.directory)
    for step in sorted(checkpointer.manager.all_steps(), reverse=True):
        meta = checkpoint_meta(directory.parent, step)
        if meta:
            return int(meta.get("seeding", 1))
    return 1


def checkpoint_steps(run_dir: Path) -> list[int]:
    directory = run_dir / "checkpoints"
    if not directory.is_dir():
        return []
    return sorted(int(p.name) for p in directory.iterdir() if p.is_dir() and p.name.isdigit())


def checkpoint_meta(run_dir: Path, step: int) -> dict:
    """The host counters of checkpoint ``step`` (``env_step``, ``episodes``, ...), read as JSON without
    orbax or JAX; {} where they cannot be read."""
    import json

    try:
        return json.loads((Path(run_dir) / "checkpoints" / str(step) / "meta" / "metadata").read_text())
    except (OSError, ValueError):
        return {}


class Checkpointer:
    """orbax ``CheckpointManager`` over the training state, the replay buffer and host counters."""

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

    def restore_newest(self, state_template, buffer=None, on_failure=None):
        """:meth:`restore` of the newest checkpoint that restores, trying older ones in turn; a checkpoint that
        does not is left on disk as it is and passed to ``on_failure(step, error, next_step)``. Returns
        (state, meta, step); raises the newest checkpoint's error when none restores."""
        steps = sorted(self.manager.all_steps(), reverse=True)
        first_error = None
        for i, step in enumerate(steps):
            with stderr_kept_aside() as report:  # orbax's threads print a traceback per failed read
                try:
                    state, meta = self.restore(state_template, buffer, step)
                    error = None
                except Exception as exc:  # a damaged or incompatible checkpoint
                    error = RestoreFailure(f"{type(exc).__name__}: {exc}")
                    del exc  # its traceback holds the failed reads' coroutines
                    # Collected, they print "Exception ignored in ..."; the reader threads print their
                    # own tracebacks as they finish: let both happen in here.
                    time.sleep(0.5)
                    gc.collect()
            if error is None:
                sys.stderr.buffer.write(report.data)
                sys.stderr.flush()
                return state, meta, step
            with contextlib.suppress(OSError):
                (Path(self.manager.directory).parent / "checkpoint_errors.log").write_bytes(
                    report.data + f"restoring checkpoint {step}: {type(error).__name__}: {error}\n".encode())
            # What is left of the failed reads reports itself when collected, later: as unraisable
            # coroutines and as asyncio's "exception was never retrieved" (asyncio serves orbax alone here).
            sys.unraisablehook = without_failed_reads(sys.unraisablehook)
            logging.getLogger("asyncio").setLevel(logging.CRITICAL)
            first_error = first_error or error
            if on_failure is not None:
                on_failure(step, error, steps[i + 1] if i + 1 < len(steps) else None)
        raise first_error if first_error is not None else FileNotFoundError(f"no checkpoint in {self.manager.directory}")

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


def first_line(error: Exception) -> str:
    text = str(error).splitlines()[0] if str(error) else ""
    return text if isinstance(error, RestoreFailure) else f"{type(error).__name__}: {text}"


def restore_newest(checkpointer, template, buffer, run_dir: Path):
    """(state, meta, step) of the newest checkpoint in ``run_dir`` that restores; each newer one that does not
    is one warning line and stays on disk. None that restores is one :class:`UsageError` naming each."""
    failed = []
    try:
        restored = checkpointer.restore_newest(template, buffer, on_failure=lambda step, error, _: failed.append((step, error)))
    except Exception:
        reasons = "; ".join(f"{step}: {first_line(error)[:160]}" for step, error in failed)
        raise UsageError(f"cannot restore any checkpoint in {run_dir / 'checkpoints'} ({reasons})") from None
    for step, error in failed:
        print(f"warning: checkpoint {step} in {run_dir / 'checkpoints'} does not restore ({first_line(error)[:200]}); "
              f"left on disk as it is; using checkpoint {restored[2]}", file=sys.stderr, flush=True)
    return restored

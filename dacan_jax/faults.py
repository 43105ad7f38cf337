"""How a run stops or breaks, and what survives it.

- :class:`StopSignals`: SIGINT and SIGTERM become a request the trainer honours at the next step
  (it saves a checkpoint, ends its engines and exits 130 or 143), or, while nothing can be lost
  yet (start-up, evaluation), an immediate :class:`Stopped`.
- :class:`GridStop`: the same request carried to a grid's Ray workers through a file in the sweep
  directory (they run in other process groups, on other machines too): each running job saves a
  checkpoint and stops, and no further job starts.
- :func:`shielded`: a ViZDoom engine is started with SIGINT and SIGTERM blocked, so that Ctrl-C in a
  terminal, which reaches the whole foreground process group, stops the trainer and not its
  engines: the trainer ends them itself once its checkpoint is written.
- :class:`EngineWatchdog`: a small process that kills the engines when the trainer's pipe to it
  closes, which is also what happens when the trainer is SIGKILLed.
- :class:`NonFiniteWatch`: counts the updates that the agents' ``update_step`` refused to apply
  because a loss or gradient was not finite, without a device fetch per update.
"""

from __future__ import annotations

import contextlib
import gc
import os
import signal
import subprocess
import sys
import threading
import time
import weakref
from pathlib import Path
from typing import Iterator

import numpy as np

TERMINAL_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class EngineFailure(RuntimeError):
    """An engine kept failing: restarted ``envs.vizdoom_env.MAX_CONSECUTIVE_RESTARTS`` times without a
    finished episode between them."""


class Stopped(BaseException):
    """A stop signal arrived while there was nothing to save (start-up, evaluation).

    A :class:`BaseException`, as :class:`KeyboardInterrupt` is: the signal can land inside any code,
    and libraries' ``except Exception`` would otherwise catch it and raise something else (OmegaConf
    raises a new exception of the same type with its key appended to the message; our own checks
    would report a stop during a restore as a corrupted checkpoint)."""

    def __init__(self, signal_name: str):
        super().__init__(signal_name)
        self.signal_name = signal_name


def exit_code(signal_name: str) -> int:
    """The shell's convention: 128 + the signal's number (130 for SIGINT, 143 for SIGTERM)."""
    return 128 + int(getattr(signal, signal_name))


class StopSignals:
    """SIGINT and SIGTERM handlers for the main thread, installed on construction.

    ``immediate=True``: a signal raises :class:`Stopped` where the main thread is (nothing to save).
    ``immediate=False``: it only records the request (:attr:`requested`) for the loop to honour.
    """

    def __init__(self, immediate: bool = True):
        self.requested: str | None = None
        self.immediate = immediate
        self.pid = os.getpid()  # a copy unpickled in another process (a Ray worker) has no handlers there
        self._again = False  # a stop that landed where Python ignores exceptions is to be delivered again
        self._previous = {s: signal.signal(s, self._handle) for s in TERMINAL_SIGNALS}

    def _handle(self, signum, frame) -> None:
        name = signal.Signals(signum).name
        if self.requested is None:
            self.requested = name
        if self.immediate:
            if _unraisable_context(frame):
                # Python would print this exception and go on ("Exception ignored in ..."): the signal comes
                # again in 10 ms, from another thread, until its handler runs outside such code.
                if not self._again:
                    self._again = True
                    threading.Timer(0.01, self._deliver_again, (signum,)).start()
                return
            self._again = False
            raise Stopped(self.requested)

    def _deliver_again(self, signum) -> None:
        if self._again:  # not raised meanwhile (by the user's next Ctrl-C)
            self._again = False
            os.kill(self.pid, signum)

    @contextlib.contextmanager
    def deferred(self) -> Iterator[None]:
        """Within: signals are recorded, not raised (training, writing a checkpoint); the caller reads
        :attr:`requested`. Leaving restores the mode without raising for a request that arrived."""
        previous, self.immediate = self.immediate, False
        try:
            yield
        finally:
            self.immediate = previous

    def check(self) -> None:
        """Raise :class:`Stopped` if a stop was requested."""
        if self.requested is not None:
            raise Stopped(self.requested)

    def restore(self) -> None:
        for s, handler in self._previous.items():
            signal.signal(s, handler)


def _unraisable_context(frame) -> bool:
    """Whether ``frame`` or a caller of it is a garbage-collector callback (JAX registers one), a ``__del__`` or
    a ``weakref.finalize`` callback, where Python reports an exception as unraisable and goes on (CI once saw a
    stop at start-up land in JAX's ``_xla_gc_callback``)."""
    swallowing = {getattr(callback, "__code__", None) for callback in gc.callbacks} | {weakref.finalize.__call__.__code__}
    while frame is not None:
        if frame.f_code in swallowing or frame.f_code.co_name == "__del__":
            return True
        frame = frame.f_back
    return False


class GridStop:
    """A stop request for a multirun on Ray, as a file in its sweep directory.

    The driver's stop signal cannot reach the jobs itself: Ray's workers are in process groups of
    their own (or on other machines), and when the driver exits Ray ends them at once, with no
    checkpoint. So the driver writes ``<sweep dir>/stop_requested`` (:meth:`request`); each job's worker
    polls for it (:meth:`in_worker`) and sends the named signal to its own process, whose trainer
    then stops as after a Ctrl-C of its own run: a checkpoint, its engines ended, exit 130 or 143. A
    job that has not started yet sees the file and does not start (:meth:`requested`). Rerunning the
    grid removes the file (:meth:`clear`) and resumes every job."""

    NAME = "stop_requested"

    def __init__(self, sweep_dir, poll_s: float = 0.5):
        self.path = Path(sweep_dir) / self.NAME
        self.poll_s = poll_s

    def clear(self) -> None:
        self.path.unlink(missing_ok=True)

    def request(self, signal_name: str) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.path.write_text(signal_name + "\n")

    def requested(self) -> str | None:
        """The signal's name once :meth:`request` was called (by any process), else None."""
        try:
            name = self.path.read_text().strip()
        except OSError:
            return None
        return name if name in {s.name for s in TERMINAL_SIGNALS} else "SIGTERM"

    @contextlib.contextmanager
    def in_worker(self) -> Iterator["StopSignals"]:
        """Within (a job in a Ray worker): this process's own :class:`StopSignals` (immediate until the
        trainer defers them), SIGINT unblocked (Ray blocks it in its workers' main thread), and a
        request sent to this process as the signal it names, once."""
        signals = StopSignals(immediate=True)
        mask = signal.pthread_sigmask(signal.SIG_UNBLOCK, TERMINAL_SIGNALS)
        try:
            with _watching(self.requested, lambda name: os.kill(os.getpid(), getattr(signal, name)), self.poll_s):
                yield signals
        finally:
            signals.restore()
            signal.pthread_sigmask(signal.SIG_SETMASK, mask)

    def requested_on(self, signals: "StopSignals") -> contextlib.AbstractContextManager:
        """Within (the driver, its signals deferred): a signal it receives is written as the request."""
        return _watching(lambda: signals.requested, self.request, self.poll_s)


@contextlib.contextmanager
def _watching(poll, act, every_s: float) -> Iterator[None]:
    """Within: a thread calls ``poll()`` every ``every_s`` and ``act`` once on the first value that is not None."""
    done = threading.Event()

    def watch() -> None:
        while not done.wait(every_s):
            value = poll()
            if value is not None:
                act(value)
                return

    thread = threading.Thread(target=watch, name="grid-stop", daemon=True)
    thread.start()
    try:
        yield
    finally:
        done.set()
        thread.join()


@contextlib.contextmanager
def shielded() -> Iterator[None]:
    """Block SIGINT and SIGTERM in the calling thread while starting a child process. The child
    inherits the blocked mask across ``exec``, so a terminal's Ctrl-C or a ``kill`` of the process
    group never reaches it; the parent's own signals arrive when the block is lifted."""
    previous = signal.pthread_sigmask(signal.SIG_BLOCK, TERMINAL_SIGNALS)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)


def child_pids(name_contains: str) -> set[int]:
    """PIDs of this process's children whose command line contains ``name_contains`` (Linux /proc;
    an empty set elsewhere)."""
    me, found = os.getpid(), set()
    try:
        entries = os.listdir("/proc")
    except OSError:
        return found
    for entry in entries:
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat", "rb") as f:
                parent = int(f.read().rsplit(b")", 1)[1].split()[1])
            if parent != me:
                continue
            with open(f"/proc/{entry}/cmdline", "rb") as f:
                if name_contains.encode() in f.read():
                    found.add(int(entry))
        except (OSError, IndexError, ValueError):
            continue
    return found


def _is_engine(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            return b"vizdoom" in f.read()
    except OSError:
        return False


class EngineWatchdog:
    """A process, in a session of its own, that SIGKILLs the registered engine processes once its
    stdin closes: when the trainer exits for any reason, SIGKILL included. Engines ended normally
    are gone by then, and a PID is killed only while its command line still names vizdoom."""

    _running: "EngineWatchdog | None" = None

    def __init__(self):
        self.process = subprocess.Popen([sys.executable, "-m", "dacan_jax.faults"], stdin=subprocess.PIPE,
                                        start_new_session=True, close_fds=True)

    @classmethod
    def start(cls) -> "EngineWatchdog":
        if cls._running is None or cls._running.process.poll() is not None:
            cls._running = cls()
        return cls._running

    @classmethod
    def register(cls, pids) -> None:
        """Tell the running watchdog (if one was started in this process) about engine PIDs."""
        watchdog = cls._running
        if watchdog is None or watchdog.process.poll() is not None:
            return
        try:
            watchdog.process.stdin.write("".join(f"{pid}\n" for pid in pids).encode())
            watchdog.process.stdin.flush()
        except OSError:
            pass

    @classmethod
    def stop(cls) -> None:
        watchdog, cls._running = cls._running, None
        if watchdog is not None:
            with contextlib.suppress(OSError):
                watchdog.process.stdin.close()
            with contextlib.suppress(subprocess.TimeoutExpired):
                watchdog.process.wait(timeout=10)


def _watch() -> None:
    """The watchdog's own loop: read PIDs until EOF, then kill those that are still engines."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    pids = set()
    for line in sys.stdin.buffer:
        with contextlib.suppress(ValueError):
            pids.add(int(line))
    time.sleep(0.5)  # an engine that is quitting normally gets a moment to do so
    for pid in pids:
        if _is_engine(pid):
            with contextlib.suppress(OSError):
                os.kill(pid, signal.SIGKILL)


class NonFiniteUpdates(Exception):
    """``max_consecutive`` updates in a row were not applied because they were not finite."""


class NonFiniteWatch:
    """Collects each update's ``update_ok`` flag (a device scalar) and checks them together every
    ``max_consecutive`` updates, one device fetch for all of them."""

    def __init__(self, max_consecutive: int):
        self.max_consecutive = max_consecutive
        self.pending: list = []  # (update number, metrics) not yet checked
        self.run = 0  # consecutive non-finite updates up to the last check
        self.skipped = 0  # in all, this process
        self.last_bad: dict | None = None

    def push(self, update: int, metrics: dict) -> None:
        if "update_ok" not in metrics:
            return
        self.pending.append((update, metrics))
        if len(self.pending) >= self.max_consecutive:
            self.check()

    def check(self) -> None:
        if not self.pending:
            return
        import jax.numpy as jnp

        flags = np.asarray(jnp.stack([m["update_ok"] for _, m in self.pending]))
        for ok, (update, metrics) in zip(flags, self.pending):
            if ok:
                self.run = 0
                continue
            self.run += 1
            self.skipped += 1
            self.last_bad = metrics
            if self.run >= self.max_consecutive:
                self.pending = []
                raise NonFiniteUpdates(f"{self.run} consecutive updates (the last update {update}) had a non-finite "
                                       f"{self.culprits(metrics)} and were not applied")
        self.pending = []

    @staticmethod
    def culprits(metrics: dict) -> str:
        bad = [k for k, v in metrics.items() if k != "update_ok" and np.ndim(v) == 0 and not np.isfinite(float(v))]
        losses = [k for k in bad if k.endswith("loss")]
        return ", ".join(losses or bad) if bad else "gradient"


if __name__ == "__main__":
    _watch()

"""One persistent XLA compilation cache for the whole test session, shared with the CLI subprocesses
(they inherit the environment): the suite compiles the same tiny agents in many processes, and a cache
hit halves a tiny training run's wall time on 2 cores. Set before any test module imports jax.

This process also asks for the second CPU device that ``train.overlap`` acts on, as the trainer does
(``dacan_jax.loop.request_acting_device``): JAX grants it only before its backends start. Everything
else runs on the first device, as it does in a training run."""

import atexit
import os
import shutil
import tempfile

if "JAX_COMPILATION_CACHE_DIR" not in os.environ:
    _cache = tempfile.mkdtemp(prefix="dacan_jax_test_xla_cache_")
    atexit.register(shutil.rmtree, _cache, ignore_errors=True)
    os.environ["JAX_COMPILATION_CACHE_DIR"] = _cache
    os.environ["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"] = "0"
    os.environ["JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES"] = "0"

from dacan_jax.loop import request_acting_device  # noqa: E402  (imports jax, starts no backend)

request_acting_device()

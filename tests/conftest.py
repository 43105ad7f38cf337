"""One persistent XLA compilation cache for the whole test session, shared by its pytest-xdist workers and
the CLI subprocesses (all inherit the environment of the process that made it): the suite compiles the same
tiny agents in many processes, and a cache hit halves a tiny training run's wall time on 2 cores. Set before
any test module imports jax.

This process also asks for the second CPU device that ``train.overlap`` acts on, as the trainer does
(``dacan_jax.loop.request_acting_device``): JAX grants it only before its backends start. Everything
else runs on the first device, as it does in a training run."""

import atexit
import os
import shutil
import tempfile

import pytest

if "JAX_COMPILATION_CACHE_DIR" not in os.environ:
    _cache = tempfile.mkdtemp(prefix="dacan_jax_test_xla_cache_")
    atexit.register(shutil.rmtree, _cache, ignore_errors=True)
    os.environ["JAX_COMPILATION_CACHE_DIR"] = _cache
    os.environ["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"] = "0"
    os.environ["JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES"] = "0"

from dacan_jax.loop import request_acting_device  # noqa: E402  (imports jax, starts no backend)

request_acting_device()


def pytest_collection_modifyitems(config, items):
    """Under pytest-xdist (pyproject's addopts: ``-n auto --dist loadgroup``) each group below runs on one
    worker: the tests that share a module-scoped training run build it once (one group per parameter of a
    parametrized fixture), and the Ray grids (a test named ``*_ray_*``), which find a cluster through
    /tmp/ray, never run beside each other. Other tests go to any free worker."""
    for item in items:
        fixtures = getattr(item, "fixturenames", ())
        group = "ray" if item.path.name == "test_multirun.py" and "_ray_" in item.name else next(
            (name for name in ("tiny_run", "finished_run") if name in fixtures), None)
        if group is not None:
            param = getattr(item, "callspec", None) and item.callspec.params.get(group)
            item.add_marker(pytest.mark.xdist_group(f"{group}-{param}" if param else group))

"""The package's layering: the contracts sit below the parts, and the agents load no engine."""

import json
import subprocess
import sys


def loaded_after(statement: str) -> set[str]:
    code = f"import json, sys; {statement}; print(json.dumps(sorted(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    return set(json.loads(out.splitlines()[-1]))


def test_importing_the_agents_loads_no_engine_and_no_buffer():
    modules = loaded_after("import dacan_jax.agents")
    assert "dacan_jax.agents.dacan" in modules  # the import did happen
    for absent in ("vizdoom", "cv2", "dacan_jax.envs", "dacan_jax.replay", "dacan_jax.train"):
        assert absent not in modules, absent


def test_evaluate_does_not_import_the_trainer():
    modules = loaded_after("import dacan_jax.evaluate")
    assert "dacan_jax.train" not in modules


def imported_modules(path) -> set[str]:
    """The ``dacan_jax`` modules a source file imports anywhere in it, function bodies included."""
    import ast

    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:
            found |= {node.module} | {f"{node.module}.{alias.name}" for alias in node.names}
    return {name for name in found if name.startswith("dacan_jax")}


def test_the_import_graph_goes_one_way():
    from pathlib import Path

    package = Path(__file__).parent.parent / "dacan_jax"
    below_agents = ("dacan_jax.agents", "dacan_jax.types", "dacan_jax.networks", "dacan_jax.noise")
    for path in (package / "agents").glob("*.py"):
        outside = {m for m in imported_modules(path) if not m.startswith(below_agents)}
        assert not outside, f"{path.name} imports {sorted(outside)}"
    for name in ("types.py", "networks.py", "noise.py", "replay.py"):
        imported = imported_modules(package / name)
        assert imported <= {"dacan_jax.types", "dacan_jax.types.Batch"}, f"{name} imports {sorted(imported)}"
    assert not any(m.startswith("dacan_jax.train") for m in imported_modules(package / "evaluate.py"))
    assert not any(m.startswith(("dacan_jax.train", "dacan_jax.envs")) for m in imported_modules(package / "loop.py"))

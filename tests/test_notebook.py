"""The quickstart notebook runs to the end (with a tiny budget), so it cannot rot."""

from pathlib import Path

import nbformat
from nbclient import NotebookClient

NOTEBOOK = Path(__file__).parent.parent / "notebooks" / "quickstart.ipynb"


def test_quickstart_notebook_runs_to_the_end(monkeypatch, tmp_path):
    monkeypatch.setenv("QUICKSTART_STEPS", "200")
    notebook = nbformat.read(NOTEBOOK, as_version=4)
    NotebookClient(notebook, timeout=600, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}).execute()
    outputs = "".join(o.get("text", "") for cell in notebook.cells if cell.cell_type == "code" for o in cell.outputs)
    assert "200 steps" in outputs and "greedy return: mean" in outputs
    code = "".join(cell.source for cell in notebook.cells if cell.cell_type == "code")
    assert "collect_and_learn(" in code and "update_step(" not in code  # the project's one host loop, not its own
    assert "et al" not in "".join(cell.source for cell in notebook.cells)  # the thesis names no authors
    assert not [o for cell in notebook.cells if cell.cell_type == "code" for o in cell.outputs if o.output_type == "error"]

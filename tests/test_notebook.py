"""The coursework notebook runs top to bottom (executed with nbclient)."""

import shutil
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

DEMOS = Path(__file__).resolve().parents[1] / "demos"


@pytest.mark.slow  # a Jupyter kernel and every cell of the notebook
def test_coursework_notebook_runs(tmp_path):
    shutil.copy(DEMOS / "paper_advanced_do.toml", tmp_path)
    nb = nbformat.read(DEMOS / "coursework.ipynb", as_version=4)
    NotebookClient(nb, timeout=300, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}).execute()
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])]
    assert not [o for o in outputs if o.get("output_type") == "error"]
    text = "".join(o.get("text", "") for o in outputs if o.get("output_type") == "stream")
    assert "collision-free: True" in text
    assert "skew-symmetric: True" in text
    images = [o for o in outputs if "image/png" in o.get("data", {})]
    assert len(images) >= 3
    assert (tmp_path / "runs" / "lab" / "fast" / "figures" / "observer_errors.png").is_file()
    assert not (tmp_path / "lab_runs").exists()

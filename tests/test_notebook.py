"""The coursework notebook runs top to bottom (executed with nbclient) and leaves the checkout as it was."""

import shutil
import subprocess
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

REPO = Path(__file__).resolve().parents[1]
DEMOS = REPO / "demos"


def checkout_state() -> str | None:
    """``git status`` of the checkout, untracked files included (None outside a git checkout)."""
    try:
        out = subprocess.run(["git", "-C", str(REPO), "status", "--porcelain", "--untracked-files=all"],
                             capture_output=True, text=True, timeout=30)
    except (OSError, subprocess.TimeoutExpired):
        return None
    return out.stdout if out.returncode == 0 else None


def _images(cell) -> int:
    return sum("image/png" in o.get("data", {}) for o in cell.get("outputs", []))


@pytest.mark.slow  # a Jupyter kernel and every cell of the notebook
def test_coursework_notebook_runs(tmp_path):
    before = checkout_state()
    shutil.copy(DEMOS / "paper_advanced_do.toml", tmp_path)
    nb = nbformat.read(DEMOS / "coursework.ipynb", as_version=4)
    # executed in memory, working directory tmp_path: nothing (no *.nbconvert.ipynb, no runs/) lands in demos/
    NotebookClient(nb, timeout=300, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}).execute()
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])]
    assert not [o for o in outputs if o.get("output_type") == "error"]
    text = "".join(o.get("text", "") for o in outputs if o.get("output_type") == "stream")
    assert "collision-free: True" in text
    assert "skew-symmetric: True" in text
    assert (tmp_path / "runs" / "lab" / "fast" / "figures" / "observer_errors.png").is_file()
    assert not (tmp_path / "lab_runs").exists()
    # "Your turn": every question has one code cell that draws one figure, then an answer cell to fill
    questions = [k for k, c in enumerate(nb.cells) if c.cell_type == "markdown" and c.source.startswith("### Question")]
    assert len(questions) == 3
    for k in questions:
        code, answer = nb.cells[k + 1], nb.cells[k + 2]
        assert code.cell_type == "code" and _images(code) == 1, nb.cells[k].source[:40]
        assert answer.cell_type == "markdown" and answer.source.startswith("*Your answer")
    # the two observer-error runs are drawn on one axis, and the bound is called asymptotic where it is drawn
    compare = next(c for c in nb.cells if c.cell_type == "code" and "observer.L=[21.0, 21.0]" in c.source)
    assert _images(compare) == 1 and "asymptotic" in compare.source
    assert any("holds" in c.source and "transient" in c.source for c in nb.cells if c.cell_type == "markdown")
    if before is not None:
        assert checkout_state() == before  # no MUJOCO_LOG.TXT, no *.nbconvert.ipynb, no runs in the source tree
    assert not list(DEMOS.glob("*.nbconvert.ipynb"))

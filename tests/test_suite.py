"""The test suite itself: it runs from any environment, has no wall-clock limits, and its
``slow`` marker covers the browser, notebook and Dask tests, so that ``pytest -m "not slow"``
is a quick subset (README, Development)."""

from __future__ import annotations

import ast
import re
from pathlib import Path

from helpers import FLEET_CMD, REPO

TESTS = REPO / "tests"
SOURCES = {p.name: p.read_text() for p in sorted(TESTS.glob("*.py")) if p.name != Path(__file__).name}

STARTS_A_CLUSTER = ("_cluster(", "local_cluster(", "dask_client(", '"--workers"', "NotebookClient(")


def test_no_test_depends_on_where_the_virtual_environment_lives():
    # a path built to a venv's interpreter or script (a README line that says to activate one is fine)
    assert not {n for n, s in SOURCES.items() if re.search(r"[\"']\.venv[\"']|\.venv/bin/(fleet|python)", s)}
    assert Path(FLEET_CMD[0]).is_file()  # this interpreter's console script, or the interpreter


def test_no_test_compares_a_wall_clock_against_a_constant():
    clock = r"(perf_counter|monotonic|time\.time|thread_time|process_time)\(\)"
    bad = [
        f"{name}:{k}: {line.strip()}"
        for name, text in SOURCES.items()
        for k, line in enumerate(text.splitlines(), 1)
        if re.search(rf"assert\b.*{clock}", line)
    ]
    assert bad == []


def _tests(name: str) -> list[dict]:
    """Every test function of tests/<name>: whether it is marked slow, its fixtures, its source."""
    text = SOURCES[name]
    tree = ast.parse(text)
    module_slow = any(
        isinstance(node, ast.Assign)
        and any(isinstance(t, ast.Name) and t.id == "pytestmark" for t in node.targets)
        and "mark.slow" in ast.unparse(node.value)
        for node in tree.body
    )
    return [
        {
            "id": f"{name}::{fn.name}",
            "slow": module_slow or any(ast.unparse(d).endswith("mark.slow") for d in fn.decorator_list),
            "fixtures": [a.arg for a in fn.args.args],
            "src": ast.get_source_segment(text, fn) or "",
        }
        for fn in tree.body
        if isinstance(fn, ast.FunctionDef) and fn.name.startswith("test_")
    ]


def test_browser_notebook_and_dask_tests_are_marked_slow():
    rows = [r for f in ("test_replay_browser.py", "test_notebook.py", "test_sweep.py", "test_sweep_faults.py")
            for r in _tests(f)]  # fmt: skip
    heavy = [
        r
        for r in rows
        if r["id"].startswith(("test_replay_browser.py", "test_notebook.py"))
        or {"client", "procs"} & set(r["fixtures"])
        or any(s in r["src"] for s in STARTS_A_CLUSTER)
    ]
    assert len(heavy) >= 10
    assert [r["id"] for r in heavy if not r["slow"]] == []
    assert any(not r["slow"] for r in rows)  # the quick subset still checks the sweep tables

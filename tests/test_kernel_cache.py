"""fleet/kernel_cache.py: Numba's cache is one directory per version of the kernels' sources, so no
compiled kernel outlives a change to a file it inlines (a stale cache once gave a SIGSEGV here)."""

from __future__ import annotations

import os
import subprocess
import sys

from fleet import kernel_cache


def _package(tmp_path):
    pkg = tmp_path / "pkg"
    (pkg / "sub").mkdir(parents=True)
    (pkg / "kernels.py").write_text("import numba\n\n@numba.njit(cache=True)\ndef f(x):\n    return x + 1\n")
    (pkg / "sub" / "other.py").write_text("from numba import types\nT = types.float64\n")
    (pkg / "plain.py").write_text("X = 1\n")
    return pkg


def test_the_digest_follows_every_file_that_mentions_numba_and_no_other(tmp_path):
    pkg = _package(tmp_path)
    d0 = kernel_cache.source_digest(pkg)
    assert len(d0) == 16 and d0 == kernel_cache.source_digest(pkg)
    (pkg / "plain.py").write_text("X = 2\n")  # no numba: the compiled code cannot depend on it
    assert kernel_cache.source_digest(pkg) == d0
    (pkg / "sub" / "other.py").write_text("from numba import types\nT = types.float32\n")  # a callee's file
    d1 = kernel_cache.source_digest(pkg)
    assert d1 != d0
    (pkg / "sub" / "other.py").rename(pkg / "moved.py")  # the same bytes elsewhere: another module
    assert kernel_cache.source_digest(pkg) not in (d0, d1)


def test_the_cache_lives_in_the_package_and_old_versions_are_removed(tmp_path, monkeypatch):
    pkg = _package(tmp_path)
    old = pkg / "__pycache__" / "numba-0000000000000000"
    (old / "x").mkdir(parents=True)
    other = pkg / "__pycache__" / "keep-me"
    other.mkdir()
    where = kernel_cache.cache_dir(pkg)
    assert where == pkg / "__pycache__" / f"numba-{kernel_cache.source_digest(pkg)}"
    assert not old.exists() and other.exists()
    # a package that cannot be written: the user's cache directory, nothing removed there
    monkeypatch.setattr(kernel_cache, "_writable", lambda d: False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert kernel_cache.cache_dir(pkg, "abc") == tmp_path / "xdg" / "fleet" / "numba-abc"


def test_a_users_numba_cache_dir_stands_and_fleet_sets_its_own_otherwise(tmp_path):
    code = "import os, fleet; print(os.environ['NUMBA_CACHE_DIR'])"
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    mine = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                          env={**env, "NUMBA_CACHE_DIR": str(tmp_path / "mine")}).stdout.strip()
    assert mine == str(tmp_path / "mine")
    own = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, env=env)
    assert own.stdout.strip().endswith(f"numba-{kernel_cache.source_digest()}")
    # numba imported before fleet: its config follows too
    code2 = "import numba, fleet, os; print(numba.config.CACHE_DIR == os.environ['NUMBA_CACHE_DIR'])"
    out = subprocess.run([sys.executable, "-c", code2], capture_output=True, text=True, check=True, env=env)
    assert out.stdout.strip() == "True"

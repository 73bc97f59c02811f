"""Headless Chromium for the replay test: find or install it, take screenshots, read PNGs.

Chromium renders WebGL (Meshcat) headless only through ANGLE's SwiftShader
backend (``--use-angle=swiftshader``; ``--use-gl=swiftshader`` gives a blank
page). ``--virtual-time-budget`` lets the page run that many milliseconds of
virtual time (animations included) before the screenshot is taken, however
long the software rendering takes in wall time.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
INSTALLER = REPO / ".ci" / "install_chromium.sh"
CHROMIUM = Path("/usr/bin/chromium")
FLAGS = (
    "--headless",
    "--no-sandbox",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
    "--hide-scrollbars",
)


def chromium_or_skip() -> Path:
    """Path to Chromium; installs it with .ci/install_chromium.sh when root, else skips."""
    if CHROMIUM.exists():
        return CHROMIUM
    if os.geteuid() != 0:
        pytest.skip(
            "headless Chromium is missing (/usr/bin/chromium); run .ci/install_chromium.sh as root"
        )
    done = subprocess.run(["bash", str(INSTALLER)], capture_output=True, text=True, timeout=900)
    if done.returncode != 0 or not CHROMIUM.exists():
        pytest.skip(f"could not install Chromium: {done.stderr.strip()[-300:]}")
    return CHROMIUM


def screenshots(html: Path, shots: list[tuple[Path, int]], size=(640, 480), timeout=180.0):
    """Screenshot ``html`` once per (png, virtual-time budget [ms]), all browsers in parallel.

    Each browser gets its own fresh profile directory, removed afterwards.
    """
    exe = chromium_or_skip()
    procs = []
    with tempfile.TemporaryDirectory() as tmp:
        for k, (png, budget) in enumerate(shots):
            profile = Path(tmp) / f"profile{k}"
            cmd = [
                exe,
                *FLAGS,
                f"--user-data-dir={profile}",
                f"--screenshot={png}",
                f"--window-size={size[0]},{size[1]}",
                f"--virtual-time-budget={int(budget)}",
                html.resolve().as_uri(),
            ]
            procs.append(subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE))
        errors = []
        for p, (png, _) in zip(procs, shots, strict=True):
            try:
                _, err = p.communicate(timeout=timeout)
            except subprocess.TimeoutExpired:
                p.kill()
                _, err = p.communicate()
            if p.returncode != 0 or not png.exists():
                errors.append(
                    f"{png.name}: exit {p.returncode}: {err.decode(errors='replace')[-400:]}"
                )
        if errors:
            raise AssertionError("chromium failed: " + "; ".join(errors))


def read_png(path: Path) -> np.ndarray:
    """RGB pixels of a PNG as integers 0-255, shape (H, W, 3)."""
    from PIL import Image

    with Image.open(path) as im:
        return np.asarray(im.convert("RGB"), dtype=np.int16)


def foreground(img: np.ndarray, tol: int = 40) -> np.ndarray:
    """Pixels unlike their row's median colour (Meshcat's background is a vertical
    gradient, constant along rows), shape (H, W) bool."""
    med = np.median(img, axis=1, keepdims=True)
    return np.abs(img - med).max(axis=2) > tol


def colour_count(img: np.ndarray, mask: np.ndarray) -> int:
    """Distinct colours among the masked pixels, quantised to 4 bits per channel."""
    q = (img[mask] // 16).astype(np.int32)
    return len(np.unique(q[:, 0] * 256 + q[:, 1] * 16 + q[:, 2]))


def orange_mask(img: np.ndarray) -> np.ndarray:
    """Orange-ish pixels (the second agent's colour), shape (H, W) bool."""
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    return (r - b > 70) & (r > g + 15)


def green_mask(img: np.ndarray) -> np.ndarray:
    """Green-ish pixels (the third agent's colour), shape (H, W) bool."""
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    return (g - r > 25) & (g - b > 25)


def keep(paths, env: str = "FLEET_SCREENSHOT_DIR", names=None) -> None:
    """Copy screenshots to the directory named by ``$env`` (if set), for the docs."""
    target = os.environ.get(env)
    if not target:
        return
    Path(target).mkdir(parents=True, exist_ok=True)
    for k, p in enumerate(paths):
        shutil.copy(p, Path(target) / (names[k] if names else Path(p).name))

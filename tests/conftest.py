"""Shared fixtures. The suite runs headless: pytest-xvfb starts an Xvfb server for the session
(VTK views need a real X server with OpenGL), so no display is needed by hand."""
from __future__ import annotations

import os
import shutil
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
def _shared_dir() -> Path:
    """The project's shared folder (papers, real photos): beside the checkout, or named by
    WELDSCOPE_SHARED_DIR, or the workplace's /work/shared (a clean clone may sit elsewhere)."""
    for cand in (os.environ.get("WELDSCOPE_SHARED_DIR"), REPO.parent / "shared", "/work/shared"):
        if cand and (Path(cand) / "data" / "real").is_dir():
            return Path(cand)
    return REPO.parent / "shared"


SHARED = _shared_dir()
REAL_DATA = SHARED / "data" / "real"

os.environ.setdefault("PYVISTA_OFF_SCREEN", "false")


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)


@pytest.fixture
def pty_pair(tmp_path):
    """A real serial pty pair made by socat: returns (path_a, path_b). Both ends are pyserial-openable."""
    if shutil.which("socat") is None:
        pytest.fail("socat is not installed (make test installs it as root; else apt-get install socat)")
    a, b = tmp_path / "ttyA", tmp_path / "ttyB"
    proc = subprocess.Popen(
        ["socat", "-d", "-d", f"pty,raw,echo=0,link={a}", f"pty,raw,echo=0,link={b}"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )
    deadline = time.time() + 5
    while not (a.exists() and b.exists()):
        if time.time() > deadline:
            proc.kill()
            pytest.fail("socat did not create the pty pair")
        time.sleep(0.02)
    yield str(a), str(b), proc
    proc.terminate()
    try:
        proc.wait(timeout=3)
    except subprocess.TimeoutExpired:
        proc.kill()


@pytest.fixture
def real_data() -> Path:
    if not REAL_DATA.exists():
        pytest.skip(f"real data folder {REAL_DATA} not present")
    return REAL_DATA

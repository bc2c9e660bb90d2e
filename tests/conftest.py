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
SHARED = REPO.parent / "shared"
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

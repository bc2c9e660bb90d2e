"""Files of the weld-pool reconstruction (formats in docs/weld-pool.md).

* ``write_surface_ply``: the reconstructed pool surface as a triangle mesh, ASCII PLY 1.0, world
  mm; a vertex property ``completed`` (0/1) marks vertices filled by the symmetric completion;
  header comments carry ``weldscope pool-surface schema_version 1``, the units and the frame.
* ``write_points_csv``: ``x_mm,y_mm,z_mm`` of the triangulated points, one per line.

Both are written atomically (``core.io.atomic``): an existing file is replaced only by a
complete new one.
"""
from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from core.io.atomic import write_text_atomic

SCHEMA_VERSION = 1


def surface_ply_text(vertices: np.ndarray, faces: np.ndarray, completed: np.ndarray | None = None,
                     comments: tuple[str, ...] = ()) -> str:
    """ASCII PLY of a triangle mesh (vertices (V, 3) mm, faces (F, 3) int)."""
    v = np.asarray(vertices, float).reshape(-1, 3)
    f = np.asarray(faces, int).reshape(-1, 3)
    c = np.zeros(len(v), int) if completed is None else np.asarray(completed, int).reshape(-1)
    head = ["ply", "format ascii 1.0", f"comment weldscope pool-surface schema_version {SCHEMA_VERSION}",
            "comment units mm; frame: preset stereo calibration world (x along the weld, y across, z up)"]
    head += [f"comment {t}" for t in comments]
    head += [f"element vertex {len(v)}", "property float x", "property float y", "property float z",
             "property uchar completed", f"element face {len(f)}", "property list uchar int vertex_indices",
             "end_header"]
    buf = io.StringIO()
    buf.write("\n".join(head) + "\n")
    if len(v):
        np.savetxt(buf, np.column_stack([v, c]), fmt=["%.5f", "%.5f", "%.5f", "%d"])
    if len(f):
        np.savetxt(buf, np.column_stack([np.full(len(f), 3), f]), fmt="%d")
    return buf.getvalue()


def write_surface_ply(path: str | Path, surface, comments: tuple[str, ...] = ()) -> Path:
    """Write ``surface`` (core.stereo.surface.PoolSurface) as a PLY mesh; returns the path."""
    verts, faces = surface.mesh()
    ok = np.isfinite(surface.z_mm)
    completed = surface.completed[ok]
    return write_text_atomic(path, surface_ply_text(verts, faces, completed, comments))


def read_surface_ply(path: str | Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Read a file written by ``write_surface_ply``: (vertices, faces, completed)."""
    lines = Path(path).read_text(encoding="utf-8").splitlines()
    nv = nf = 0
    end = 0
    for i, ln in enumerate(lines):
        if ln.startswith("element vertex"):
            nv = int(ln.split()[-1])
        elif ln.startswith("element face"):
            nf = int(ln.split()[-1])
        elif ln.strip() == "end_header":
            end = i + 1
            break
    body = lines[end:]
    V = np.loadtxt(body[:nv], ndmin=2) if nv else np.zeros((0, 4))
    F = np.loadtxt(body[nv:nv + nf], dtype=int, ndmin=2)[:, 1:4] if nf else np.zeros((0, 3), int)
    return V[:, :3], F, V[:, 3].astype(bool)


def points_csv_text(xyz: np.ndarray) -> str:
    buf = io.StringIO()
    buf.write("x_mm,y_mm,z_mm\n")
    p = np.asarray(xyz, float).reshape(-1, 3)
    if len(p):
        np.savetxt(buf, p, fmt="%.5f", delimiter=",")
    return buf.getvalue()


def write_points_csv(path: str | Path, xyz: np.ndarray) -> Path:
    """Write (N, 3) points (mm) as CSV with the header ``x_mm,y_mm,z_mm``."""
    return write_text_atomic(path, points_csv_text(xyz))

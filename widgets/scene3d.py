"""Scene3D: a pyvista 3-D view inside a QWidget, with named actors replaced in place.

    scene = Scene3D()
    scene.set_points("scan", xyz_mm, scalars=z_mm)          # N x 3; colour by scalars or color=
    scene.set_mesh("plate", pyvista.Plane(...), color="#8899aa", opacity=0.4)
    scene.remove("scan"); scene.reset_camera(); scene.close()

``plotter`` is the pyvistaqt ``QtInteractor`` (a QOpenGLWidget) for anything else pyvista
can do. Calling ``set_points`` again with the same name updates the existing actor's data
(no new actor, no flicker), so a live scan can call it at frame rate. Renders are coalesced:
many updates between two paints give one render (at most ~30 renders/s).

Thread rule: call it from the GUI thread only (VTK is not thread-safe); workers hand data
over by signal. ``close()`` stops the render timers and finalises the VTK render window; it
is idempotent and runs automatically when the widget is closed or destroyed with its parent.
VTK needs a real X server (Xvfb in tests), not the ``offscreen`` Qt platform.
"""
from __future__ import annotations

from typing import Any

import numpy as np
import pyvista as pv
from PySide6.QtCore import QTimer
from PySide6.QtWidgets import QVBoxLayout, QWidget
from pyvistaqt import QtInteractor

_MIN_RENDER_INTERVAL_MS = 33


class Scene3D(QWidget):
    """A 3-D view; see the module docstring."""

    def __init__(self, parent: QWidget | None = None, background: str = "#1b2026",
                 background_top: str | None = "#39424d", axes: bool = True) -> None:
        super().__init__(parent)
        layout = QVBoxLayout(self)
        layout.setContentsMargins(0, 0, 0, 0)
        # auto_update=False: no periodic render timer burning CPU; we render on demand.
        self.plotter = QtInteractor(self, auto_update=False)
        layout.addWidget(self.plotter)
        if background_top:
            self.plotter.set_background(background, top=background_top)
        else:
            self.plotter.set_background(background)
        if axes:
            self.plotter.add_axes(line_width=3, labels_off=False)
        self._data: dict[str, tuple[pv.PolyData, Any, bool]] = {}
        self._mesh_names: set[str] = set()
        self._closed = False
        self._camera_set = False
        self._render_timer = QTimer(self)
        self._render_timer.setSingleShot(True)
        self._render_timer.setInterval(_MIN_RENDER_INTERVAL_MS)
        self._render_timer.timeout.connect(self._do_render)
        self.renders = 0

    # ------------------------------------------------------------------ actors
    def set_points(self, name: str, xyz: np.ndarray, scalars: np.ndarray | None = None,
                   color: str | None = None, point_size: float = 3, **add_mesh_kwargs: Any) -> None:
        """Show points ``xyz`` (N x 3, mm) as actor ``name``; ``scalars`` (N) colour them with
        ``cmap`` (default "viridis", ``clim`` optional), else ``color``."""
        if self._closed:
            return
        pts = np.ascontiguousarray(np.asarray(xyz, dtype=np.float64).reshape(-1, 3))
        has_scalars = scalars is not None
        sc = None if scalars is None else np.asarray(scalars, dtype=np.float64).reshape(-1)
        if sc is not None and len(sc) != len(pts):
            raise ValueError(f"set_points('{name}'): {len(sc)} scalars for {len(pts)} points")
        if len(pts) == 0:
            self.remove(name)
            return
        entry = self._data.get(name)
        if entry is not None and entry[0].n_points == len(pts) and entry[2] == has_scalars and not add_mesh_kwargs:
            poly, actor, _ = entry
            poly.points = pts
            if sc is not None:
                poly.point_data["values"] = sc
                lo, hi = float(np.nanmin(sc)), float(np.nanmax(sc))
                actor.mapper.scalar_range = (lo, hi if hi > lo else lo + 1e-9)
            elif color is not None:
                actor.prop.color = color
            poly.Modified()
            self.request_render()
            return
        poly = pv.PolyData(pts)
        kwargs: dict[str, Any] = dict(render_points_as_spheres=False, point_size=point_size,
                                      style="points", reset_camera=False, show_scalar_bar=False)
        if sc is not None:
            poly.point_data["values"] = sc
            kwargs.update(scalars="values", cmap=add_mesh_kwargs.pop("cmap", "viridis"))
        else:
            kwargs["color"] = color or "#3fd0ff"
        kwargs.update(add_mesh_kwargs)
        actor = self.plotter.add_mesh(poly, name=name, render=False, **kwargs)
        self._data[name] = (poly, actor, has_scalars)
        self._after_add()

    def set_mesh(self, name: str, mesh: Any, **add_mesh_kwargs: Any) -> None:
        """Show a pyvista dataset as actor ``name`` (replacing any actor of that name)."""
        if self._closed:
            return
        add_mesh_kwargs.setdefault("reset_camera", False)
        self.plotter.add_mesh(mesh, name=name, render=False, **add_mesh_kwargs)
        self._data.pop(name, None)
        self._mesh_names.add(name)
        self._after_add()

    def names(self) -> list[str]:
        """Names of the actors this view holds."""
        return sorted(set(self._data) | self._mesh_names)

    def remove(self, name: str) -> None:
        """Remove actor ``name`` (no error when absent)."""
        if self._closed:
            return
        self._data.pop(name, None)
        self._mesh_names.discard(name)
        self.plotter.remove_actor(name, render=False)
        self.request_render()

    def reset_camera(self) -> None:
        """Fit the camera to everything shown."""
        if self._closed:
            return
        self.plotter.reset_camera(render=False)
        self._camera_set = True
        self.request_render()

    def set_view(self, position: Any, focal_point: Any, view_up: Any = (0, 0, 1)) -> None:
        """Place the camera (mm, scene frame)."""
        if self._closed:
            return
        self.plotter.camera_position = [tuple(position), tuple(focal_point), tuple(view_up)]
        self._camera_set = True
        self.request_render()

    def _after_add(self) -> None:
        if not self._camera_set:
            self.plotter.reset_camera(render=False)
            self._camera_set = True
        self.request_render()

    # ------------------------------------------------------------------ rendering
    def request_render(self) -> None:
        """Schedule one render soon (coalesces bursts of updates)."""
        if not self._closed and not self._render_timer.isActive():
            self._render_timer.start()

    def _do_render(self) -> None:
        if self._closed:
            return
        self.plotter.render()
        self.renders += 1

    def render_now(self) -> None:
        """Render synchronously (GUI thread)."""
        if self._closed:
            return
        self._render_timer.stop()
        self.plotter._render()  # noqa: SLF001 - pyvistaqt's synchronous render
        self.renders += 1

    def screenshot(self) -> np.ndarray | None:
        """The current view as an H x W x 3 RGB uint8 array (None once closed)."""
        if self._closed:
            return None
        return np.asarray(self.plotter.screenshot(return_img=True))

    # ------------------------------------------------------------------ shutdown
    @property
    def closed(self) -> bool:
        return self._closed

    def close(self) -> bool:  # type: ignore[override]
        """Stop render timers and finalise VTK; safe to call more than once."""
        if not self._closed:
            self._closed = True
            self._render_timer.stop()
            try:
                self.plotter.render_timer.stop()
            except (AttributeError, RuntimeError):
                pass
            self._data.clear()
            self._mesh_names.clear()
            try:
                self.plotter.close()
            except (AttributeError, RuntimeError):
                pass
        return super().close()

    def closeEvent(self, event) -> None:  # noqa: N802
        if not self._closed:
            self._closed = True
            self._render_timer.stop()
            try:
                self.plotter.render_timer.stop()
                self.plotter.close()
            except (AttributeError, RuntimeError):
                pass
        super().closeEvent(event)

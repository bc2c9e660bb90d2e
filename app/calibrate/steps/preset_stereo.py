"""Wizard page "Stereo (dot matrix)": the preset dot-matrix stereo calibration (paper 002 sec. 3).

The technician mounts the printed dot target on the stage and steps it through the planes
(default y = -10.0 ... +10.0 mm, 0.5 mm steps). For each plane the page grabs a synchronised
pair (from the simulated stage, from the live stereo source, or from two folders), detects the
dots, draws them with their world indices over both images and flags planes where the red
origin or part of the grid is lost; any plane can be re-taken. The stage position is the one the
frame reports (``stage_y_mm``/``encoder_mm`` in its metadata, i.e. from the controller), else
the step count. Solve builds the lookup in a worker and reports its validation error; the 3-D
view shows the calibrated dots and reconstructed test points. Save writes the versioned JSON
and registers it with ``context.set_calibration("preset_stereo", path)``.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from PySide6.QtCore import Qt
from PySide6.QtGui import QBrush, QColor, QFont
from PySide6.QtWidgets import (QComboBox, QDoubleSpinBox, QFileDialog, QFormLayout, QGroupBox, QHBoxLayout, QLabel,
                               QListWidget, QListWidgetItem, QProgressBar, QPushButton, QSpinBox, QSplitter,
                               QVBoxLayout, QWidget)

from app.registry import CalibrationStep
from app.workers import run_task

KEY = "preset_stereo"
SRC_SIM, SRC_LIVE, SRC_FOLDERS = "Simulated stage (dot-planes)", "Live stereo source", "Image folders"
STATUS_COLOURS = {"used": "#2e7d32", "ok": "#2e7d32", "partial": "#ef8f00", "refused": "#c62828", "empty": "#777777"}


# ============================================================== worker functions (no Qt)
def detect_pair(left: np.ndarray, right: np.ndarray, target: Any, what: str,
                names: tuple[str, str] = ("left image", "right image")):
    """Detect and index both images of one plane; ``what`` names the plane ("plane N of M (y = ...)"),
    ``names`` the two images (file names for folders) in the messages."""
    from core.calib.dots import detect_plane

    return (detect_plane(left, target, what=f"{what}, {names[0]}"), detect_plane(right, target, what=f"{what}, {names[1]}"))


def capture_sim(scene: Any, planes: list[int], target: Any, progress=None) -> list:
    """Render and detect the given planes (0-based) of the simulated stage: [(plane, frame, det_l, det_r)]."""
    from core.calib.preset_stereo import plane_label
    from core.progress import report

    ys = scene.planes_y_mm
    out = []
    for k, p in enumerate(planes):
        name = plane_label(p, len(ys), float(ys[p]))
        report(progress, k / max(len(planes), 1), f"{name}: grabbing and detecting")
        f = scene.render_plane(p)
        dl, dr = detect_pair(f.image, f.right, target, name)
        out.append((p, f, dl, dr))
    return out


def detect_many(items: list, target: Any, progress=None) -> list:
    """[(plane, left, right, name, (left file, right file))] -> [(plane, None, det_l, det_r)] (folder images)."""
    from core.progress import report

    out = []
    for k, (p, left, right, name, files) in enumerate(items):
        report(progress, k / max(len(items), 1), f"{name}: detecting")
        out.append((p, None) + detect_pair(left, right, target, name, files))
    return out


#: Short reasons for the plane list (the full sentences are in the tooltip and under the images).
FLAG_TEXT = {"origin_missing": "no red origin", "origin_ambiguous": "two red dots",
             "no_dots": "no dots found", "greyscale": "greyscale image", "grid_inconsistent": "grid does not fit",
             "index_out_of_target": "outside the target", "low_coverage": "grid hidden"}
#: Planes Solve needs at least (usable ones); 41 are recommended.
MIN_PLANES = 2


def solve(lefts: list, rights: list, ys: list, target: Any, scene: Any = None, names: list | None = None,
          progress=None) -> dict:
    """Build the lookup; with a simulated scene also reconstruct its ground-truth test points.
    ``names``: the page's plane names ("plane N of M ...") for the messages."""
    from core.calib.preset_stereo import calibrate_preset_stereo, error_summary

    res = calibrate_preset_stereo(lefts, rights, ys, target, progress=progress, plane_names=names)
    out = {"result": res, "test_xyz": None, "test_truth": None, "sim": None}
    cal = res.calibration
    if scene is not None:
        xyz, ul, ur = scene.validation_points(800, seed=21)
        inside = (xyz[:, 1] >= cal.planes_y_mm[0]) & (xyz[:, 1] <= cal.planes_y_mm[-1])
        est = cal.triangulate(ul[inside], ur[inside])
        out.update(test_xyz=est, test_truth=xyz[inside], sim=error_summary(est, xyz[inside]))
    else:
        # the calibration's own dots of a held-out interior plane, reconstructed from the others
        p = cal.n_planes // 2
        ul, ur, w = cal.common_dots(p)
        out.update(test_xyz=cal.triangulate_ex(ul, ur, exclude_planes=[p]).xyz, test_truth=w)
    return out


# ============================================================== the page
class PresetStereoPage(QWidget):
    """See the module docstring."""

    def __init__(self, context: Any, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        from calibration_targets.dot_matrix import default_target

        self.context = context
        self.target = default_target()
        self._task = None
        self._live_frame = None
        self._scene = None
        self.solution: dict | None = None
        self.saved_path: Path | None = None
        self.slots: list[dict] = []
        self._build_ui()
        self._reset_slots()
        if hasattr(context, "frame_arrived"):
            context.frame_arrived.connect(self._on_frame)

    # ---------------------------------------------------------------- UI
    def _build_ui(self) -> None:
        from widgets.image_view import ImageView

        root = QVBoxLayout(self)
        top = QHBoxLayout()
        root.addLayout(top)
        grp = QGroupBox("Planes and source")
        form = QFormLayout(grp)
        self.source_box = QComboBox()
        self.source_box.addItems([SRC_SIM, SRC_LIVE, SRC_FOLDERS])
        self.source_box.currentTextChanged.connect(self._on_source_mode)
        form.addRow("Source", self.source_box)
        self.first_spin = QDoubleSpinBox(decimals=2, minimum=-100, maximum=100, value=-10.0, singleStep=0.5, suffix=" mm")
        self.step_spin = QDoubleSpinBox(decimals=3, minimum=0.01, maximum=20, value=0.5, singleStep=0.1, suffix=" mm")
        self.count_spin = QSpinBox(minimum=2, maximum=201, value=41)
        for w in (self.first_spin, self.step_spin, self.count_spin):
            w.valueChanged.connect(self._reset_slots)
        form.addRow("First plane y", self.first_spin)
        form.addRow("Stage step", self.step_spin)
        form.addRow("Planes", self.count_spin)
        self.stage_label = QLabel()
        self.stage_label.setObjectName("stageLabel")
        self.stage_label.setWordWrap(True)
        form.addRow("Stage", self.stage_label)
        top.addWidget(grp)

        btns = QVBoxLayout()
        self.capture_btn = QPushButton("Capture plane")
        self.capture_btn.setToolTip("Grab the synchronised pair at the current stage position and detect the dots")
        self.capture_btn.clicked.connect(self.capture_current)
        self.capture_all_btn = QPushButton("Capture all remaining (simulator)")
        self.capture_all_btn.clicked.connect(self.capture_all)
        self.retake_btn = QPushButton("Re-take selected plane")
        self.retake_btn.clicked.connect(self.retake_selected)
        self.folders_btn = QPushButton("Load folders...")
        self.folders_btn.clicked.connect(self._ask_folders)
        self.live_btn = QPushButton("Use simulated live stream")
        self.live_btn.setToolTip("Switch the application's source to sim:dot-planes")
        self.live_btn.clicked.connect(lambda: self.context.request_source("sim:dot-planes"))
        self.print_btn = QPushButton("Printable target (PDF)...")
        self.print_btn.clicked.connect(self._print_target)
        self.solve_btn = QPushButton("Solve")
        self.solve_btn.setEnabled(False)
        self.solve_btn.clicked.connect(self.solve)
        self.save_btn = QPushButton("Save")
        self.save_btn.setEnabled(False)
        self.save_btn.clicked.connect(lambda: self.save())
        self.cancel_btn = QPushButton("Cancel")
        self.cancel_btn.setEnabled(False)
        self.cancel_btn.clicked.connect(self.cancel)
        # one column, only the current source's input buttons shown, Solve/Save/Cancel on one row:
        # a short top row leaves the height to the images and the 3-D view
        for b in (self.capture_btn, self.capture_all_btn, self.retake_btn, self.folders_btn, self.live_btn):
            btns.addWidget(b)
        row = QHBoxLayout()
        for b in (self.solve_btn, self.save_btn, self.cancel_btn):
            row.addWidget(b)
        btns.addLayout(row)
        btns.addWidget(self.print_btn)
        btns.addStretch(1)
        top.addLayout(btns)

        self.plane_list = QListWidget()
        self.plane_list.setObjectName("planeList")
        self.plane_list.setMinimumWidth(350)
        self.plane_list.setTextElideMode(Qt.TextElideMode.ElideRight)   # never clipped mid-word
        self.plane_list.setHorizontalScrollBarPolicy(Qt.ScrollBarPolicy.ScrollBarAlwaysOff)
        self.plane_list.setUniformItemSizes(True)
        f = self.plane_list.font()
        f.setStyleHint(QFont.StyleHint.Monospace)
        f.setFamily("DejaVu Sans Mono")
        self.plane_list.setFont(f)
        self.plane_list.currentRowChanged.connect(self._show_plane)
        lgrp = QGroupBox("Planes:  #   y (mm)   state   detail")
        lgrp.setObjectName("planeListBox")
        QVBoxLayout(lgrp).addWidget(self.plane_list)
        top.addWidget(lgrp, 1)

        split = QSplitter(Qt.Orientation.Horizontal)
        self.left_view = ImageView(placeholder="left camera")
        self.right_view = ImageView(placeholder="right camera")
        split.addWidget(self.left_view)
        split.addWidget(self.right_view)
        split.setChildrenCollapsible(False)
        self.scene3d = None
        holder = QWidget()
        hl = QVBoxLayout(holder)
        hl.setContentsMargins(0, 0, 0, 0)
        self.view3d_note = QLabel("3-D: the calibrated volume and the test points appear after Solve.")
        self.view3d_note.setTextFormat(Qt.TextFormat.RichText)
        self.view3d_note.setObjectName("view3dNote")
        self.view3d_note.setWordWrap(True)
        try:
            from widgets.scene3d import Scene3D

            self.scene3d = Scene3D()
            self.scene3d.setMinimumWidth(380)
            hl.addWidget(self.scene3d, 1)
        except Exception as exc:  # noqa: BLE001 - no OpenGL: the page still works without 3-D
            lab = QLabel(f"3-D view unavailable: {exc}")
            lab.setWordWrap(True)
            hl.addWidget(lab, 1)
        hl.addWidget(self.view3d_note)
        split.addWidget(holder)
        root.addWidget(split, 1)

        self.plane_msg = QLabel()
        self.plane_msg.setObjectName("planeMessage")
        self.plane_msg.setWordWrap(True)
        root.addWidget(self.plane_msg)
        self.progress = QProgressBar()
        self.progress.setRange(0, 1000)
        self.progress.setValue(0)
        root.addWidget(self.progress)
        self.status = QLabel("Mount the dot target, set the planes, capture each plane, then Solve.")
        self.status.setObjectName("statusText")
        self.status.setWordWrap(True)
        root.addWidget(self.status)
        self.result_label = QLabel()
        self.result_label.setObjectName("resultText")
        self.result_label.setWordWrap(True)
        root.addWidget(self.result_label)
        self._on_source_mode(self.source_box.currentText())

    # ---------------------------------------------------------------- planes
    @property
    def planes_y(self) -> list[float]:
        return [round(self.first_spin.value() + i * self.step_spin.value(), 6) for i in range(self.count_spin.value())]

    def _reset_slots(self, *_: Any) -> None:
        self.slots = [{"y": y, "left": None, "right": None, "det": None, "frame": None, "stage_from": None,
                       "solve": None} for y in self.planes_y]
        self._scene = None
        self.current = 0
        self.solution = None
        self.save_btn.setEnabled(False)
        self._refresh_list()
        self._update_stage()
        self._update_buttons()

    def plane_name(self, i: int) -> str:
        """"plane N of M (y = ...)": the one numbering of the list, the stage line and the messages."""
        from core.calib.preset_stereo import plane_label

        return plane_label(i, len(self.slots), self.slots[i]["y"])

    def sim_scene(self):
        from core.sim.dot_planes import DotPlanesScene

        if self._scene is None:
            ys = self.planes_y
            self._scene = DotPlanesScene(first_mm=ys[0], step_mm=self.step_spin.value(), n_planes=len(ys))
        return self._scene

    def _status_of(self, slot: dict) -> tuple[str, str]:
        """(state, short reason) of a plane for the list: empty / ok / partial / refused."""
        if slot["det"] is None:
            return "empty", "not captured"
        dl, dr = slot["det"]
        if not (dl.usable and dr.usable):
            why = {side: (FLAG_TEXT.get(d.flags[-1], d.flags[-1]) if d.flags else "refused")
                   for side, d in (("L", dl), ("R", dr)) if not d.usable}
            if len(why) == 2 and why["L"] == why["R"]:
                return "refused", why["L"]
            return "refused", ", ".join(f"{k}: {v}" for k, v in why.items())
        if slot.get("solve") is not None and slot["solve"]["status"] == "refused":
            return "refused", "off neighbour planes"
        if dl.status == "partial" or dr.status == "partial":
            return "partial", f"grid {dl.coverage:.0%} / {dr.coverage:.0%}"
        return "ok", f"{dl.n_indexed} / {dr.n_indexed} dots"

    def plane_messages(self, i: int) -> list[str]:
        """The full messages of plane ``i`` (0-based), worded to agree with its state."""
        s = self.slots[i]
        if s["det"] is None:
            return []
        if s.get("solve") is not None:
            return list(s["solve"]["messages"])
        dl, dr = s["det"]
        msgs = dl.messages + dr.messages
        if not (dl.usable and dr.usable):
            from core.calib.preset_stereo import refusal_messages

            msgs = refusal_messages(msgs, dl, dr)
        return msgs

    def _refresh_list(self) -> None:
        row = self.plane_list.currentRow()
        self.plane_list.blockSignals(True)
        self.plane_list.clear()
        width = len(str(len(self.slots)))
        for i, s in enumerate(self.slots):
            st, text = self._status_of(s)
            mark = "\u25b6" if i == self.current else " "
            item = QListWidgetItem(f"{mark}{i + 1:{width}d} {s['y']:+7.2f}  {st.upper():7s} {text}")
            item.setForeground(QBrush(QColor(STATUS_COLOURS[st])))
            item.setData(Qt.ItemDataRole.UserRole, st)
            tip = f"{self.plane_name(i)}: {st}"
            if s["det"] is not None:
                tip += "\n" + ("\n".join(self.plane_messages(i)) or "all dots found")
            item.setToolTip(tip)
            self.plane_list.addItem(item)
        self.plane_list.blockSignals(False)
        if 0 <= row < len(self.slots):
            self.plane_list.setCurrentRow(row)

    def plane_states(self) -> list[str]:
        return [self._status_of(s)[0] for s in self.slots]

    def _update_stage(self, reported: float | None = None) -> None:
        if self.current >= len(self.slots):
            self.stage_label.setText("all planes captured")
            return
        y = self.slots[self.current]["y"]
        n = len(self.slots)
        if reported is not None:
            self.stage_label.setText(f"y = {reported:+.2f} mm (reported by the controller) -> plane {self.current + 1} of {n}")
        else:
            self.stage_label.setText(f"y = {y:+.2f} mm: plane {self.current + 1} of {n} (from the step count)")

    def _on_source_mode(self, mode: str) -> None:
        for b, on in ((self.capture_all_btn, mode == SRC_SIM), (self.folders_btn, mode == SRC_FOLDERS),
                      (self.live_btn, mode == SRC_LIVE)):
            b.setEnabled(on)
            b.setVisible(on)
        self.capture_btn.setEnabled(mode in (SRC_SIM, SRC_LIVE))

    def _on_frame(self, frame: Any) -> None:
        if getattr(frame, "is_stereo", False):
            self._live_frame = frame
            if self.source_box.currentText() == SRC_LIVE:
                rep = self._reported_y(frame)
                self._update_stage(rep)

    @staticmethod
    def _reported_y(frame: Any) -> float | None:
        meta = getattr(frame, "meta", {}) or {}
        for k in ("stage_y_mm", "encoder_mm"):
            if isinstance(meta.get(k), (int, float)):
                return float(meta[k])
        return None

    # ---------------------------------------------------------------- capture
    def _busy(self, busy: bool) -> None:
        for b in (self.capture_btn, self.capture_all_btn, self.retake_btn, self.folders_btn, self.solve_btn):
            b.setEnabled(not busy)
        self.cancel_btn.setEnabled(busy)
        if not busy:
            self._on_source_mode(self.source_box.currentText())
            self._update_buttons()

    def usable_planes(self) -> list[int]:
        """0-based indices of the captured planes that are not refused."""
        return [i for i, st in enumerate(self.plane_states()) if st in ("ok", "partial")]

    def _update_buttons(self) -> None:
        """Solve only with enough usable planes (and not while a task runs)."""
        n = len(self.usable_planes())
        busy = self._task is not None and self._task.running
        self.solve_btn.setEnabled(n >= MIN_PLANES and not busy)
        self.solve_btn.setToolTip(f"Build the lookup from the {n} usable planes" if n >= MIN_PLANES else
                                  f"Capture at least {MIN_PLANES} usable planes first ({n} so far; "
                                  f"{len(self.slots)} configured, 41 recommended)")

    def _run(self, fn, *args, on_done, what: str) -> None:
        if self._task is not None and self._task.running:
            self.status.setText("Busy: wait for the current step or press Cancel.")
            return
        self._busy(True)
        self.status.setText(what)
        self.progress.setValue(0)
        self._task = run_task(self, fn, *args, on_done=lambda r: (self._busy(False), on_done(r)),
                              on_error=self._on_error, on_progress=self._on_progress)

    def _on_progress(self, f: float, text: str) -> None:
        self.progress.setValue(int(1000 * f))
        if text:
            self.status.setText(text)

    def _on_error(self, exc: BaseException, tb: str) -> None:
        from core.errors import WeldscopeError

        self._busy(False)
        msg = str(exc) if isinstance(exc, WeldscopeError) else f"Unexpected error: {exc!r}"
        self.status.setText(f"<span style='color:#c62828'>{msg}</span>")

    def cancel(self) -> None:
        if self._task is not None:
            self._task.cancel()

    def _store(self, items: list, reported: dict | None = None) -> None:
        for p, frame, dl, dr in items:
            s = self.slots[p]
            if frame is not None:
                s["left"], s["right"], s["frame"] = frame.image, frame.right, frame
            s["det"] = (dl, dr)
            s["solve"] = None
            s["stage_from"] = (reported or {}).get(p, "step count")
        self._advance()
        self._refresh_list()
        self._update_buttons()
        last = items[-1][0] if items else 0
        self.plane_list.setCurrentRow(last)
        self._show_plane(last)
        n_ref = sum(st == "refused" for st in self.plane_states())
        n_cap = sum(st != "empty" for st in self.plane_states())
        self.status.setText(f"{n_cap} of {len(self.slots)} planes captured"
                            + (f"; {n_ref} refused (re-take them)" if n_ref else "") + ".")
        self.progress.setValue(1000)

    def _advance(self) -> None:
        empty = [i for i, s in enumerate(self.slots) if s["det"] is None]
        self.current = empty[0] if empty else len(self.slots)
        self._update_stage()

    def capture_current(self) -> None:
        """Capture the pair for the current plane (simulator or live source)."""
        if self.current >= len(self.slots):
            self.status.setText("All planes are captured; select one and press Re-take, or Solve.")
            return
        mode = self.source_box.currentText()
        if mode == SRC_SIM:
            self._run(capture_sim, self.sim_scene(), [self.current], self.target, on_done=self._store,
                      what=f"Grabbing {self.plane_name(self.current)}...")
        elif mode == SRC_LIVE:
            f = self._live_frame
            if f is None:
                self.status.setText("No stereo frame from the live source yet; start a stereo source "
                                    "(or 'Use simulated live stream').")
                return
            p, reported = self.current, self._reported_y(f)
            if reported is not None:
                p = int(np.argmin(np.abs(np.array(self.planes_y) - reported)))
                if abs(self.planes_y[p] - reported) > 0.25 * self.step_spin.value():
                    self.status.setText(f"The stage reports y = {reported:+.3f} mm, not a configured plane; "
                                        "move the stage to a plane position.")
                    return
            frame = f
            name = self.plane_name(p)

            def work(progress=None):
                return [(p, frame) + detect_pair(frame.image, frame.right, self.target, name)]

            src = "controller" if reported is not None else "step count"
            self._run(work, on_done=lambda r: self._store(r, {p: src}), what=f"Detecting {name}...")

    def capture_all(self) -> None:
        """Simulator: capture every plane not captured yet (one worker, with progress)."""
        todo = [i for i, s in enumerate(self.slots) if s["det"] is None]
        if not todo:
            self.status.setText("All planes are captured.")
            return
        self._run(capture_sim, self.sim_scene(), todo, self.target, on_done=self._store,
                  what=f"Grabbing {len(todo)} planes...")

    def retake_selected(self) -> None:
        row = self.plane_list.currentRow()
        if row < 0:
            self.status.setText("Select a plane in the list first.")
            return
        self.slots[row]["det"] = None
        self.slots[row]["solve"] = None
        self.current = row
        self._update_stage()
        self._refresh_list()
        self._update_buttons()
        if self.source_box.currentText() == SRC_FOLDERS:
            self.status.setText("Re-take from folders: load the folders again.")
            return
        self.capture_current()

    def _ask_folders(self) -> None:
        left = QFileDialog.getExistingDirectory(self, "Folder of LEFT camera images (one per plane)")
        if not left:
            return
        right = QFileDialog.getExistingDirectory(self, "Folder of RIGHT camera images (one per plane)")
        if right:
            self.load_folders(left, right)

    def load_folders(self, left: str | Path, right: str | Path) -> bool:
        """Load one image per plane from each folder (sorted by name) and detect them."""
        from app.commands.calibrate_preset_stereo import list_images, read_image
        from core.errors import WeldscopeError

        try:
            fl, fr = list_images(left, "left"), list_images(right, "right")
            if len(fl) != len(fr):
                raise WeldscopeError(f"{len(fl)} images in {left} but {len(fr)} in {right}: both folders need one "
                                     "image per plane (paired by sorted name).")
            if len(fl) != len(self.slots):
                self.count_spin.setValue(len(fl))  # resets the slots
            items = [(i, read_image(a), read_image(b), self.plane_name(i), (str(a), str(b)))
                     for i, (a, b) in enumerate(zip(fl, fr))]
        except WeldscopeError as exc:
            self.status.setText(f"<span style='color:#c62828'>{exc}</span>")
            return False
        for (i, a, b, _, _) in items:
            self.slots[i]["left"], self.slots[i]["right"] = a, b
        self._run(detect_many, items, self.target, on_done=self._store, what=f"Detecting {len(items)} planes...")
        return True

    # ---------------------------------------------------------------- display
    def _show_plane(self, row: int) -> None:
        if not (0 <= row < len(self.slots)):
            return
        s = self.slots[row]
        for view, img, k in ((self.left_view, s["left"], 0), (self.right_view, s["right"], 1)):
            if img is None:
                view.set_image(None)
                view.set_overlays([])
                continue
            view.set_image(img)
            view.set_overlays(self._overlays(s["det"][k]) if s["det"] else [])
        st, text = self._status_of(s)
        decision = {"empty": "not captured", "ok": "OK, used", "partial": "PARTIAL, used where its dots were found",
                    "refused": "REFUSED, left out (re-take it)"}[st]
        name = self.plane_name(row)
        msgs = [m[len(name) + 2:] if m.startswith(name + ", ") else m for m in self.plane_messages(row)]
        msgs = [m[:1].upper() + m[1:] for m in msgs]   # "Left image: ..." (the plane is named once, first)
        src = f" Stage position from the {s['stage_from']}." if s["stage_from"] else ""
        self.plane_msg.setText(" ".join([f"{name[0].upper()}{name[1:]}: {decision}."] + msgs) + src)

    @staticmethod
    def _overlays(det) -> list:
        from widgets.image_view import Points, Polyline, Text

        ov: list = []
        if det is None:
            return ov
        blobs = det.blobs.uv
        if len(blobs):
            ov.append(Points(blobs[~det.assigned], "#ff9800", 5))  # found but not indexed
        pd = det.plane_dots()
        if len(pd.uv):
            ov.append(Points(pd.uv, "#00e676", 5))
            # index labels every 5th row/column, and the grid lines through the origin
            lab = (pd.index[:, 0] % 5 == 0) & (pd.index[:, 1] % 5 == 0)
            for (a, b), (u, v) in zip(pd.index[lab], pd.uv[lab]):
                ov.append(Text(u + 4, v + 2, f"{a},{b}", "#ffee58", 8))
            for axis in (0, 1):
                m = pd.index[:, 1 - axis] == 0
                if m.sum() >= 2:
                    order = np.argsort(pd.index[m, axis])
                    ov.append(Polyline(pd.uv[m][order], "#8000e5ff", 1))
        o = det.origin_uv()
        if o is not None:
            ov.append(Points(np.array([o]), "#ff1744", 12))
            ov.append(Text(o[0] + 7, o[1] - 16, "origin (0,0)", "#ff1744", 10))
        if not det.usable:
            ov.append(Text(8, 8, "REFUSED: " + (det.flags[0] if det.flags else ""), "#ff1744", 12))
        elif det.status == "partial":
            ov.append(Text(8, 8, f"PARTIAL {det.coverage:.0%}", "#ff9800", 12))
        return ov

    # ---------------------------------------------------------------- solve / save
    def solve(self) -> None:
        captured = [i for i, s in enumerate(self.slots) if s["left"] is not None and s["det"] is not None]
        if len(self.usable_planes()) < MIN_PLANES:
            self.status.setText(f"Capture at least {MIN_PLANES} usable planes (41 recommended) before solving.")
            return
        lefts = [self.slots[i]["left"] for i in captured]
        rights = [self.slots[i]["right"] for i in captured]
        ys = [self.slots[i]["y"] for i in captured]
        scene = self._scene if self.source_box.currentText() == SRC_SIM else None
        names = [self.plane_name(i) for i in captured]
        self._run(solve, lefts, rights, ys, self.target, scene, names,
                  on_done=lambda sol: self._on_solved({**sol, "captured": captured}),
                  what=f"Solving with {len(captured)} planes...")

    def _on_solved(self, sol: dict) -> None:
        self.solution = sol
        res = sol["result"]
        cal = res.calibration
        v = res.validation
        captured = sol.get("captured") or list(range(len(res.planes)))
        for r in res.planes:   # the solve's decision (incl. the plane-sequence check) per captured plane
            if r.index < len(captured) and captured[r.index] < len(self.slots):
                self.slots[captured[r.index]]["solve"] = {"status": r.status, "messages": list(r.messages)}
        refused = [captured[i] + 1 for i in res.refused if i < len(captured)]
        lines = [f"Lookup built from {cal.n_planes} planes (y {cal.planes_y_mm[0]:+.2f} .. {cal.planes_y_mm[-1]:+.2f} mm)"
                 + (f"; refused: plane{'s' if len(refused) > 1 else ''} {', '.join(map(str, refused))} "
                    f"of {len(self.slots)}" if refused else "") + "."]
        if v.get("n_points"):
            lines.append(f"Validation, leave-one-plane-out ({v['n_reconstructed']} dots): mean {v['mean_abs_error_mm']:.4f} mm, "
                         f"max {v['max_abs_error_mm']:.4f} mm, max relative length error {v['max_relative_error_pct']:.3f} % "
                         "(paper: < 0.6 %).")
        if sol["sim"]:
            s = sol["sim"]
            lines.append(f"Simulated test points ({s['n_reconstructed']}/{s['n_points']}): mean {s['mean_abs_error_mm']:.4f} mm, "
                         f"max {s['max_abs_error_mm']:.4f} mm, max relative error {s['max_relative_error_pct']:.3f} %.")
        self.result_label.setText("\n".join(lines))
        self.status.setText("Solved. Check the numbers and the 3-D view, then Save.")
        self.save_btn.setEnabled(True)
        self._refresh_list()
        self._show_3d(sol)

    #: 3-D colours: calibrated volume outline, test points (the dots are coloured by plane y).
    VOLUME_COLOUR, TEST_COLOUR = "#e0e0e0", "#ff3030"

    def _show_3d(self, sol: dict) -> None:
        """Calibrated dots (coloured by plane y, with a scale bar), the calibrated volume's outline,
        the reconstructed test points, axes with mm labels and a legend."""
        if self.scene3d is None:
            return
        cal = sol["result"].calibration
        dots = cal.dots_world()
        if len(dots) > 6000:
            dots = dots[np.linspace(0, len(dots) - 1, 6000).astype(int)]
        bar = {"title": "plane y (mm)", "color": "#c9d2da", "n_labels": 3, "fmt": "%.1f", "vertical": True,
               "position_x": 0.86, "position_y": 0.06, "width": 0.05, "height": 0.32,
               "title_font_size": 11, "label_font_size": 10}
        self.scene3d.set_points("calibrated dots", dots, scalars=dots[:, 1], point_size=3, cmap="viridis",
                                show_scalar_bar=True, scalar_bar_args=bar)
        est = sol["test_xyz"]
        n_test = 0
        if est is not None:
            ok = np.all(np.isfinite(est), axis=1)
            n_test = int(ok.sum())
            self.scene3d.set_points("test points", est[ok], color=self.TEST_COLOUR, point_size=4)
        lo, hi = dots.min(axis=0), dots.max(axis=0)
        p = self.scene3d.plotter
        try:
            import pyvista as pv

            box = pv.Box(bounds=(lo[0], hi[0], lo[1], hi[1], lo[2], hi[2])).outline()
            self.scene3d.set_mesh("volume", box, color=self.VOLUME_COLOUR, line_width=1)
            # axes with mm labels around the calibrated volume (bounds rounded out to even mm, so the
            # three labels per axis are whole millimetres and the middle one is never "-0")
            blo, bhi = 2 * np.floor(lo / 2), 2 * np.ceil(hi / 2)
            p.show_bounds(bounds=(blo[0], bhi[0], blo[1], bhi[1], blo[2], bhi[2]), xtitle="x (mm)", ytitle="y (mm)",
                          ztitle="z (mm)", n_xlabels=3, n_ylabels=3, n_zlabels=3, fmt="%.0f", color="#c9d2da",
                          font_size=12, location="outer", ticks="outside", grid=False, render=False)
        except Exception:  # noqa: BLE001 - decoration only; the points are shown anyway
            pass
        # the legend is a label under the view: readable at any view size, never over the axes
        sw = "<span style='color:{}'>\u25a0</span>"
        self.view3d_note.setText(
            f"{sw.format(self.VOLUME_COLOUR)} calibrated volume ({cal.n_planes} planes, {hi[0] - lo[0]:.0f} x "
            f"{hi[1] - lo[1]:.0f} x {hi[2] - lo[2]:.0f} mm), dots coloured by plane y &nbsp; "
            f"{sw.format(self.TEST_COLOUR)} test points ({n_test} reconstructed) &nbsp; axes: world frame, mm")
        # far enough that the axis titles (x, y, z in mm) stay inside the view
        self.scene3d.set_view((lo[0] - 85, hi[1] + 125, hi[2] + 55), (lo + hi) / 2, (0, 0, 1))

    def default_path(self) -> Path:
        return Path(self.context.data_dir) / "calibrations" / "preset_stereo.json"

    def save(self, path: str | Path | None = None) -> Path | None:
        if not self.solution:
            self.status.setText("Solve first.")
            return None
        p = Path(path) if path else self.default_path()
        cal = self.solution["result"].calibration
        cal.save(p)
        self.saved_path = p
        self.context.set_calibration(KEY, p)
        self.status.setText(f"Saved {p} and made it the current preset stereo calibration.")
        return p

    def _print_target(self) -> None:
        from calibration_targets.dot_matrix import write_printable

        path, _ = QFileDialog.getSaveFileName(self, "Save the printable dot target", f"{self.target.name}.pdf",
                                              "PDF (*.pdf);;SVG (*.svg)")
        if path:
            write_printable(self.target, path)
            self.status.setText(f"Wrote {path}: print at 100 % and check the 100 mm bar.")

    def closeEvent(self, event) -> None:  # noqa: N802 - Qt API
        if self._task is not None and self._task.running:
            self._task.stop(3000)
        if self.scene3d is not None:
            self.scene3d.close()
        super().closeEvent(event)


STEP = CalibrationStep(
    key=KEY,
    title="Stereo (dot matrix)",
    order=40,
    factory=lambda context: PresetStereoPage(context),
    description="Preset coordinate-system stereo calibration of the weld-pool camera pair with the 1 mm dot target (paper 002).",
)

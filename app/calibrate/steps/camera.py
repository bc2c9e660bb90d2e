"""Wizard page "Camera": camera intrinsics from a chessboard, ChArUco board or circle grid.

The technician picks the target, then either holds the board in front of the live camera (the
simulated hand-held board by default) or loads a folder of images. The live view shows the
detected points; the coverage map shows where the board has been seen and which tilts are
covered, with a plain hint. A view is captured automatically when the board has been still for
0.6 s and adds coverage (or with Capture). Solve runs in a worker with progress and Cancel; the
result shows the RMS and held-out error, per-parameter standard deviations, a per-view error
chart (click a bar: that view with its residual vectors, or its undistorted image), and
"Remove outliers and re-solve". Save writes the versioned JSON atomically and makes it the
current camera calibration; Verify reports an existing calibration's error on the current views
without re-solving.
"""
from __future__ import annotations

import functools
from pathlib import Path
from typing import Any

import numpy as np
from PySide6.QtCore import Qt
from PySide6.QtGui import QFont, QFontMetrics
from PySide6.QtWidgets import (QCheckBox, QComboBox, QFileDialog, QFormLayout, QFrame, QGroupBox, QHBoxLayout, QLabel,
                               QLayout, QLineEdit, QListWidget, QListWidgetItem, QProgressBar, QPushButton, QScrollArea,
                               QSplitter, QTabWidget, QVBoxLayout, QWidget)

from app.registry import CalibrationStep
from app.workers import run_task

KEY = "camera"
SIM_SCENES = {"chessboard": ("board", "chessboard_9x6_7mm"), "charuco": ("board_charuco", "charuco_9x6_7mm"),
              "acircles": ("board_acircles", "acircles_4x11_5mm"), "circles": ("board", "chessboard_9x6_7mm")}


# ============================================================== worker functions (no Qt)
def detect_live(image: np.ndarray, spec: Any):
    """Fast detection for the live overlay and the still-board test."""
    from core.calib.detect import detect_target

    return detect_target(image, spec, fast=True)


def detect_capture(image: np.ndarray, spec: Any, name: str):
    """Full-accuracy detection of a captured frame."""
    from core.calib.detect import detect_target

    return detect_target(image, spec, name=name, diagnose=True)


def load_folder(folder: str, spec: Any, progress=None) -> list[tuple[str, np.ndarray, Any]]:
    """Read and detect every image of a folder: [(name, image, detection)]."""
    from core.calib.detect import detect_target, list_images, read_image
    from core.errors import InputError
    from core.progress import report

    files = list_images(folder)
    out, sizes = [], {}
    for k, p in enumerate(files):
        report(progress, k / len(files), f"detecting {p.name} ({k + 1}/{len(files)})")
        img = read_image(p)
        sizes.setdefault((img.shape[1], img.shape[0]), []).append(p.name)
        out.append((p.name, img, detect_target(img, spec, name=p.name, diagnose=k < 3)))
    if len(sizes) > 1:
        parts = "; ".join(f"{w}x{h} px: {', '.join(n[:3])}" for (w, h), n in sizes.items())
        raise InputError(f"The images in {folder} differ in size ({parts}). Use images of one camera resolution.")
    return out


def solve(detections: list, model: str, camera_id: str, progress=None, target=None):
    from core.calib.intrinsics import calibrate_intrinsics

    return calibrate_intrinsics(detections, model=model, camera_id=camera_id, progress=progress, target=target)


def verify(camera: Any, detections: list, progress=None):
    from core.calib.intrinsics import verify_intrinsics

    return verify_intrinsics(camera, detections, progress=progress)


# ============================================================== the page
class _ContentScrollArea(QScrollArea):
    """A scroll area that asks for its content's full height (QScrollArea caps its size hint),
    so it is only as tall as the controls and scrolls only when the page is shorter."""

    def setWidget(self, widget: QWidget) -> None:  # noqa: N802 - Qt API
        super().setWidget(widget)
        widget.installEventFilter(self)

    def eventFilter(self, obj, event) -> bool:  # noqa: N802 - Qt API
        from PySide6.QtCore import QEvent

        if obj is self.widget() and event.type() == QEvent.Type.LayoutRequest:
            self.updateGeometry()   # the content's height changed: ask the page's layout again
        return super().eventFilter(obj, event)

    def sizeHint(self):  # noqa: N802 - Qt API
        hint = super().sizeHint()
        w = self.widget()
        if w is not None:
            h = max(w.sizeHint().height(), w.minimumSizeHint().height(), w.minimumHeight())
            if w.hasHeightForWidth():   # word-wrapped hints: the height at the width they get
                h = max(h, w.heightForWidth(self.viewport().width()))
            hint.setHeight(h + 2 * self.frameWidth())
        return hint


class CameraStepPage(QWidget):
    """See the module docstring."""

    def __init__(self, context: Any, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        from calibration_targets.spec import standard_targets

        self.context = context
        self.targets = standard_targets()
        self.spec = self.targets.get("chessboard_9x6_7mm") or next(iter(self.targets.values()))
        self.views: list[dict] = []
        self.result = None
        self.verify_result = None
        self.saved_path: Path | None = None
        self.coverage = None
        self.autocap = None
        self._image_size: tuple[int, int] | None = None
        self._task = None          # solve / load / verify
        self._live_task = None     # live detection
        self._cap_task = None      # capture detection
        self._pending_frame = None
        self._last_frame = None
        self._live_det = None
        self._n_live = 0
        self._shown_view: int | None = None
        self._build_ui()
        self._set_target(self.spec)
        if hasattr(context, "frame_arrived"):
            context.frame_arrived.connect(self._on_frame)

    # ---------------------------------------------------------------- UI
    def _build_ui(self) -> None:
        from widgets.coverage_map import CoverageMapWidget
        from widgets.image_view import ImageView
        from widgets.view_error_chart import ViewErrorChart

        root = QHBoxLayout(self)
        split = QSplitter(Qt.Orientation.Horizontal)
        root.addWidget(split)

        # ---- left: controls. Target and Views scroll; the Solve group (Solve, Cancel, outliers,
        # progress, Save, Verify) is pinned below them, so the main actions are always on screen.
        panel = QWidget()
        left = QVBoxLayout(panel)
        left.setSizeConstraint(QLayout.SizeConstraint.SetMinimumSize)  # scroll rather than overlap
        grp = QGroupBox("Target")
        form = QFormLayout(grp)
        self.target_box = QComboBox()
        for name, spec in self.targets.items():
            self.target_box.addItem(name, name)
            self.target_box.setItemData(self.target_box.count() - 1, spec.label(), Qt.ItemDataRole.ToolTipRole)
        self.target_box.addItem("From file...", "__file__")
        self.target_box.activated.connect(self._on_target_picked)
        form.addRow("Board", self.target_box)
        self.target_label = QLabel()
        self.target_label.setWordWrap(True)
        form.addRow(self.target_label)
        row = QHBoxLayout()
        self.sim_btn = QPushButton("Simulated board")
        self.sim_btn.setToolTip("Show the simulated hand-held board for this kind of target (sim:board...)")
        self.sim_btn.clicked.connect(self.use_simulated_board)
        self.print_btn = QPushButton("Print target...")
        self.print_btn.clicked.connect(self._print_target)
        row.addWidget(self.sim_btn)
        row.addWidget(self.print_btn)
        form.addRow(row)
        left.addWidget(grp)

        grp = QGroupBox("Views")
        v = QVBoxLayout(grp)
        self.hint = QLabel("Hold the board in front of the camera.")
        self.hint.setObjectName("cameraHint")
        self.hint.setWordWrap(True)
        f = QFont(self.font())
        f.setPointSize(f.pointSize() + 2)
        f.setBold(True)
        self.hint.setFont(f)
        self.hint.setMinimumHeight(int(2.3 * QFontMetrics(f).lineSpacing()))
        v.addWidget(self.hint)
        self.hint2 = QLabel()
        self.hint2.setWordWrap(True)
        self.hint2.setMinimumHeight(int(3.3 * QFontMetrics(self.font()).lineSpacing()))
        self.hint2.setAlignment(Qt.AlignmentFlag.AlignTop)
        v.addWidget(self.hint2)
        self.coverage_map = CoverageMapWidget()
        v.addWidget(self.coverage_map)
        self.auto_box = QCheckBox("Auto-capture when the board is still")
        self.auto_box.setChecked(True)
        v.addWidget(self.auto_box)
        row = QHBoxLayout()
        self.capture_btn = QPushButton("Capture")
        self.capture_btn.clicked.connect(self.capture_now)
        self.folder_btn = QPushButton("Load folder...")
        self.folder_btn.clicked.connect(self._ask_folder)
        self.clear_btn = QPushButton("Clear")
        self.clear_btn.clicked.connect(self.clear_views)
        for w in (self.capture_btn, self.folder_btn, self.clear_btn):
            row.addWidget(w)
        v.addLayout(row)
        self.view_list = QListWidget()
        self.view_list.setMinimumHeight(64)
        self.view_list.setMaximumHeight(130)
        self.view_list.currentRowChanged.connect(self._on_list_row)
        v.addWidget(self.view_list)
        left.addWidget(grp)
        left.addStretch(1)
        scroll = _ContentScrollArea()
        scroll.setWidgetResizable(True)
        scroll.setHorizontalScrollBarPolicy(Qt.ScrollBarPolicy.ScrollBarAlwaysOff)
        scroll.setFrameShape(QFrame.Shape.NoFrame)
        scroll.setWidget(panel)
        self.controls_scroll = scroll
        column = QWidget()
        col = QVBoxLayout(column)
        col.setContentsMargins(0, 0, 0, 0)
        col.addWidget(scroll)       # as tall as its content, shrinking (and scrolling) when the page is short

        grp = QGroupBox("Solve")
        self.solve_group = grp
        sv = QVBoxLayout(grp)        # four compact rows: model | Solve, outliers | progress, Cancel | Save, Verify
        from core.calib.intrinsics import DISTORTION_MODELS, MODEL_CHOICES

        self.model_box = QComboBox()
        for m in MODEL_CHOICES:
            self.model_box.addItem(m, m)
            tip = "k1, k2 below 10 views, else the standard model" if m == "auto" else DISTORTION_MODELS[m][2]
            self.model_box.setItemData(self.model_box.count() - 1, tip, Qt.ItemDataRole.ToolTipRole)
        self.model_box.setSizeAdjustPolicy(QComboBox.SizeAdjustPolicy.AdjustToMinimumContentsLengthWithIcon)
        self.model_box.setMinimumContentsLength(8)
        self.camera_id = QLineEdit("camera")
        self.camera_id.setMinimumWidth(self.camera_id.fontMetrics().horizontalAdvance("camera_01") + 16)
        row = QHBoxLayout()
        row.addWidget(QLabel("Distortion"))
        row.addWidget(self.model_box, 1)
        row.addWidget(QLabel("Camera id"))
        row.addWidget(self.camera_id, 1)
        sv.addLayout(row)
        row = QHBoxLayout()
        self.solve_btn = QPushButton("Solve")
        self.solve_btn.clicked.connect(self.solve)
        self.cancel_btn = QPushButton("Cancel")
        self.cancel_btn.setEnabled(False)
        self.cancel_btn.clicked.connect(self.cancel)
        self.outlier_btn = QPushButton("Remove outliers and re-solve")
        self.outlier_btn.setEnabled(False)
        self.outlier_btn.clicked.connect(self.remove_outliers)
        row.addWidget(self.solve_btn, 1)
        row.addWidget(self.outlier_btn, 2)
        sv.addLayout(row)
        self.progress = QProgressBar()
        self.progress.setRange(0, 1000)
        self.progress.setTextVisible(True)
        self.progress.setFormat("")
        row = QHBoxLayout()
        row.addWidget(self.progress, 1)
        row.addWidget(self.cancel_btn)
        sv.addLayout(row)
        row = QHBoxLayout()
        self.save_btn = QPushButton("Save")
        self.save_btn.setEnabled(False)
        self.save_btn.clicked.connect(self._ask_save)
        self.verify_btn = QPushButton("Verify...")
        self.verify_btn.setToolTip("Error of the current (or a chosen) camera calibration on the captured views, without re-solving")
        self.verify_btn.clicked.connect(self._ask_verify)
        row.addWidget(self.save_btn)
        row.addWidget(self.verify_btn)
        sv.addLayout(row)
        col.addWidget(grp)
        col.addStretch(1)
        column.setMinimumWidth(380)
        split.addWidget(column)
        self.target_label.setMinimumWidth(10)
        # the result text (RMS, held-out error, the standard-deviation table, warnings) is on the
        # Result tab beside the chart, where it has the width to be read in full
        self.result_label = QLabel("No solution yet.")
        self.result_label.setObjectName("cameraResult")
        self.result_label.setWordWrap(True)
        self.result_label.setTextInteractionFlags(Qt.TextInteractionFlag.TextSelectableByMouse)
        self.result_label.setAlignment(Qt.AlignmentFlag.AlignTop | Qt.AlignmentFlag.AlignLeft)
        self.result_label.setContentsMargins(4, 2, 4, 2)
        self.result_scroll = QScrollArea()
        self.result_scroll.setWidgetResizable(True)
        self.result_scroll.setHorizontalScrollBarPolicy(Qt.ScrollBarPolicy.ScrollBarAlwaysOff)
        self.result_scroll.setFrameShape(QFrame.Shape.NoFrame)
        self.result_scroll.setWidget(self.result_label)
        self.result_scroll.setMinimumHeight(3 * self.result_label.fontMetrics().lineSpacing())
        # page messages under the tabs, full width (long file names wrap less there)
        self.status = QLabel()
        self.status.setObjectName("cameraStatus")
        self.status.setWordWrap(True)
        self.status.setTextInteractionFlags(Qt.TextInteractionFlag.TextSelectableByMouse)

        # ---- right: live view | result
        self.tabs = QTabWidget()
        live = QWidget()
        ll = QVBoxLayout(live)
        ll.setContentsMargins(0, 0, 0, 0)
        ll.setSpacing(2)
        # the live guidance ("Hold the board still", "No board in view: ...") as a word-wrapped line
        # above the image: an overlay drawn on the image would be cut off at the image's edge
        self.live_banner = QLabel("")
        self.live_banner.setObjectName("liveBanner")
        self.live_banner.setWordWrap(True)
        bf = QFont(self.font())
        bf.setBold(True)
        bf.setPointSize(bf.pointSize() + 1)
        self.live_banner.setFont(bf)
        self.live_banner.setMinimumHeight(int(2.2 * QFontMetrics(bf).lineSpacing()))
        self.live_banner.setAlignment(Qt.AlignmentFlag.AlignLeft | Qt.AlignmentFlag.AlignVCenter)
        self.live_banner.setContentsMargins(8, 2, 8, 2)
        ll.addWidget(self.live_banner)
        self.live_view = ImageView(placeholder="No live image: choose 'Simulated board' or a camera source")
        ll.addWidget(self.live_view, 1)
        self.tabs.addTab(live, "Live")
        res = QWidget()
        rl = QVBoxLayout(res)
        rsplit = QSplitter(Qt.Orientation.Vertical)
        self.result_split = rsplit
        rsplit.addWidget(self.result_scroll)
        self.chart = ViewErrorChart()
        self.chart.bar_clicked.connect(self.show_view)
        rsplit.addWidget(self.chart)
        holder = QWidget()
        hl = QVBoxLayout(holder)
        hl.setContentsMargins(0, 0, 0, 0)
        row = QHBoxLayout()
        self.view_caption = QLabel("Click a bar to see that view with its residual vectors.")
        self.undistort_box = QCheckBox("Undistorted")
        self.undistort_box.toggled.connect(lambda _: self._refresh_view())
        row.addWidget(self.view_caption, 1)
        row.addWidget(self.undistort_box)
        hl.addLayout(row)
        self.result_view = ImageView(placeholder="Solve, then click a bar")
        hl.addWidget(self.result_view, 1)
        rsplit.addWidget(holder)
        rsplit.setSizes([60, 200, 500])
        rsplit.setChildrenCollapsible(False)
        rl.addWidget(rsplit)
        self.tabs.addTab(res, "Result")
        right = QWidget()
        rcol = QVBoxLayout(right)
        rcol.setContentsMargins(0, 0, 0, 0)
        rcol.addWidget(self.tabs, 1)
        rcol.addWidget(self.status)
        split.addWidget(right)
        split.setStretchFactor(0, 0)
        split.setStretchFactor(1, 1)
        split.setSizes([400, 900])

    # ---------------------------------------------------------------- target
    def _set_target(self, spec: Any) -> None:
        self.spec = spec
        i = self.target_box.findData(spec.name) if spec.name else -1
        if i < 0:
            self.target_box.insertItem(self.target_box.count() - 1, spec.name or "custom", spec.name or "custom")
            self.targets[spec.name or "custom"] = spec
            i = self.target_box.count() - 2
        self.target_box.setCurrentIndex(i)
        self.target_label.setText(spec.label())
        self.clear_views()

    def _on_target_picked(self, index: int) -> None:
        data = self.target_box.itemData(index)
        if data == "__file__":
            from calibration_targets.spec import TargetSpec

            path, _ = QFileDialog.getOpenFileName(self, "Target definition", "", "Target definition (*.json)")
            if not path:
                self._set_target(self.spec)
                return
            try:
                spec = TargetSpec.load(path)
            except Exception as exc:  # noqa: BLE001 - show any load failure
                self.status.setText(str(exc))
                self._set_target(self.spec)
                return
            self._set_target(spec)
        elif data in self.targets:
            self._set_target(self.targets[data])

    def set_target_name(self, name: str) -> None:
        self._set_target(self.targets[name])

    def use_simulated_board(self) -> None:
        scene, target = SIM_SCENES.get(self.spec.kind, SIM_SCENES["chessboard"])
        if self.spec.name != target and target in self.targets:
            self._set_target(self.targets[target])
        self.tabs.setCurrentIndex(0)
        self.context.request_source(f"sim:{scene}")
        self.status.setText(f"Showing the simulated hand-held {self.spec.kind} (sim:{scene}).")

    def _print_target(self) -> None:
        from calibration_targets.render import page_advice, page_size_mm, render_target

        path, _ = QFileDialog.getSaveFileName(self, "Save the printable target", f"{self.spec.name or 'target'}.pdf",
                                              "PDF (*.pdf);;SVG (*.svg)")
        if path:
            try:
                render_target(self.spec, path)
                advice = page_advice(page_size_mm(self.spec))
                warn = f" Warning: {advice.warning()}" if advice.warning() else ""
                self.status.setText(f"Wrote {path}: {advice.summary()} Print at 100 % (no 'fit to page') and check "
                                    f"the 100 mm bar.{warn}")
            except Exception as exc:  # noqa: BLE001
                self.status.setText(str(exc))

    # ---------------------------------------------------------------- live
    def _ensure_coverage(self, size: tuple[int, int]) -> bool:
        from core.calib.coverage import AutoCapture, CoverageMap
        from core.errors import WeldscopeError

        if self.coverage is None or self.coverage.image_size != size:
            if self.views:
                return False  # views of another size are held: do not mix
            try:
                cam = self.context.load_camera() if hasattr(self.context, "load_camera") else None
            except WeldscopeError as exc:   # a damaged current calibration: say so, map coverage without it
                cam = None
                self._coverage_note = f"The current camera calibration is not used for the tilt map: {exc}"
                self.status.setText(self._coverage_note)
            else:
                self._coverage_note = ""
            K = cam.K if cam is not None and cam.size == size else None
            dist = cam.dist if K is not None else None
            self.coverage = CoverageMap(size, K=K, dist=dist)
            self.autocap = AutoCapture(self.coverage)
        return True

    def _on_frame(self, frame: Any) -> None:
        if not self.isVisible() or frame is None or getattr(frame, "image", None) is None:
            return
        self._last_frame = frame
        self.live_view.set_image(frame.image)
        if self._live_task is not None and self._live_task.running:
            self._pending_frame = frame
            return
        self._start_live(frame)

    def _start_live(self, frame: Any) -> None:
        self._pending_frame = None
        self._live_task = run_task(self, detect_live, frame.image, self.spec,
                                   on_done=lambda det, fr=frame: self._on_live(fr, det),
                                   on_error=lambda exc, tb: None)

    def set_live_message(self, text: str, colour: str = "#ffffff") -> None:
        """The live guidance line above the image (word-wrapped, never cut off)."""
        self.live_banner.setText(text)
        self.live_banner.setToolTip(text)
        self.live_banner.setStyleSheet(f"QLabel#liveBanner {{ color: {colour}; }}")

    def _on_live(self, frame: Any, det: Any) -> None:
        from widgets.image_view import Points

        self._live_det = det
        self._n_live += 1
        size = (frame.image.shape[1], frame.image.shape[0])
        if not self._ensure_coverage(size):
            self.live_view.set_overlays([])
            self.set_live_message(f"The live image is {size[0]}x{size[1]} px but the captured views are "
                                  f"{self._image_size[0]}x{self._image_size[1]} px: Clear the views or switch "
                                  "back to that camera.", "#ff5252")
        else:
            over = []
            if det.found:
                over.append(Points(det.image_points, "#00e676", 5))
                self.coverage_map.set_live_outline(det.image_points)
                decision = self.autocap.update(det.image_points, det.object_points, float(frame.t_s))
            else:
                self.coverage_map.set_live_outline(None)
                decision = self.autocap.update(None, None, float(frame.t_s))
                src = str(getattr(self.context, "source_spec", ""))
                if src.startswith("sim") and "board" not in src and not self.views:
                    decision.message = "No board in view: press 'Simulated board' for the simulated hand-held board."
            colour = {"capture": "#00e676", "captured": "#00e676", "settling": "#ffd54f",
                      "redundant": "#ffb74d"}.get(decision.state, "#ff8a80")
            self.set_live_message(decision.message, colour)
            self.live_view.set_overlays(over)
            if decision.capture and self.auto_box.isChecked():
                self._capture_frame(frame, auto=True)
        nxt = self._pending_frame
        if nxt is not None and self.isVisible():
            self._start_live(nxt)

    # ---------------------------------------------------------------- views
    def capture_now(self) -> None:
        if self._last_frame is None:
            self.status.setText("No live image to capture: start a source, or use Load folder.")
            return
        self._capture_frame(self._last_frame, auto=False)

    def _capture_frame(self, frame: Any, auto: bool) -> None:
        if self._cap_task is not None and self._cap_task.running:
            return
        name = f"live #{frame.index}"
        image = frame.image.copy()
        self._cap_task = run_task(self, detect_capture, image, self.spec, name,
                                  on_done=lambda det: self.add_view(name, image, det, "auto" if auto else "button"),
                                  on_error=self._on_error)

    def add_view(self, name: str, image: np.ndarray, det: Any, source: str = "") -> bool:
        """Add a captured/loaded view (public for tests and scripts); False when refused."""
        size = (image.shape[1], image.shape[0])
        if not det.found:
            self.status.setText(f"{name}: not used: {det.message}")
            return False
        if self._image_size is not None and size != self._image_size:
            self.status.setText(f"{name} is {size[0]}x{size[1]} px but the other views are "
                                f"{self._image_size[0]}x{self._image_size[1]} px: not added.")
            return False
        self._image_size = size
        self._ensure_coverage(size)
        taken = {v["name"] for v in self.views}
        base, k = name, 2
        while name in taken:
            name, k = f"{base} ({k})", k + 1
        det.name = name
        self.views.append({"name": name, "image": image, "det": det, "source": source})
        self.coverage.add_view(det.image_points, det.object_points, det.point_ids)
        item = QListWidgetItem(f"{len(self.views):2d}  {name}  ({det.n_points} points)")
        self.view_list.addItem(item)
        self._invalidate()
        self._refresh_coverage()
        self.status.setText(f"Captured {name} ({det.n_points} points)." +
                            (f" {self._coverage_note}" if getattr(self, "_coverage_note", "") else ""))
        return True

    def clear_views(self) -> None:
        self.views.clear()
        self.view_list.clear()
        self._image_size = None
        self.coverage = None
        self.autocap = None
        self._invalidate()
        self._clear_result_display("No solution yet.")
        self.coverage_map.set_coverage(np.zeros((10, 12), int), (1280, 1024), {}, [])
        self.hint.setText("Hold the board in front of the camera so that the whole board is visible.")
        self.hint2.setText("")

    def _invalidate(self) -> None:
        """The views changed: the solve / verification no longer describes them (and is not shown)."""
        shown = self.result is not None or self.verify_result is not None
        self.result = None
        self.verify_result = None
        self.save_btn.setEnabled(False)
        self.outlier_btn.setEnabled(False)
        if shown:
            self._clear_result_display("The views changed since the last solve: Solve (or Verify) again.")

    def _clear_result_display(self, text: str) -> None:
        """Empty the Result tab (text, chart, view): nothing there may describe other views."""
        self._shown_view = None
        self.result_label.setText(text)
        self.chart.set_errors([], [], [])
        self.result_view.clear()
        self.view_caption.setText("Click a bar to see that view with its residual vectors.")

    def _refresh_coverage(self) -> None:
        if self.coverage is None:
            return
        self.coverage_map.set_coverage(self.coverage.counts, self.coverage.image_size, self.coverage.tilt_bins(),
                                       [(v.tilt_x_deg, v.tilt_y_deg) for v in self.coverage.views])
        hints = self.coverage.hints()
        self.hint.setText(hints[0])
        self.hint2.setText("\n".join(hints[1:4]))

    def _ask_folder(self) -> None:
        start = self.context.settings.get("last_folder", "") if hasattr(self.context, "settings") else ""
        folder = QFileDialog.getExistingDirectory(self, "Folder of calibration images", start)
        if folder:
            if hasattr(self.context, "settings"):
                self.context.settings.set("last_folder", folder)
            self.load_folder(folder)

    def load_folder(self, folder: str | Path) -> None:
        self._run(load_folder, str(folder), self.spec, on_done=self._on_folder, what=f"loading {folder}")

    def _on_folder(self, items: list) -> None:
        failed = []
        for name, img, det in items:
            if not self.add_view(name, img, det, "folder"):
                failed.append(f"{name} ({det.message})" if not det.found else name)
        msg = f"Loaded {len(items) - len(failed)} of {len(items)} images."
        if failed:
            msg += " Not used: " + "; ".join(failed[:6]) + (" ..." if len(failed) > 6 else "")
        self.status.setText(msg)

    def _on_list_row(self, row: int) -> None:
        if 0 <= row < len(self.views):
            self.show_view(row)

    # ---------------------------------------------------------------- workers
    def _busy(self, busy: bool, what: str = "") -> None:
        for w in (self.solve_btn, self.folder_btn, self.verify_btn, self.capture_btn, self.clear_btn, self.target_box):
            w.setEnabled(not busy)
        self.cancel_btn.setEnabled(busy)
        if busy:
            self.progress.setValue(0)
            self.progress.setFormat(what)
        else:
            self.outlier_btn.setEnabled(self.result is not None and bool(self.result.rejected or self._outlier_names()))
            self.save_btn.setEnabled(self.result is not None)

    def _run(self, fn, *args, on_done, what: str) -> None:
        if self._task is not None and self._task.running:
            return
        self._busy(True, what)
        self._task = run_task(self, fn, *args, on_done=lambda r: (self._done_task(), on_done(r), self._busy(False)),
                              on_error=self._on_error, on_progress=self._on_progress)

    def _done_task(self) -> None:
        self.progress.setValue(1000)
        self.progress.setFormat("done")

    def _on_progress(self, f: float, text: str) -> None:
        self.progress.setValue(int(f * 1000))
        self.progress.setFormat(text[:60])

    def _on_error(self, exc: BaseException, tb: str) -> None:
        from core.errors import WeldscopeError

        self._busy(False)
        self.progress.setFormat("")
        self.status.setText(str(exc) if isinstance(exc, WeldscopeError) else f"Unexpected error: {exc!r}")

    def cancel(self) -> None:
        if self._task is not None and self._task.running:
            self._task.cancel()
            self.status.setText("Cancelling...")

    # ---------------------------------------------------------------- solve
    def solve(self) -> None:
        if not self.views:
            self.status.setText("No views yet: capture views of the board or load a folder.")
            return
        dets = [v["det"] for v in self.views]
        self._run(functools.partial(solve, target=self.spec), dets, self.model_box.currentData(), self.camera_id.text().strip() or "camera",
                  on_done=self._on_solved, what=f"solving {len(dets)} views")

    def _outlier_names(self) -> list[str]:
        if self.result is None:
            return []
        from core.calib.intrinsics import _outlier_threshold

        used = self.result.used
        if len(used) < 4:
            return []
        thr = _outlier_threshold(np.array([v.rms_px for v in used]), 0.1)
        return [v.name for v in self.result.views if (not v.used) or v.rms_px > thr]

    def _on_solved(self, res: Any) -> None:
        self.result = res
        self.verify_result = None
        hold = f"{res.holdout_rms_px:.3f} px ({res.holdout_folds}-fold)" if res.holdout_rms_px is not None else "n/a (fewer than 6 views)"
        warn = "".join(f"<li>{w}</li>" for w in res.warnings)
        rej = "".join(f"<li>{v.name}: {v.reason}</li>" for v in res.rejected)
        self.result_label.setText(
            f"<b>RMS {res.rms_px:.3f} px</b> on {len(res.used)} views &nbsp; held-out: {hold}<br>"
            f"model {res.model}; coverage {res.coverage_fraction:.0%}; largest tilt {res.max_tilt_deg:.0f} deg"
            + self._std_table(res)
            + (f"Rejected:<ul>{rej}</ul>" if rej else "") + (f"<ul>{warn}</ul>" if warn else ""))
        self._show_chart([(v.name, v.rms_px, v.used) for v in self._ordered_views(res)],
                         np.mean(res.per_view_rms_px))
        for i, v in enumerate(self._ordered_views(res)):
            item = self.view_list.item(i)
            if item is not None:
                item.setText(f"{i + 1:2d}  {v.name}  {v.rms_px:.3f} px" + ("" if v.used else "  (rejected)"))
        self.tabs.setCurrentIndex(1)
        self._fit_result_text()
        if self.views:
            self.show_view(int(np.argmax([v.rms_px if np.isfinite(v.rms_px) else 0 for v in self._ordered_views(res)])))
        self.status.setText(f"Solved: RMS {res.rms_px:.3f} px. Save to make it the current camera calibration.")

    def _std_table(self, res: Any) -> str:
        """The solved parameters and their 1-sigma standard deviations, as a table with one
        column per parameter: camera matrix (fx, fy, cx, cy in px) first, then distortion."""
        sd = res.std_intrinsics
        params = [(n, val) for n, val in self._params(res) if n in sd]
        groups = [[p for p in params if p[0] in ("fx", "fy", "cx", "cy")],
                  [p for p in params if p[0] not in ("fx", "fy", "cx", "cy")]]
        td = "<td align='right' style='padding: 1px 8px 1px 8px'>"
        rows = []
        for title, g in zip(("camera matrix (px)", "distortion"), groups):
            if not g:
                continue
            rows.append(f"<tr><td><i>{title}</i></td>" + "".join(f"{td}<b>{n}</b></td>" for n, _ in g) + "</tr>")
            rows.append("<tr><td>value</td>" + "".join(f"{td}{val:.5g}</td>" for _, val in g) + "</tr>")
            rows.append("<tr><td>&plusmn; 1 sigma</td>" + "".join(f"{td}&plusmn; {sd[n]:.2g}</td>" for n, _ in g) + "</tr>")
        return "<table cellspacing='0' style='margin-top: 4px'>" + "".join(rows) + "</table>"

    def _fit_result_text(self) -> None:
        """Give the result text on the Result tab the height it needs (at most half the tab),
        now and once the layout has settled."""
        from PySide6.QtCore import QTimer

        def fit() -> None:
            sizes = self.result_split.sizes()
            total = sum(sizes)
            if total <= 0:
                return
            w = self.result_scroll.viewport().width()
            need = self.result_label.heightForWidth(w) + 2 * self.result_scroll.frameWidth() + 2
            top = int(min(max(need, self.result_scroll.minimumHeight()), 0.5 * total))
            rest = total - top
            chart = int(rest * sizes[1] / max(sizes[1] + sizes[2], 1))
            self.result_split.setSizes([top, chart, rest - chart])

        fit()
        QTimer.singleShot(0, self, fit)   # bound to the page: dropped if the page is gone

    @staticmethod
    def _params(res: Any) -> list[tuple[str, float]]:
        K, d = res.camera.K, res.camera.dist
        names = ["fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6"]
        vals = [K[0, 0], K[1, 1], K[0, 2], K[1, 2]] + list(d)
        return list(zip(names, vals))

    def _ordered_views(self, res: Any) -> list:
        """The result's ViewResults in the page's view order."""
        by_name = {v.name: v for v in res.views}
        return [by_name[v["name"]] for v in self.views if v["name"] in by_name]

    def _show_chart(self, rows: list, mean: float) -> None:
        names = [r[0] for r in rows]
        errs = [r[1] for r in rows]
        used = [r[2] for r in rows]
        limit = None
        if self.result is not None and len(self.result.used) >= 4:
            from core.calib.intrinsics import _outlier_threshold

            limit = _outlier_threshold(np.array(self.result.per_view_rms_px), 0.1)
        self.chart.set_errors(names, errs, used, limit_px=limit, mean_px=mean)

    def remove_outliers(self) -> None:
        names = set(self._outlier_names())
        if not names:
            self.status.setText("No outlier views to remove.")
            return
        keep = [v for v in self.views if v["name"] not in names]
        self.clear_views_keep(keep)
        self.status.setText(f"Removed {len(names)} outlier view(s): {', '.join(sorted(names))}. Re-solving...")
        self.solve()

    def clear_views_keep(self, keep: list[dict]) -> None:
        self.clear_views()
        for v in keep:
            self.add_view(v["name"], v["image"], v["det"], v["source"])

    # ---------------------------------------------------------------- view display
    def show_view(self, index: int) -> None:
        if not 0 <= index < len(self.views):
            return
        self._shown_view = index
        self.chart.select(index)
        self._refresh_view()

    def _refresh_view(self) -> None:
        import cv2

        from widgets.image_view import Points, Polyline, Text

        i = self._shown_view
        if i is None or i >= len(self.views):
            return
        v = self.views[i]
        det = v["det"]
        source = self.verify_result if self.verify_result is not None else self.result
        vr = None
        if source is not None:
            vr = next((x for x in source.views if x.name == v["name"]), None)
        if self.undistort_box.isChecked() and self.result is not None:
            cam = self.result.camera
            img = cv2.undistort(v["image"], cam.K, cam.dist)
            pts = cv2.undistortPoints(det.image_points.reshape(-1, 1, 2), cam.K, cam.dist, P=cam.K).reshape(-1, 2)
            self.result_view.set_image(img)
            self.result_view.set_overlays([Points(pts, "#00e676", 4), Text(10, 10, "undistorted", "#ffffff", 12)])
            self.view_caption.setText(f"{v['name']}: undistorted with the solved camera (straight edges stay straight)")
            return
        self.result_view.set_image(v["image"])
        over = [Points(det.image_points, "#00e676", 4)]
        if vr is not None and len(vr.residuals_px):
            r = vr.residuals_px
            gain = 20.0 / max(float(np.linalg.norm(r, axis=1).max()), 1e-6)
            seg = np.full((3 * len(r), 2), np.nan)
            seg[0::3] = vr.image_points
            seg[1::3] = vr.image_points + gain * r
            over.append(Polyline(seg, "#ff5252", 2))
            over.append(Text(10, 10, f"residuals x{gain:.0f}", "#ffffff", 12))   # name and RMS: in the caption
            self.view_caption.setText(f"{v['name']}: {vr.rms_px:.3f} px RMS" + ("" if vr.used else f" - {vr.reason}"))
        else:
            self.view_caption.setText(v["name"])
        self.result_view.set_overlays(over)

    # ---------------------------------------------------------------- save / verify
    def default_path(self) -> Path:
        return Path(self.context.data_dir) / "camera.json"

    def _ask_save(self) -> None:
        path, _ = QFileDialog.getSaveFileName(self, "Save the camera calibration", str(self.default_path()), "JSON (*.json)")
        if path:
            self.save(path)

    def save(self, path: str | Path | None = None) -> Path | None:
        """Write the calibration atomically and make it the current camera calibration."""
        from core.calib.camera_file import camera_calibration_dict, save_camera_calibration
        from core.errors import WeldscopeError

        if self.result is None:
            self.status.setText("Solve first.")
            return None
        p = Path(path) if path else self.default_path()
        doc = camera_calibration_dict(self.result, self.spec.to_dict(), camera_id=self.camera_id.text().strip() or None,
                                      inputs={"views": [v["name"] for v in self.views],
                                              "source": getattr(self.context, "source_spec", "")})
        try:
            save_camera_calibration(p, doc)
        except (WeldscopeError, OSError) as exc:
            self.status.setText(f"Not saved: {exc}")
            return None
        self.saved_path = p
        self.context.set_calibration(KEY, p)
        self.status.setText(f"Saved {p} and made it the current camera calibration.")
        return p

    def _ask_verify(self) -> None:
        path = self.context.calibration_path(KEY)
        if path is None:
            f, _ = QFileDialog.getOpenFileName(self, "Camera calibration to verify", str(self.context.data_dir), "JSON (*.json)")
            if not f:
                return
            path = Path(f)
        self.verify_file(path)

    def verify_file(self, path: str | Path) -> None:
        """Report the error of the calibration in ``path`` on the current views (no re-solve)."""
        from core.calib.camera_file import load_camera_calibration
        from core.errors import WeldscopeError

        if not self.views:
            self.status.setText("Capture or load new views of the board first, then Verify.")
            return
        try:
            cal = load_camera_calibration(path, expected_size=self._image_size)
        except WeldscopeError as exc:
            self.status.setText(str(exc))
            return
        dets = [v["det"] for v in self.views]
        self._run(verify, cal.camera, dets, on_done=lambda r, c=cal, p=path: self._on_verified(r, c, p),
                  what="verifying")

    def _on_verified(self, res: Any, cal: Any, path: Any) -> None:
        self.verify_result = res
        verdict = "fits" if res.rms_px <= 2 * cal.rms_px + 0.2 else "does NOT fit (recalibrate: focus or zoom may have changed)"
        self.result_label.setText(
            f"<b>Verify {Path(path).name}: RMS {res.rms_px:.3f} px</b> on {res.n_views - res.n_failed} new views "
            f"(its own solve: {cal.rms_px:.3f} px) - the calibration {verdict}. Intrinsics were not re-solved.")
        by = {v.name: v for v in res.views}
        self._show_chart([(v["name"], by[v["name"]].rms_px, by[v["name"]].used) for v in self.views if v["name"] in by],
                         res.rms_px)
        self.tabs.setCurrentIndex(1)
        self._fit_result_text()
        # the image shows a verified view with its residuals (never a view of an earlier solve)
        shown = [i for i, v in enumerate(self.views) if v["name"] in by]
        first = next((i for i in shown if by[self.views[i]["name"]].used), shown[0] if shown else None)
        if first is not None:
            self.show_view(first)
        else:
            self._shown_view = None
            self.result_view.clear()
            self.view_caption.setText("No view could be verified.")
        self.status.setText(f"Verified {path}: {res.rms_px:.3f} px.")

    # ---------------------------------------------------------------- lifecycle
    def resizeEvent(self, event) -> None:  # noqa: N802 - Qt API
        super().resizeEvent(event)
        if hasattr(self, "result_split"):
            self._fit_result_text()   # the result text keeps the height it needs

    def closeEvent(self, event) -> None:  # noqa: N802 - Qt API
        for t in (self._task, self._live_task, self._cap_task):
            if t is not None and t.running:
                t.stop(3000)
        super().closeEvent(event)


STEP = CalibrationStep(
    key=KEY,
    title="Camera",
    order=10,
    factory=lambda context: CameraStepPage(context),
    description="Camera intrinsics (Zhang's method) from a chessboard, ChArUco board or circle grid.",
)

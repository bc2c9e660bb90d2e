"""Calibrate > Hand-eye: where the sensor sits on the robot flange, and the laser line behind the torch.

The technician fixes the board in the cell, jogs the robot through the requested poses and, at
each, captures the board image and the flange pose: read from the controller over the serial
pose protocol (``core.calib.pose_source``), typed in, taken from the frame's metadata, or
imported from a CSV + image folder. The pose-diversity meter says which move is still missing.
Solve runs every method in a worker and shows their results side by side with the chosen best;
the 3-D view draws the robot base, the flange poses, the camera frustums and the board. The last
tab measures where the laser line lies behind the torch tip (paper 000, section IV.B). Save
writes the versioned hand-eye JSON and marks the step done.

With the simulated source ("sim..." or the "Simulated robot cell" image source) the page drives
its own ``core.sim.hand_eye_scene`` robot: selecting a requested pose jogs the virtual robot
there, and its virtual controller answers the pose requests.

The plumbing shared with the other board-pose page (tasks, camera resolution, 3-D view, save) is
in ``app.calibrate.pose_capture_page.PoseCapturePage``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from PySide6.QtCore import Qt
from PySide6.QtGui import QColor, QFont
from PySide6.QtWidgets import (QAbstractItemView, QComboBox, QDoubleSpinBox, QFileDialog, QFormLayout, QFrame,
                               QGroupBox, QHBoxLayout, QHeaderView, QLabel, QLineEdit, QMessageBox, QProgressBar,
                               QPushButton, QScrollArea, QSizePolicy, QSplitter, QTableWidget, QTableWidgetItem,
                               QTabWidget, QVBoxLayout, QWidget)

from app.calibrate.pose_capture_page import PoseCapturePage
from app.registry import CalibrationStep
from app.workers import run_task
from core.calib import pose_diversity as pdv
from core.calib.robot_poses import FORMAT_COLUMNS, POSE_FORMATS, format_pose, pose_to_T
from widgets.image_view import ImageView, Points, Polyline, Text
from widgets.pose_diversity_meter import PoseDiversityMeter

IMAGE_SOURCES = ("Simulated robot cell", "Live source")
POSE_SOURCES = ("Simulated controller", "Robot controller (serial)", "Typed in", "Frame metadata")
#: Long names of the sources, for tooltips and messages.
POSE_SOURCE_TEXT = ("the simulated robot controller (POSE? over the pose protocol)",
                    "the robot controller over the serial pose protocol (POSE?)", "the pose typed in below",
                    "the robot pose in the live frame's metadata")
LEFT_W, RIGHT_W = 345, 340  #: side panel widths (px); the centre (image / 3-D / laser) gets the rest
TRAVEL_DIRS = {"tool +X": (1.0, 0.0, 0.0), "tool -X": (-1.0, 0.0, 0.0), "tool +Y": (0.0, 1.0, 0.0), "tool -Y": (0.0, -1.0, 0.0)}
DEFAULT_TARGET = "chessboard_9x6_7mm"


@dataclass(eq=False)
class Capture:
    """One captured view: image, flange pose as reported, detection, and the request it answers."""

    image: np.ndarray
    T_base_flange: np.ndarray
    detection: Any
    request: int | None
    name: str
    pose_source: str
    truth: dict | None = None


# ----------------------------------------------------------------------------- worker functions
def _sim_capture(scene, k: int, fmt: str, use_controller: bool, spec) -> tuple:
    """Worker: jog the virtual robot to request k, render, read the pose, detect the board."""
    from core.calib.detect import detect_target
    from core.calib.pose_source import query_pose

    fr = scene.capture(k)
    T = query_pose(scene.controller.stream(), fmt, where="simulated controller") if use_controller else None
    det = detect_target(fr.image, spec, name=f"pose {k + 1}")
    return fr, T, det


def _detect(image: np.ndarray, spec, name: str):
    from core.calib.detect import detect_target

    return detect_target(image, spec, name=name, diagnose=True)


def _read_serial_pose(port: str, baud: int, fmt: str) -> np.ndarray:
    from core.calib.pose_source import SerialPoseSource

    with SerialPoseSource(port, baud, fmt) as src:
        return src.read_pose()


def _torch_offset_task(image: np.ndarray, camera, T_flange_cam, T_flange_tcp, travel, plate_mm, speed):
    from core.calib.torch_offset import measure_torch_offset
    from core.laser.stripe import extract_stripe

    pts = extract_stripe(image).good()
    return pts.uv, measure_torch_offset(pts.uv, camera, T_flange_cam, T_flange_tcp, travel, plate_mm, speed)


# ----------------------------------------------------------------------------- page
class HandEyePage(PoseCapturePage):
    """The hand-eye wizard page (see the module docstring)."""

    calibration_kind = "hand_eye"
    status_error_style = "QLabel { color: #e0483b; font-weight: 600; }"
    status_to_main_window = True

    def __init__(self, context: Any, parent: QWidget | None = None, sim_supersample: int = 2) -> None:
        super().__init__(context, parent)
        self.setObjectName("handEyePage")
        self.sim_supersample = sim_supersample
        self.requests = pdv.plan_requests(12)
        self.captures: list[Capture] = []
        self.result = None
        self.torch_result = None
        self._preview_pending: int | None = None
        self.imported_from: str | None = None  #: pose file of an imported session (the table then lists its rows)
        self._build()
        self._load_target()
        self.image_source.setCurrentIndex(0 if self._starts_on_sim() else 1)
        self._on_image_source()
        self._connect_context()
        self._refresh()
        self.request_table.selectRow(0)

    # ------------------------------------------------------------------ UI
    def _build(self) -> None:
        root = QHBoxLayout(self)
        root.setContentsMargins(4, 4, 4, 4)
        split = QSplitter(Qt.Orientation.Horizontal)
        root.addWidget(split)

        # ---- left: settings, requests, capture
        left = QWidget()
        ll = QVBoxLayout(left)
        ll.setContentsMargins(0, 0, 4, 0)
        settings = QGroupBox("Setup")
        form = QFormLayout(settings)
        self.setup_combo = QComboBox()
        self.setup_combo.addItems(["eye-in-hand", "eye-to-hand"])
        self.setup_combo.setToolTip("eye-in-hand: sensor on the flange, board fixed in the cell.\n"
                                    "eye-to-hand: camera fixed in the cell, board held by the robot.")
        form.addRow("Setup", self.setup_combo)
        self.format_combo = QComboBox()
        self.format_combo.addItems(POSE_FORMATS)
        self.format_combo.setCurrentText("kuka-abc")
        self.format_combo.currentTextChanged.connect(self._on_format)
        form.addRow("Pose format", self.format_combo)
        self.target_combo = QComboBox()
        self._fill_targets()
        self.target_combo.currentTextChanged.connect(self._load_target)
        form.addRow("Board", self.target_combo)
        self.image_source = QComboBox()
        self.image_source.addItems(IMAGE_SOURCES)
        self.image_source.currentIndexChanged.connect(self._on_image_source)
        form.addRow("Images", self.image_source)
        self.pose_source = QComboBox()
        self.pose_source.addItems(POSE_SOURCES)
        for i, t in enumerate(POSE_SOURCE_TEXT):
            self.pose_source.setItemData(i, "Flange pose from " + t, Qt.ItemDataRole.ToolTipRole)
        self.pose_source.setToolTip("Where the flange pose of each capture comes from")
        self.pose_source.currentIndexChanged.connect(self._on_pose_source)
        form.addRow("Flange pose", self.pose_source)
        self.port_edit = QLineEdit(str(self._setting("serial_port", "")) or "/dev/ttyUSB0")
        self.port_edit.setToolTip("Serial port of the controller program that answers POSE? (docs/hand-eye.md)")
        self.baud_edit = QLineEdit(str(self._setting("serial_baud", 115200)))
        prow = QHBoxLayout()
        prow.addWidget(self.port_edit, 2)
        prow.addWidget(self.baud_edit, 1)
        self.port_row = QWidget()
        self.port_row.setLayout(prow)
        prow.setContentsMargins(0, 0, 0, 0)
        form.addRow("Port / baud", self.port_row)
        self._settings_form = form
        self.typed_edit = QLineEdit()
        self.typed_edit.setObjectName("typedPose")
        form.addRow("Typed pose", self.typed_edit)
        self._typed_fmt = "kuka-abc"  # the format the typed / TCP text is written in (converted on change)
        for combo in (self.setup_combo, self.format_combo, self.target_combo, self.image_source, self.pose_source):
            combo.setSizeAdjustPolicy(QComboBox.SizeAdjustPolicy.AdjustToMinimumContentsLengthWithIcon)
            combo.setMinimumContentsLength(12)
            combo.setSizePolicy(QSizePolicy.Policy.Expanding, QSizePolicy.Policy.Fixed)
        self.camera_info = QLabel()
        self.camera_info.setObjectName("pageSubtitle")
        self.camera_info.setWordWrap(True)
        form.addRow(self.camera_info)
        ll.addWidget(settings)

        reqbox = QGroupBox("Requested poses")
        self.request_box = reqbox
        rl = QVBoxLayout(reqbox)
        self.request_table = QTableWidget(0, 3)
        self.request_table.setHorizontalHeaderLabels(["#", "Move", "Status"])
        self.request_table.verticalHeader().setVisible(False)
        self.request_table.setSelectionBehavior(QAbstractItemView.SelectionBehavior.SelectRows)
        self.request_table.setSelectionMode(QAbstractItemView.SelectionMode.SingleSelection)
        self.request_table.setEditTriggers(QAbstractItemView.EditTrigger.NoEditTriggers)
        hh = self.request_table.horizontalHeader()
        hh.setSectionResizeMode(0, QHeaderView.ResizeMode.ResizeToContents)
        hh.setSectionResizeMode(1, QHeaderView.ResizeMode.Stretch)
        hh.setSectionResizeMode(2, QHeaderView.ResizeMode.ResizeToContents)
        self.request_table.setWordWrap(True)
        self.request_table.itemSelectionChanged.connect(self._on_request_selected)
        rl.addWidget(self.request_table, 1)
        self.request_text = QLabel()
        self.request_text.setWordWrap(True)
        self.request_text.setObjectName("pageSubtitle")
        rl.addWidget(self.request_text)
        self.capture_button = QPushButton("Capture")
        self.capture_button.setObjectName("primaryButton")
        self.capture_button.setToolTip("Take the board image and the flange pose of the selected request")
        self.capture_button.clicked.connect(self.capture)
        self.remove_button = QPushButton("Remove")
        self.remove_button.setToolTip("Remove the capture of the selected row (to retake it)")
        self.remove_button.clicked.connect(self.remove_selected)
        self.clear_button = QPushButton("Clear")
        self.clear_button.setToolTip("Remove every capture (or imported pose) and start again from the requested poses")
        self.clear_button.clicked.connect(self.clear_captures)
        self.import_button = QPushButton("Import…")
        self.import_button.setToolTip("Read a pose file (image,x,y,z,a,b,c[,d], in the pose format above) and the images it "
                                      "names, which must be in the same folder")
        self.import_button.clicked.connect(self._import_dialog)
        rl.addWidget(self.capture_button)
        brow = QHBoxLayout()
        brow.addWidget(self.remove_button, 1)
        brow.addWidget(self.clear_button, 1)
        brow.addWidget(self.import_button, 1)
        rl.addLayout(brow)
        ll.addWidget(reqbox, 1)
        split.addWidget(left)

        # ---- centre: tabs
        self.tabs = QTabWidget()
        self.image_view = ImageView(placeholder="No image yet: select a requested pose")
        self.tabs.addTab(self.image_view, "Camera")
        self.tabs.addTab(self._build_view3d_holder("Solve to see the robot base, flange poses, camera frustums and "
                                                   "the board."), "3-D view")
        self.tabs.addTab(self._build_torch_tab(), "Laser line")
        self.tabs.setTabToolTip(2, "Where the laser line lies behind the torch tip")
        self.tabs.setMinimumWidth(460)
        self.tabs.currentChanged.connect(self._on_tab)
        split.addWidget(self.tabs)

        # ---- right: meter, solve, results, save
        right = QWidget()
        rr = QVBoxLayout(right)
        rr.setContentsMargins(4, 0, 0, 0)
        self.meter = PoseDiversityMeter()
        rr.addWidget(self.meter)
        srow = QHBoxLayout()
        self.solve_button = QPushButton("Solve")
        self.solve_button.setObjectName("primaryButton")
        self.solve_button.clicked.connect(self.solve)
        self.cancel_button = QPushButton("Cancel")
        self.cancel_button.setEnabled(False)
        self.cancel_button.clicked.connect(self.cancel)
        srow.addWidget(self.solve_button, 2)
        srow.addWidget(self.cancel_button, 1)
        rr.addLayout(srow)
        self.progress = QProgressBar()
        self.progress.setRange(0, 100)
        self.progress.setValue(0)
        self.progress.setFixedHeight(14)
        rr.addWidget(self.progress)
        res_title = QLabel("Methods")
        res_title.setObjectName("panelTitle")
        rr.addWidget(res_title)
        self.results_table = QTableWidget(0, 5)
        self.results_table.setHorizontalHeaderLabels(["Method", "px", "mm", "deg", "score"])
        self.results_table.verticalHeader().setVisible(False)
        self.results_table.setEditTriggers(QAbstractItemView.EditTrigger.NoEditTriggers)
        rh = self.results_table.horizontalHeader()
        rh.setSectionResizeMode(0, QHeaderView.ResizeMode.Stretch)
        for c in range(1, 5):
            rh.setSectionResizeMode(c, QHeaderView.ResizeMode.ResizeToContents)
        tf = QFont(self.results_table.font())
        tf.setPointSizeF(max(7.0, tf.pointSizeF() * 0.9))
        self.results_table.setFont(tf)
        self.results_table.setToolTip("Residuals with the poses as reported: reprojection (px), board corners placed "
                                      "through each view (mm), board rotation (deg); score ~1 = explained by the noise.")
        # Always room for the header and the six methods, whatever the text below says.
        rowh = self.results_table.fontMetrics().height() + 10
        self.results_table.verticalHeader().setDefaultSectionSize(rowh)
        self.results_table.setFixedHeight(6 * rowh + self.results_table.horizontalHeader().sizeHint().height() + 6)
        rr.addWidget(self.results_table)
        self.result_label = QLabel()
        self.result_label.setWordWrap(True)
        self.result_label.setTextInteractionFlags(Qt.TextInteractionFlag.TextSelectableByMouse)
        self.result_label.setAlignment(Qt.AlignmentFlag.AlignLeft | Qt.AlignmentFlag.AlignTop)
        self.result_scroll = QScrollArea()
        self.result_scroll.setWidget(self.result_label)
        self.result_scroll.setWidgetResizable(True)
        self.result_scroll.setFrameShape(QFrame.Shape.NoFrame)
        self.result_scroll.setHorizontalScrollBarPolicy(Qt.ScrollBarPolicy.ScrollBarAlwaysOff)
        self.result_scroll.setMinimumHeight(4 * self.result_label.fontMetrics().height())
        rr.addWidget(self.result_scroll, 1)
        srow2 = QHBoxLayout()
        self.save_button = QPushButton("Save calibration")
        self.save_button.setObjectName("primaryButton")
        self.save_button.clicked.connect(lambda: self.save())
        self.save_anyway_button = QPushButton("Save anyway…")
        self.save_anyway_button.setToolTip("Save a result marked not trustworthy (asks for confirmation)")
        self.save_anyway_button.clicked.connect(self._save_anyway)
        self.save_anyway_button.hide()
        srow2.addWidget(self.save_button, 2)
        srow2.addWidget(self.save_anyway_button, 1)
        rr.addLayout(srow2)
        self.status_label = QLabel()
        self.status_label.setWordWrap(True)
        self.status_label.setObjectName("statusLine")
        self.status_label.setAlignment(Qt.AlignmentFlag.AlignLeft | Qt.AlignmentFlag.AlignTop)
        self.status_scroll = QScrollArea()
        self.status_scroll.setWidget(self.status_label)
        self.status_scroll.setWidgetResizable(True)
        self.status_scroll.setFrameShape(QFrame.Shape.NoFrame)
        self.status_scroll.setHorizontalScrollBarPolicy(Qt.ScrollBarPolicy.ScrollBarAlwaysOff)
        lh = self.status_label.fontMetrics().lineSpacing()
        self.status_scroll.setMinimumHeight(5 * lh + 4)
        self.status_scroll.setMaximumHeight(7 * lh + 4)
        rr.addWidget(self.status_scroll)
        split.addWidget(right)
        # Fixed-width side panels: the centre takes every extra pixel and never gets squeezed when
        # the 3-D view (whose size hint is large) appears.
        left.setFixedWidth(LEFT_W)
        right.setFixedWidth(RIGHT_W)
        split.setChildrenCollapsible(False)
        split.setStretchFactor(0, 0)
        split.setStretchFactor(1, 1)
        split.setStretchFactor(2, 0)
        split.setSizes([LEFT_W, 900, RIGHT_W])
        self.splitter = split
        self._fill_requests()
        self._on_pose_source()
        self._on_format(self.format_combo.currentText())

    def _build_torch_tab(self) -> QWidget:
        w = QWidget()
        lay = QVBoxLayout(w)
        lay.setContentsMargins(0, 0, 0, 0)
        intro = QLabel("Put the torch tip on a flat plate (torch square to it) and capture the laser line. "
                       "Too far behind the torch (20 mm or more) the measurement lags the weld; too close, the arc "
                       "light and the molten pool spoil the line. Aim for where the weld has just turned solid.")
        intro.setWordWrap(True)
        intro.setObjectName("pageSubtitle")
        lay.addWidget(intro)
        form = QFormLayout()
        self.tcp_edit = QLineEdit()
        self.tcp_edit.setObjectName("tcpPose")
        self.tcp_edit.setToolTip("Torch tip (TCP) on the flange, in the pose format (the robot's tool data)")
        form.addRow("Torch TCP on flange", self.tcp_edit)
        self.travel_combo = QComboBox()
        self.travel_combo.addItems(list(TRAVEL_DIRS))
        form.addRow("Travel direction", self.travel_combo)
        self.plate_spin = QDoubleSpinBox()
        self.plate_spin.setRange(0.0, 100.0)
        self.plate_spin.setSuffix(" mm")
        self.plate_spin.setToolTip("Tip height above the plate along the torch axis (0 = touching)")
        form.addRow("Tip above plate", self.plate_spin)
        self.speed_spin = QDoubleSpinBox()
        self.speed_spin.setRange(0.1, 200.0)
        self.speed_spin.setValue(5.0)
        self.speed_spin.setSuffix(" mm/s")
        self.speed_spin.setToolTip("Travel speed for the lag (paper 000: 30 cm/min = 5 mm/s)")
        form.addRow("Travel speed", self.speed_spin)
        lay.addLayout(form)
        row = QHBoxLayout()
        self.torch_button = QPushButton("Capture laser line")
        self.torch_button.setObjectName("primaryButton")
        self.torch_button.clicked.connect(self.measure_torch)
        row.addWidget(self.torch_button)
        row.addStretch(1)
        lay.addLayout(row)
        self.torch_label = QLabel("Solve the hand-eye calibration first.")
        self.torch_label.setObjectName("torchResult")
        self.torch_label.setWordWrap(True)
        f = QFont(self.torch_label.font())
        f.setPointSizeF(f.pointSizeF() * 1.25)
        f.setBold(True)
        self.torch_label.setFont(f)
        self.torch_label.setMinimumHeight(int(3.2 * self.torch_label.fontMetrics().height()))
        self.torch_label.setAlignment(Qt.AlignmentFlag.AlignLeft | Qt.AlignmentFlag.AlignTop)
        lay.addWidget(self.torch_label)
        self.torch_view = ImageView(placeholder="Laser line image")
        lay.addWidget(self.torch_view, 1)
        return w

    # ------------------------------------------------------------------ helpers
    def _setting(self, key: str, default: Any) -> Any:
        s = getattr(self.context, "settings", None)
        return s.get(key, default) if s is not None else default

    def _fill_targets(self) -> None:
        from calibration_targets.spec import standard_targets

        names = [n for n, s in standard_targets().items() if s.kind in ("chessboard", "charuco")]
        self.target_combo.addItems(names or [DEFAULT_TARGET])
        if DEFAULT_TARGET in names:
            self.target_combo.setCurrentText(DEFAULT_TARGET)

    def _load_target(self, *_: Any) -> None:
        from calibration_targets.spec import find_target

        try:
            self.spec = find_target(self.target_combo.currentText() or DEFAULT_TARGET)
        except Exception as exc:  # noqa: BLE001 - shown to the user
            self._status(str(exc), error=True)
        if self.scene is not None and self.spec is not None and self.scene.spec != self.spec:
            self.scene = None
            if self.is_sim:
                self._ensure_scene()

    def _fill_requests(self) -> None:
        """The table lists the requested moves, or (after an import) the imported images."""
        self.request_box.setTitle("Requested poses" if self.imported_from is None else "Imported poses")
        if self.imported_from is not None:
            self.request_table.setHorizontalHeaderLabels(["#", "Image", "Status"])
            self.request_table.setRowCount(len(self.captures))
            for r, c in enumerate(self.captures):
                self.request_table.setItem(r, 0, QTableWidgetItem(str(r + 1)))
                item = QTableWidgetItem(c.name)
                item.setToolTip(f"{c.name} from {self.imported_from}")
                self.request_table.setItem(r, 1, item)
                self.request_table.setItem(r, 2, QTableWidgetItem("—"))
            return
        self.request_table.setHorizontalHeaderLabels(["#", "Move", "Status"])
        self.request_table.setRowCount(len(self.requests))
        for r, req in enumerate(self.requests):
            self.request_table.setItem(r, 0, QTableWidgetItem(str(req.index + 1)))
            move = ", ".join(f"{v:+.0f}° {pdv.AXIS_NAMES[a]}" for a, v in enumerate(req.rot_deg) if v) or "start"
            item = QTableWidgetItem(move)
            item.setToolTip(req.text)
            self.request_table.setItem(r, 1, item)
            self.request_table.setItem(r, 2, QTableWidgetItem("—"))

    @property
    def is_sim(self) -> bool:
        return self.image_source.currentIndex() == 0

    @property
    def fmt(self) -> str:
        return self.format_combo.currentText()

    def _ensure_scene(self) -> None:
        if self.scene is None:
            from core.sim.hand_eye_scene import make_hand_eye_scene

            self.scene = make_hand_eye_scene(seed=0, n_poses=len(self.requests), target=self.spec or DEFAULT_TARGET,
                                             controller_format=self.fmt, requests=self.requests,
                                             supersample=self.sim_supersample)
            if not self.tcp_edit.text():
                self._set_pose_text(self.tcp_edit, format_pose(self.scene.robot.T_flange_tcp, self.fmt, decimals=3))
        self.scene.controller.fmt = self.fmt

    def _resolve_camera(self) -> None:
        cam, err = self._load_saved_camera()
        if err is not None:
            self._status(f"The camera calibration cannot be read: {err}", error=True)
        if cam is None and self.is_sim:
            self._ensure_scene()
            cam = self.scene.camera
            self.camera_note = "No camera calibration saved: using the simulator's intrinsics."
            info = "Camera: simulator intrinsics (none saved), so a saved result shows 'Stale'."
        elif cam is None:
            self.camera_note = "Calibrate the camera first (Calibrate > Camera): hand-eye needs its intrinsics."
            info = "Camera: none - calibrate the camera first (Calibrate > Camera)."
        else:
            self.camera_note = ""
            info = f"Camera: {cam.camera_id or 'calibrated'}, {cam.size[0]}x{cam.size[1]} px (saved calibration)."
        warn = cam is None or bool(self.camera_note)
        if cam is not None and self.is_sim and self.scene is not None and tuple(cam.size) != tuple(self.scene.camera.size):
            w, h = self.scene.camera.size
            info += f" The images are {w}x{h} px: captures will be refused."
            warn = True
        self.camera = cam
        self.camera_info.setText(info)
        self.camera_info.setStyleSheet("QLabel { color: #d49a00; }" if warn else "")

    def selected_request(self) -> int | None:
        rows = self.request_table.selectionModel().selectedRows() if self.request_table.selectionModel() else []
        return rows[0].row() if rows else None

    def _next_open_request(self) -> int | None:
        done = {c.request for c in self.captures}
        for k in range(len(self.requests)):
            if k not in done:
                return k
        return None

    # ------------------------------------------------------------------ reactions
    @staticmethod
    def _set_pose_text(edit: QLineEdit, text: str) -> None:
        edit.setText(text)
        edit.setCursorPosition(0)  # show the start (x, y, z), not the tail of a long line

    def _convert_pose_text(self, edit: QLineEdit, old: str, new: str) -> None:
        """Rewrite a pose typed in format ``old`` in format ``new`` (left as is when it does not parse)."""
        from core.errors import WeldscopeError

        text = edit.text().replace(";", ",").replace(" ", ",")
        try:
            vals = [float(v) for v in text.split(",") if v.strip()]
            if not vals:
                return
            T = pose_to_T(vals, old, "pose")
        except (WeldscopeError, ValueError):
            return
        self._set_pose_text(edit, format_pose(T, new, decimals=3))

    def _on_format(self, fmt: str) -> None:
        n = 7 if fmt in ("xyzquat", "abb-quat") else 6
        self.typed_edit.setPlaceholderText(f"{n} numbers: {FORMAT_COLUMNS.get(fmt, '')}")
        self.typed_edit.setToolTip(f"The flange pose as {n} comma-separated numbers: {FORMAT_COLUMNS.get(fmt, '')}")
        old = getattr(self, "_typed_fmt", fmt)
        if old != fmt:
            self._convert_pose_text(self.typed_edit, old, fmt)
            self._convert_pose_text(self.tcp_edit, old, fmt)
        self._typed_fmt = fmt
        if self.scene is not None:
            self.scene.controller.fmt = fmt

    def _on_image_source(self, *_: Any) -> None:
        sim = self.is_sim
        if sim:
            self._ensure_scene()
            if self.pose_source.currentIndex() == 3 or self.pose_source.currentIndex() == 1:
                self.pose_source.setCurrentIndex(0)
        elif self.pose_source.currentIndex() == 0:
            self.pose_source.setCurrentIndex(3)
        item = self.pose_source.model().item(0)
        if item is not None:
            item.setEnabled(sim)
        if sim:
            self.setup_combo.setCurrentText("eye-in-hand")
        self.setup_combo.setEnabled(not sim)
        self.setup_combo.setToolTip("The simulated cell carries the sensor on the flange (eye-in-hand)." if sim else
                                    "eye-in-hand: sensor on the flange, board fixed in the cell.\n"
                                    "eye-to-hand: camera fixed in the cell, board held by the robot.")
        self._resolve_camera()
        self._refresh()

    def _camera_changed(self) -> None:
        if self.captures or self.result is not None:
            self._status("The camera calibration changed: its image size is checked at the next capture and "
                         "solve; solve again before saving.")

    def _on_pose_source(self, *_: Any) -> None:
        i = self.pose_source.currentIndex()
        self._settings_form.setRowVisible(self.port_row, i == 1)
        self.typed_edit.setEnabled(i == 2)

    def _on_frame(self, frame: Any) -> None:
        self._latest_frame = frame
        if not self.is_sim and self.tabs.currentIndex() == 0 and self.selected_request() is not None and not self._busy():
            self.image_view.set_image(frame.image)

    def _on_request_selected(self) -> None:
        k = self.selected_request()
        if k is None:
            return
        if self.imported_from is not None:
            self.request_text.setText(f"Imported pose {k + 1} of {len(self.captures)} from {self.imported_from}.")
        elif k < len(self.requests):
            self.request_text.setText(self.requests[k].text)
        cap = next((c for c in self.captures if c.request == k), None)
        if cap is not None:
            self._show_capture(cap)
        elif self.is_sim and self.imported_from is None:
            self._preview(k)
        elif self._latest_frame is not None:
            self.image_view.set_image(self._latest_frame.image)
            self.image_view.set_overlays([])

    def _preview(self, k: int) -> None:
        """Sim: show what the camera sees at request k (the virtual robot 'jogged' there)."""
        if self.scene is None or (self._preview_task is not None and self._preview_task.running):
            self._preview_pending = k
            return
        self._preview_pending = None

        def done(img, k=k) -> None:
            self._preview_task = None
            if self.selected_request() == k and not any(c.request == k for c in self.captures):
                self.image_view.set_image(img)
                self.image_view.set_overlays([Text(10, 10, f"pose {k + 1}: live view (not captured)", "#ffcc00", 12)])
            if self._preview_pending is not None:
                self._preview(self._preview_pending)

        self._preview_task = run_task(self, self.scene.preview, k, on_done=done,
                                      on_error=lambda e, tb: setattr(self, "_preview_task", None))

    def _on_tab(self, index: int) -> None:
        if index == 1 and self.result is not None:
            self._draw_3d()

    @property
    def setup(self) -> str:
        return self.setup_combo.currentText()

    def _refresh(self) -> None:
        d = pdv.assess([c.T_base_flange for c in self.captures], setup=self.setup) if self.captures else None
        self.meter.set_diversity(d)
        done = {c.request: c for c in self.captures}
        for r in range(self.request_table.rowCount()):
            item = self.request_table.item(r, 2)
            if item is None:
                continue
            if r in done:
                item.setText("✓ from file" if done[r].pose_source == "file" else "✓ captured")
                item.setForeground(QColor("#2e9d4f"))
            else:
                item.setText("—")
                item.setForeground(QColor("#8a949e"))
        busy = self._busy()
        can_capture = self.camera is not None and self.spec is not None and not busy and self.imported_from is None
        self.capture_button.setEnabled(can_capture)
        self.capture_button.setToolTip("Take the board image and the flange pose of the selected request"
                                       if self.imported_from is None else
                                       "This is an imported session: press Clear to capture live poses instead")
        self.import_button.setEnabled(self.camera is not None and not busy)
        self.remove_button.setEnabled(not busy and bool(self.captures))
        self.clear_button.setEnabled(not busy and bool(self.captures))
        self.solve_button.setEnabled(not busy and d is not None and not d.degenerate)
        self.solve_button.setToolTip(d.message() if d is not None and d.degenerate else "Run every method and refine")
        self.cancel_button.setEnabled(busy)
        trusted = self.result is not None and self.result.acceptable
        self.save_button.setEnabled(not busy and trusted)
        self.save_button.setToolTip("Write the hand-eye file and mark this step done" if trusted or self.result is None
                                    else "This result is not trustworthy (see above): fix the cause and solve again")
        self.save_anyway_button.setVisible(self.result is not None and not self.result.acceptable)
        self.save_anyway_button.setEnabled(not busy)
        self.torch_button.setEnabled(not busy and self.result is not None and self.result.setup == "eye-in-hand")
        if self.camera_note and not self.status_label.text():
            self._status(self.camera_note, error=self.camera is None)

    # ------------------------------------------------------------------ capture
    def _typed_pose(self) -> np.ndarray:
        from core.errors import InputError

        text = self.typed_edit.text().replace(";", ",").replace(" ", ",")
        try:
            vals = [float(v) for v in text.split(",") if v.strip()]
        except ValueError:
            raise InputError(f"The typed pose '{self.typed_edit.text()}' is not a list of numbers "
                             f"({FORMAT_COLUMNS[self.fmt]}).") from None
        return pose_to_T(vals, self.fmt, "typed pose")

    def capture(self) -> None:
        """Capture the selected request (or the next open one): image + flange pose + detection."""
        from core.errors import WeldscopeError

        if self._busy():
            return
        k = self.selected_request()
        if k is None or any(c.request == k for c in self.captures):
            k = self._next_open_request()
        if k is None:
            self._status("All requested poses are captured. Solve, or remove a pose to retake it.")
            return
        src = self.pose_source.currentIndex()
        try:
            T_typed = self._typed_pose() if src == 2 else None
        except WeldscopeError as exc:
            self._status(str(exc), error=True)
            return
        if self.is_sim:
            self._ensure_scene()
            self._status(f"Jogging the simulated robot to pose {k + 1} and capturing…")
            self._start(_sim_capture, self.scene, k, self.fmt, src == 0, self.spec,
                        on_done=lambda r, k=k, T_typed=T_typed, src=src: self._sim_captured(k, r, T_typed, src))
            return
        frame = self._latest_frame
        if frame is None:
            self._status("No live image yet: start the camera source (toolbar), then capture.", error=True)
            return
        T = T_typed
        if src == 3:
            meta = getattr(frame, "meta", {}) or {}
            if "T_base_flange" not in meta:
                self._status("This frame has no robot pose in its metadata; choose another pose source.", error=True)
                return
            T = np.asarray(meta["T_base_flange"], float)
        elif src == 1:
            try:
                T = _read_serial_pose(self.port_edit.text().strip(), int(self.baud_edit.text() or 115200), self.fmt)
            except (WeldscopeError, ValueError) as exc:
                self._status(str(exc), error=True)
                return
        image = np.asarray(frame.image).copy()
        self._start(_detect, image, self.spec, f"pose {k + 1}",
                    on_done=lambda det, k=k, T=T, image=image: self._add_capture(k, image, T, det, POSE_SOURCES[src]))

    def _sim_captured(self, k: int, r: tuple, T_typed: np.ndarray | None, src: int) -> None:
        frame, T_ctrl, det = r
        if src == 0:
            T = T_ctrl
        elif src == 2:
            T = T_typed
        else:
            T = np.asarray(frame.meta["T_base_flange"], float)
        self._add_capture(k, frame.image, T, det, POSE_SOURCES[src], frame.meta.get("truth"))

    def _check_image_size(self, image: np.ndarray, what: str) -> bool:
        """False (and a message) when the image does not have the camera calibration's size."""
        from core.errors import WeldscopeError

        if self.camera is None:
            self._status(self.camera_note or "No camera calibration.", error=True)
            return False
        h, w = np.asarray(image).shape[:2]
        try:
            self.camera.check_size((w, h), what=what)
        except WeldscopeError as exc:
            self._status(f"{exc} Nothing was captured.", error=True)
            return False
        return True

    def _add_capture(self, k: int, image: np.ndarray, T: np.ndarray, det: Any, source: str, truth: dict | None = None) -> None:
        self.image_view.set_image(image)
        if not self._check_image_size(image, f"image of pose {k + 1}"):
            self.image_view.set_overlays([])
            self._refresh()
            return
        if not det.found:
            self.image_view.set_overlays([])
            self._status(f"Pose {k + 1}: board not found. {det.message} Nothing was captured; adjust and capture again.",
                         error=True)
            self._refresh()
            return
        if det.orientation_ambiguous:
            self._status("The board's orientation is ambiguous (symmetric board); use a board with an even x odd number "
                         "of squares or a ChArUco board.", error=True)
            self._refresh()
            return
        cap = Capture(image, np.asarray(T, float), det, k, f"pose {k + 1}", source, truth)
        self.captures = [c for c in self.captures if c.request != k] + [cap]
        self.captures.sort(key=lambda c: (c.request is None, c.request))
        self._clear_result()
        self._show_capture(cap)
        d = pdv.assess([c.T_base_flange for c in self.captures], setup=self.setup)
        self._status(f"Captured pose {k + 1} ({det.n_points} corners, pose from {source.lower()}). {d.hint}",
                     error=d.degenerate and len(self.captures) >= pdv.MIN_POSES)
        nxt = self._next_open_request()
        self._refresh()
        if nxt is not None:
            self.request_table.blockSignals(True)
            self.request_table.selectRow(nxt)
            self.request_table.blockSignals(False)
            self.request_text.setText(self.requests[nxt].text)

    def _show_capture(self, cap: Capture) -> None:
        self.image_view.set_image(cap.image)
        pts = cap.detection.image_points
        ov: list = [Points(pts, "#00ff66", 5), Polyline(pts[:2], "#ff3030", 3)]
        label = f"{cap.name}: {len(pts)} corners"
        colour = "#ffffff"
        idx = [i for i, c in enumerate(self.captures) if c is cap]
        if self.result is not None and idx:
            i = idx[0]
            if i < len(self.result.residuals.per_view_rms_px):
                # One line: two labels at fixed image offsets overlap once the image is scaled down.
                label += f", {self.result.residuals.per_view_rms_px[i]:.2f} px RMS reprojection"
                colour = "#ffcc00"
        ov.append(Text(10, 10, label, colour, 12))
        self.image_view.set_overlays(ov)

    def remove_selected(self) -> None:
        k = self.selected_request()
        before = len(self.captures)
        self.captures = [c for c in self.captures if c.request != k]
        if len(self.captures) < before:
            self._clear_result()
            self._status(f"Removed pose {k + 1}" + ("." if self.imported_from else "; capture it again when ready."))
        self._refresh()

    def clear_captures(self) -> None:
        """Forget every capture (or the imported session) and show the requested poses again."""
        if self._busy():
            return
        self.captures = []
        self.imported_from = None
        self._clear_result()
        self._fill_requests()
        self.progress.setValue(0)
        self.image_view.set_overlays([])
        self._refresh()
        self.request_table.selectRow(0)
        self._status("Cleared. Capture the start pose, then follow the requested moves.")

    def _clear_result(self) -> None:
        self.result = None
        self.results_table.setRowCount(0)
        self.result_label.setText("")

    # ------------------------------------------------------------------ import
    def _import_dialog(self) -> None:
        csv, _ = QFileDialog.getOpenFileName(self, "Pose file (image,x,y,z,a,b,c[,d])", str(self._setting("last_folder", "")),
                                             "CSV (*.csv *.txt)")
        if not csv:
            return
        self.import_session(csv, str(Path(csv).parent))

    def import_session(self, poses_csv: str, images_dir: str) -> None:
        """Import poses + images from disk (in a worker); replaces the current captures."""
        from app.commands.calibrate_hand_eye import load_session

        if self.camera is None:
            self._status(self.camera_note, error=True)
            return
        self._status(f"Reading {poses_csv} and detecting the board…")
        self._start(load_session, self.camera, images_dir, poses_csv, self.fmt, self.spec, keep_images=True,
                    on_done=lambda s, p=poses_csv: self._imported(s, p))

    def _imported(self, session: Any, path: str) -> None:
        from core.calib.detect import Detection

        caps = []
        for i, (T, v, img) in enumerate(zip(session.T_base_flange, session.views, session.images)):
            h, w = img.shape[:2]
            det = Detection(True, v.image_points_px, v.object_points_mm, np.arange(len(v.image_points_px)), (w, h), name=v.name)
            # The imported rows are listed as they are: which requested move each is cannot be known.
            caps.append(Capture(img, T, det, i, v.name, "file"))
        self.captures = caps
        self.imported_from = Path(path).name
        self._clear_result()
        self._fill_requests()
        self.progress.setValue(100)
        n_rows = len(caps) + len(session.skipped)
        msg = f"Imported {len(caps)} poses from {path}."
        if session.skipped:
            msg += (f" {len(session.skipped)} of the {n_rows} images were skipped (no board found or ambiguous): "
                    + "; ".join(session.skipped[:3]) + (" ..." if len(session.skipped) > 3 else ""))
        d = pdv.assess([c.T_base_flange for c in caps], setup=self.setup) if caps else None
        if d is not None and d.degenerate:
            msg += " " + d.hint
        self._status(msg, error=bool(session.skipped) or (d is not None and d.degenerate))
        self._refresh()
        if caps:
            self.request_table.blockSignals(True)
            self.request_table.selectRow(0)
            self.request_table.blockSignals(False)
            self.request_text.setText(f"Imported pose 1 of {len(caps)} from {self.imported_from}.")
            self._show_capture(caps[0])

    # ------------------------------------------------------------------ solve
    def solve(self) -> None:
        from core.calib.hand_eye import BoardView, calibrate_hand_eye

        if self._busy() or not self.captures or self.camera is None:
            return
        for c in self.captures:
            if not self._check_image_size(c.image, f"image of {c.name}"):
                self._status(self.status_label.text().replace("Nothing was captured.", "Remove it or use the matching "
                                                             "camera calibration, then solve."), error=True)
                return
        views = [BoardView(c.detection.image_points, c.detection.object_points, c.name) for c in self.captures]
        Tb = [c.T_base_flange for c in self.captures]
        self.progress.setValue(0)
        self._status(f"Solving with {len(views)} poses: Tsai, Park, Horaud, Andreff, Daniilidis, then refinement…")
        self._start(calibrate_hand_eye, Tb, views, self.camera, setup=self.setup, on_done=self._solved)

    def _solved(self, res: Any) -> None:
        from core.calib.hand_eye import transform_error

        self.result = res
        truth = self._truth_X()
        cands = res.candidates
        self.results_table.setRowCount(len(cands))
        self.truth_errors: dict[str, tuple[float, float]] = {}
        for r, c in enumerate(cands):
            chosen = c.ok and c.method == res.method
            label = "refined" if c.method.startswith("refined") else c.method  # "from ..." in the tooltip and text
            vals = [label + (" ✓" if chosen else "")]
            tip = c.note
            if c.residuals is not None:  # usable, or marked failed because its residuals are far off
                q = c.residuals
                vals += [_num(q.rms_px, 2), _num(q.rms_mm, 3), _num(q.rms_deg, 3), _num(q.score, 2)]
                tip = (f"{c.method}: reprojection {q.rms_px:.2f} px RMS (max {q.max_px:.1f}), board through the views "
                       f"{q.rms_mm:.3f} mm / {q.rms_deg:.3f} deg RMS, implied robot pose noise {q.pose_rms_mm:.3f} mm / "
                       f"{q.pose_rms_deg:.4f} deg, score {q.score:.3f}" + (f"\n{c.note}" if c.note else ""))
                if truth is not None and c.T_X is not None:
                    e = transform_error(c.T_X, truth)
                    self.truth_errors[c.method] = e
                    tip += f"\nvs simulator truth: {e[0]:.4f} deg, {e[1]:.3f} mm"
            else:
                vals += ["—"] * 4
            for col, v in enumerate(vals):
                it = QTableWidgetItem(v)
                it.setToolTip(tip)
                if not c.ok:
                    it.setForeground(QColor("#ff6b5e"))
                if chosen:
                    f = it.font()
                    f.setBold(True)
                    it.setFont(f)
                    bad = not res.acceptable
                    it.setBackground(QColor("#5a2323" if bad else "#1f4d2e"))
                    it.setForeground(QColor("#ffffff"))
                self.results_table.setItem(r, col, it)
        X = res.T_X
        name = "T_flange_cam" if res.setup == "eye-in-hand" else "T_base_cam"
        angle = math.degrees(math.acos(max(-1.0, min(1.0, (np.trace(X[:3, :3]) - 1) / 2))))
        text = (f"<b>{res.method}</b> from {res.n_poses} poses: {name} t = ({X[0, 3]:.2f}, {X[1, 3]:.2f}, {X[2, 3]:.2f}) mm, "
                f"rotation {angle:.2f}°. Residuals {res.residuals.rms_px:.2f} px, {res.residuals.rms_mm:.3f} mm, "
                f"{res.residuals.rms_deg:.3f}° (score {res.residuals.score:.2f}).")
        u = res.uncertainty
        if u is not None:
            text += f" Uncertainty (1σ) ±{u.position_mm:.3f} mm, ±{u.rotation_deg:.4f}°."
        if res.method in self.truth_errors:
            e = self.truth_errors[res.method]
            text += f" <i>vs simulator truth: {e[0]:.3f}°, {e[1]:.3f} mm.</i>"
        if not res.acceptable:
            text = ("<span style='color:#ff6b5e'><b>Not trustworthy - not saved.</b> " + " ".join(res.problems) +
                    "</span><br>" + text)
        self.result_label.setText(text)
        self.result_scroll.verticalScrollBar().setValue(0)
        if res.acceptable:
            self._status("Solved. Check the residuals, then measure the laser line (tab 'Laser line') and save.")
        else:
            self._status("Solved, but the result is not trustworthy (see above): Save is disabled.", error=True)
        self.progress.setValue(100)
        self._refresh()
        if self.tabs.currentIndex() == 1:
            self._draw_3d()
        sel = self.selected_request()
        cap = next((c for c in self.captures if c.request == sel), None)
        if cap is not None:
            self._show_capture(cap)

    def _truth_X(self) -> np.ndarray | None:
        t = next((c.truth for c in self.captures if c.truth), None)
        if t and self.result is not None and self.result.setup == "eye-in-hand" and "T_flange_cam" in t:
            return np.asarray(t["T_flange_cam"], float)
        return None

    def cancel(self) -> None:
        if self._task is not None:
            self._task.cancel()
            self._status("Cancelling…")

    # ------------------------------------------------------------------ tasks
    def _task_progress(self, fraction: float, text: str) -> None:
        self.progress.setValue(int(100 * fraction))

    def _task_error(self, exc: BaseException, tb: str) -> None:
        self.progress.setValue(0)
        super()._task_error(exc, tb)

    # ------------------------------------------------------------------ 3-D view
    def _draw_3d(self) -> None:
        if self.result is None:
            return
        s = self._ensure_scene3d(self.splitter)
        if s is None:
            return
        import pyvista as pv

        res = self.result
        eye_in_hand = res.setup == "eye-in-hand"
        Tb = [c.T_base_flange for c in self.captures]
        # robot base: a short cylinder at the origin and its axes
        s.set_mesh("base", pv.Cylinder(center=(0, 0, 40), direction=(0, 0, 1), radius=120, height=80), color="#d0782a",
                   opacity=0.9)
        s.set_mesh("base_axes", _axes_mesh(np.eye(4), 250.0), scalars="rgb", rgb=True, line_width=3)
        s.set_mesh("flanges", _axes_many(Tb, 40.0), scalars="rgb", rgb=True, line_width=2)
        cams = [T @ res.T_X for T in Tb] if eye_in_hand else [res.T_X]
        boards = [res.T_Y] if eye_in_hand else [T @ res.T_Y for T in Tb]
        dist = float(np.median([np.linalg.norm(c[:3, 3] - b[:3, 3]) for c in cams for b in boards[:1]]))
        s.set_mesh("frustums", _frustums(cams, self.camera, 0.3 * dist), color="#3fd0ff", line_width=2)
        board_mesh = _boards(boards, self.spec)
        if "square" in board_mesh.cell_data:
            s.set_mesh("boards", board_mesh, scalars="square", cmap=["#202020", "#f2f2f2"], show_scalar_bar=False)
        else:
            s.set_mesh("boards", board_mesh, color="#f0f0f0", opacity=0.9)
        s.set_mesh("links", _links(Tb, cams if eye_in_hand else [T for T in Tb]), color="#8892a0", line_width=1)
        # Look at the work area (poses and board) from the front, above; the base stays in view.
        pts = np.array([T[:3, 3] for T in Tb] + [b[:3, 3] for b in boards])
        centre = pts.mean(axis=0)
        span = float(np.ptp(np.vstack([pts, np.zeros((1, 3))]), axis=0).max())
        s.set_view(centre + np.array([0.9, -1.4, 0.9]) * span, centre, (0, 0, 1))
        s.reset_camera()  # same direction, fitted to everything shown
        try:  # a little margin so the base at the edge is not cut off
            s.plotter.camera.zoom(0.8)
            s.request_render()
        except Exception:  # noqa: BLE001 - cosmetic
            pass

    # ------------------------------------------------------------------ torch offset
    def measure_torch(self) -> None:
        from core.errors import WeldscopeError

        if self.result is None or self._busy():
            return
        try:
            vals = [float(v) for v in self.tcp_edit.text().replace(";", ",").split(",") if v.strip()]
            T_tcp = pose_to_T(vals, self.fmt, "torch TCP")
        except (WeldscopeError, ValueError) as exc:
            self._status(f"Torch TCP: {exc}", error=True)
            return
        self._torch_truth = None
        if self.is_sim:
            self._ensure_scene()
            fr = self.scene.render_torch_offset(plate_offset_mm=self.plate_spin.value())
            image = fr.image
            self._torch_truth = fr.meta["truth"]["behind_mm"]
        elif self._latest_frame is not None:
            image = np.asarray(self._latest_frame.image).copy()
        else:
            self._status("No live image: start the camera source.", error=True)
            return
        self._torch_T = T_tcp
        self.torch_view.set_image(image)
        self._start(_torch_offset_task, image, self.camera, self.result.T_X, T_tcp,
                    TRAVEL_DIRS[self.travel_combo.currentText()], self.plate_spin.value(), self.speed_spin.value(),
                    on_done=self._torch_done)

    def _torch_done(self, r: tuple) -> None:
        uv, t = r
        self.torch_result = t
        self.torch_view.set_overlays([Points(uv[::4], "#ff3030", 3)])
        where = "behind" if t.behind_mm >= 0 else "ahead of"
        lag = f"; lag {t.lag_s:.1f} s at {self.speed_spin.value():.1f} mm/s" if t.lag_s is not None else ""
        self.torch_label.setText(f"Laser line {abs(t.behind_mm):.2f} mm {where} the torch tip{lag}. "
                                 f"Line at {t.angle_deg:+.1f}° to square, {t.lateral_mm:+.1f} mm off the torch axis, "
                                 f"{t.span_mm:.0f} mm seen.")
        extra = []
        pred = self._light_plane_prediction()
        if pred is not None:
            extra.append(f"the light-plane calibration predicts {pred:.2f} mm")
        if self._torch_truth is not None:
            extra.append(f"simulator truth {self._torch_truth:.2f} mm")
        if extra:
            self.torch_label.setText(self.torch_label.text() + " (" + "; ".join(extra) + ")")
        self._status("Laser line measured. Save to keep it with the hand-eye calibration.")

    def _light_plane_prediction(self) -> float | None:
        """Line position predicted by the saved light-plane calibration, if there is one for this camera."""
        from core.calib.torch_offset import predict_torch_offset

        path = self.context.calibration_path("light_plane") if hasattr(self.context, "calibration_path") else None
        if path is None or self.result is None:
            return None
        try:
            from core.laser.plane_file import load_light_plane

            cal = load_light_plane(path, self.camera)
            return predict_torch_offset((cal.plane.normal, cal.plane.distance_mm), self.result.T_X, self._torch_T,
                                        TRAVEL_DIRS[self.travel_combo.currentText()], self.plate_spin.value())
        except Exception as exc:  # noqa: BLE001 - an unusable light-plane file must not break this step
            self._status(f"Light-plane calibration not used: {exc}", error=True)
            return None

    # ------------------------------------------------------------------ save
    def _save_anyway(self) -> None:
        """Save a result marked not trustworthy, after an explicit confirmation."""
        if self.result is None or self.result.acceptable:
            self.save()
            return
        box = QMessageBox(QMessageBox.Icon.Warning, "Save an untrustworthy hand-eye calibration?",
                          "This result is not trustworthy:\n\n" + "\n".join(self.result.problems) +
                          "\n\nScans placed with it can be wrong. Save it anyway (it is marked not trustworthy in the "
                          "file)?", QMessageBox.StandardButton.Save | QMessageBox.StandardButton.Cancel, self)
        box.setDefaultButton(QMessageBox.StandardButton.Cancel)
        if box.exec() == QMessageBox.StandardButton.Save:
            self.save(confirmed_untrusted=True)

    def save(self, path: str | Path | None = None, confirmed_untrusted: bool = False) -> Path | None:
        """Write the hand-eye file (and the torch offset when measured); marks the step done.

        A result that is not acceptable (``result.problems``) is refused unless
        ``confirmed_untrusted`` (the "Save anyway…" confirmation); returns None when nothing was written.
        """
        from core.calib.hand_eye_file import result_to_dict, save_hand_eye

        if self.result is None:
            return None
        if not self.result.acceptable and not confirmed_untrusted:
            self._status("Not saved: the result is not trustworthy. " + " ".join(self.result.problems), error=True)
            return None
        p = self._save_path(path)
        T_tcp = getattr(self, "_torch_T", None)
        doc = result_to_dict(
            self.result, self.camera, pose_format=self.fmt,
            inputs={"captured": f"{len(self.captures)} poses in the wizard", "target": self.spec.label() if self.spec else ""},
            T_flange_tcp=T_tcp, travel_dir_tcp=np.asarray(TRAVEL_DIRS[self.travel_combo.currentText()]) if T_tcp is not None else None,
            torch_offset=None if self.torch_result is None else dict(self.torch_result.to_dict(), plate_offset_mm=self.plate_spin.value(),
                                                                    speed_mm_s=self.speed_spin.value()),
        )
        if not self._write_calibration(p, save_hand_eye, doc):
            return None
        msg = f"Saved {p}."
        if not self.result.acceptable:
            msg += " It is marked not trustworthy."
        if self.camera_note and self.is_sim:
            msg += (" The step shows 'Stale' because no camera calibration is saved (the simulator's intrinsics were "
                    "used): calibrate the camera, then redo hand-eye.")
        self._status(msg, error=not self.result.acceptable)
        return p


# ----------------------------------------------------------------------------- helpers
def _num(v: float, decimals: int) -> str:
    """A table number that stays short: 3.19, 0.318 ... 27.5, 3952 -> 3.95k, 60391 -> 60.4k."""
    if not np.isfinite(v):
        return "—"
    a = abs(v)
    if a >= 1e6:
        return f"{v / 1e6:.3g}M"
    if a >= 1000:
        return f"{v / 1000:.3g}k"
    if a >= 100:
        return f"{v:.0f}"
    if a >= 10:
        return f"{v:.1f}"
    return f"{v:.{decimals}f}"


# ----------------------------------------------------------------------------- 3-D helpers
def _axes_mesh(T: np.ndarray, length: float):
    return _axes_many([T], length)


def _axes_many(Ts: list[np.ndarray], length: float):
    import pyvista as pv

    pts, lines, colours = [], [], []
    for T in Ts:
        o = T[:3, 3]
        for k, c in enumerate(((230, 60, 60), (60, 200, 60), (70, 110, 240))):
            i = len(pts)
            pts += [o, o + length * T[:3, k]]
            lines += [2, i, i + 1]
            colours += [c, c]
    poly = pv.PolyData(np.asarray(pts, float), lines=np.asarray(lines))
    poly.point_data["rgb"] = np.asarray(colours, np.uint8)
    return poly


def _frustums(Ts: list[np.ndarray], camera, depth: float):
    import pyvista as pv

    w, h = camera.size if camera is not None else (1280, 1024)
    corners_px = np.array([[0, 0], [w - 1, 0], [w - 1, h - 1], [0, h - 1]], float)
    rays = camera.rays(corners_px) if camera is not None else np.array([[-1, -1, 4], [1, -1, 4], [1, 1, 4], [-1, 1, 4]], float)
    rays = rays / rays[:, 2:3] * depth
    pts, lines = [], []
    for T in Ts:
        i = len(pts)
        pts.append(T[:3, 3])
        pts += list(rays @ T[:3, :3].T + T[:3, 3])
        lines += [2, i, i + 1, 2, i, i + 2, 2, i, i + 3, 2, i, i + 4, 5, i + 1, i + 2, i + 3, i + 4, i + 1]
    return pv.PolyData(np.asarray(pts, float), lines=np.asarray(lines))


def _boards(Ts: list[np.ndarray], spec):
    """Boards as quads: the chessboard squares (cell data "square" 0 = black, 1 = white) when the
    board is a chessboard / ChArUco, else the sheet outline."""
    import pyvista as pv

    quads = []
    values = []
    if spec is not None and spec.kind in ("chessboard", "charuco"):
        s = spec.square_mm
        nx, ny = spec.squares
        for j in range(ny):
            for i in range(nx):
                x0, y0 = (i - 1) * s, (j - 1) * s
                quads.append([[x0, y0, 0], [x0 + s, y0, 0], [x0 + s, y0 + s, 0], [x0, y0 + s, 0]])
                values.append(0 if (i + j) % 2 == 0 else 1)  # the top-left square is black
    else:
        x0, y0, x1, y1 = spec.sheet_extent_mm() if spec is not None else (-10, -10, 70, 50)
        quads.append([[x0, y0, 0], [x1, y0, 0], [x1, y1, 0], [x0, y1, 0]])
    quads = np.asarray(quads, float)
    pts, faces, cell_vals = [], [], []
    for T in Ts:
        for q, v in zip(quads, values or [1] * len(quads)):
            i = len(pts)
            pts += list(q @ T[:3, :3].T + T[:3, 3])
            faces += [4, i, i + 1, i + 2, i + 3]
            cell_vals.append(v)
    poly = pv.PolyData(np.asarray(pts, float), faces=np.asarray(faces))
    if values:
        poly.cell_data["square"] = np.asarray(cell_vals, float)
    return poly


def _links(Tb: list[np.ndarray], Tc: list[np.ndarray]):
    import pyvista as pv

    pts, lines = [], []
    for a, b in zip(Tb, Tc):
        i = len(pts)
        pts += [a[:3, 3], b[:3, 3]]
        lines += [2, i, i + 1]
    return pv.PolyData(np.asarray(pts, float), lines=np.asarray(lines))


def make_page(context: Any) -> HandEyePage:
    return HandEyePage(context)


STEP = CalibrationStep(
    key="hand_eye",
    title="Hand-eye",
    order=30,
    factory=make_page,
    depends_on=("camera",),
    description="Where the sensor sits on the robot flange: capture a fixed board from the requested poses, solve, "
                "then measure the laser line behind the torch tip.",
)

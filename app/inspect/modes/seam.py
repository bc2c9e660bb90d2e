"""Inspect mode "seam": live seam tracking and the torch-offset link (issue 7, paper 003).

What the technician does: picks the source (the simulated K-TIG cell by default, a replay
folder, or a camera) and the serial port ("Simulated controller" makes a virtual serial cable
with the simulated controller at its far end, which moves the simulated torch), presses
**Track**. The image shows each pipeline stage on demand: ROI1 (arc ROI) and the seam search
band, the improved-Otsu arc edge with the fitted parabola and its centreline, the windows the
HOG and LBP classifiers accepted and ROI2, the Canny edge of the seam, the curvature along it
(an inset graph beside ROI2) and the seam point. On the right: deviation against travel with
confidence, and the link panel (port, frames/s, last sequence, acknowledgements, errors).
**Record** keeps frames, results and every frame sent on the link in one recording folder.

ROI1 and the search band are located automatically on the first frame; "Keep these ROIs"
stores them for this sensor (settings ``seam_arc_roi`` / ``seam_search_roi``), "Locate again"
forgets them.

Threads: the tracking session (source -> pipeline -> link) and the link run in their own
threads (core.seam.session, core.link.serial_link); this page only paints the newest result
(older ones are dropped for display, never for tracking) and polls the link counters.
"""
from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np
from PySide6.QtCore import QCoreApplication, QObject, Qt, QTimer, Signal
from PySide6.QtWidgets import (QCheckBox, QComboBox, QFileDialog, QHBoxLayout, QLabel, QPushButton, QSpinBox,
                               QSplitter, QTabWidget, QVBoxLayout, QWidget)

from app.registry import InspectMode
from widgets.deviation_plot import DeviationPlot
from widgets.image_view import ImageView, Points, Polyline, Rect, Text
from widgets.link_panel import LinkPanel

SIM_PORT = "Simulated controller"
LINK_EVENTS = ("connected", "disconnected", "controller_silent", "controller_answering", "blocked", "unblocked")
STAGES = (("roi1", "Arc ROI"), ("arc", "Arc edge + parabola"), ("windows", "Seam windows"),
          ("canny", "Canny edge"), ("curvature", "Curvature"), ("seam", "Seam point"))
COL = {"roi1": "#ffd23f", "band": "#7f8c99", "edge": "#35a7ff", "parabola": "#ff5cad", "centre": "#33e07a",
       "hog": "#33e07a", "lbp": "#35d0ff", "roi2": "#ff3bff", "canny": "#ffffff", "curv": "#f0b429",
       "seam": "#ff3b3b", "tip": "#ff9f1a"}


class _Bridge(QObject):
    result = Signal(object, object)
    link_event = Signal(str, object)


def _available_ports() -> list[str]:
    try:
        from serial.tools import list_ports

        return [p.device for p in list_ports.comports()]
    except Exception:  # noqa: BLE001
        return []


class SeamTrackingPage(QWidget):
    def __init__(self, context: Any, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.context = context
        self.session = None
        self.link = None
        self._paused_window_source: str | None = None
        self.controller = None
        self.pair = None
        self.source = None
        self.pipeline = None
        self._latest: tuple | None = None
        self._last_shown = None
        self._t_started = 0.0
        self._recording_folder: Path | None = None
        self._bridge = _Bridge()
        self._bridge.result.connect(self._on_result)
        self._bridge.link_event.connect(self._on_link_event)

        # ---- toolbar
        bar = QHBoxLayout()
        self.source_box = QComboBox()
        self.source_box.setObjectName("seamSource")
        self.source_box.addItem("Simulated K-TIG cell", "sim:ktig")
        self.source_box.addItem("Replay folder...", "__replay__")
        for n in (0, 1):
            self.source_box.addItem(f"Camera {n}", f"camera:{n}")
        self.port_box = QComboBox()
        self.port_box.setObjectName("seamPort")
        self.port_box.setEditable(True)
        self.port_box.addItem(SIM_PORT)
        for p in _available_ports():
            self.port_box.addItem(p)
        saved = context.settings.get("serial_port", "") if hasattr(context, "settings") else ""
        if saved:
            self.port_box.setCurrentText(saved)
        self.baud = QSpinBox()
        self.baud.setRange(1200, 4_000_000)
        self.baud.setValue(int(context.settings.get("serial_baud", 115200)))
        self.protocol = QComboBox()
        self.protocol.addItems(["binary", "ascii"])
        self.protocol.setCurrentText(context.settings.get("serial_protocol", "binary"))
        self.track_btn = QPushButton("Track")
        self.track_btn.setObjectName("seamTrack")
        self.track_btn.setCheckable(True)
        self.track_btn.toggled.connect(self._on_track_toggled)
        self.record_btn = QPushButton("Record")
        self.record_btn.setObjectName("seamRecord")
        self.record_btn.setCheckable(True)
        self.record_btn.toggled.connect(self._on_record_toggled)
        self.source_box.setToolTip(
            "Seam tracking reads its frames from this source itself (the K-TIG torch camera, a replay of one, or "
            "a camera). The window's source selector feeds the other pages; it is paused while tracking runs, "
            "so that a camera is not opened twice and the frames get the CPU.")
        for w_, lab in ((self.source_box, "Tracking source"), (self.port_box, "Port"), (self.baud, "Baud"),
                        (self.protocol, "Protocol")):
            bar.addWidget(QLabel(lab))
            bar.addWidget(w_)
        bar.addStretch(1)
        bar.addWidget(self.track_btn)
        bar.addWidget(self.record_btn)

        # ---- left: image and stage toggles
        self.view = ImageView(placeholder="Press Track to start")
        self.stage_boxes: dict[str, QCheckBox] = {}
        stages = QHBoxLayout()
        stages.addWidget(QLabel("Show:"))
        for key, title in STAGES:
            cb = QCheckBox(title)
            cb.setChecked(key in ("roi1", "arc", "windows", "seam"))
            cb.toggled.connect(lambda _=False: self._refresh_overlays(force=True))
            self.stage_boxes[key] = cb
            stages.addWidget(cb)
        stages.addStretch(1)
        rois = QHBoxLayout()
        self.keep_roi_btn = QPushButton("Keep these ROIs")
        self.keep_roi_btn.clicked.connect(self._keep_rois)
        self.relocate_btn = QPushButton("Locate again")
        self.relocate_btn.clicked.connect(self._relocate_rois)
        rois.addWidget(QLabel("ROI1 and the seam search band, once per sensor:"))
        rois.addWidget(self.keep_roi_btn)
        rois.addWidget(self.relocate_btn)
        rois.addStretch(1)
        left = QWidget()
        left.setMinimumWidth(stages.sizeHint().width())  # every stage label stays whole
        ll = QVBoxLayout(left)
        ll.setContentsMargins(0, 0, 0, 0)
        ll.addWidget(self.view, 1)
        ll.addLayout(stages)
        ll.addLayout(rois)

        # ---- right: plot, figures, link
        self.plot = DeviationPlot()
        self.figures = QLabel("-")
        self.figures.setObjectName("seamFigures")
        self.figures.setWordWrap(True)
        self.figures.setTextFormat(Qt.TextFormat.RichText)
        self.link_panel = LinkPanel()
        right = QWidget()
        rl = QVBoxLayout(right)
        rl.setContentsMargins(0, 0, 0, 0)
        rl.addWidget(self.plot, 3)
        rl.addWidget(self.figures)
        rl.addWidget(self.link_panel)

        split = QSplitter()
        split.addWidget(left)
        split.addWidget(right)
        split.setStretchFactor(0, 3)
        split.setStretchFactor(1, 2)
        self.status = QLabel("Ready: choose a source and a port, then press Track.")
        self.status.setObjectName("seamStatus")
        self.status.setWordWrap(True)
        track_tab = QWidget()
        tl = QVBoxLayout(track_tab)
        tl.setContentsMargins(0, 0, 0, 0)
        tl.addLayout(bar)
        tl.addWidget(split, 1)
        self.label_page = SeamLabelPage(context, current_frame=self._current_image)
        self.tabs = QTabWidget()
        self.tabs.setObjectName("seamTabs")
        self.tabs.setDocumentMode(True)
        self.tabs.addTab(track_tab, "Track")
        self.tabs.addTab(self.label_page, "Label frames && train")
        lay = QVBoxLayout(self)
        lay.addWidget(self.tabs, 1)
        lay.addWidget(self.status)

        self._paint_timer = QTimer(self)
        self._paint_timer.timeout.connect(self._paint)
        self._paint_timer.start(66)
        self._link_timer = QTimer(self)
        self._link_timer.timeout.connect(self._poll_link)
        self._link_timer.start(250)
        app = QCoreApplication.instance()
        if app is not None:
            app.aboutToQuit.connect(self.shutdown)

    def _current_image(self):
        return self._last_shown[1].image if self._last_shown is not None else None

    # ------------------------------------------------------------------ tracking
    def _model(self):
        from core.seam.model_file import load_model

        path = self.context.settings.get("seam_model", "") if hasattr(self.context, "settings") else ""
        return load_model(path or None)

    def _source_spec(self) -> str | None:
        spec = self.source_box.currentData()
        if spec == "__replay__":
            folder = QFileDialog.getExistingDirectory(self, "Replay folder")
            if not folder:
                return None
            spec = f"replay:{folder}"
        return spec

    def start_tracking(self, spec: str | None = None, port: str | None = None, frames: int | None = None) -> bool:
        """Open the source, the pipeline and the link and start the session (True on success)."""
        from core.errors import WeldscopeError
        from core.link.safety import SafetyParams
        from core.link.serial_link import SerialLink
        from core.seam.pipeline import SeamConfig, SeamPipeline
        from core.seam.session import TrackingSession
        from core.sources import open_source

        if self.session is not None:
            return True
        spec = spec or self._source_spec()
        if spec is None:
            return False
        port = port or self.port_box.currentText().strip()
        framing = self.protocol.currentText()
        try:
            kind = spec.partition(":")[0]
            opts = {"realtime": True, "loop": True} if kind == "sim" else ({"realtime": True} if kind == "replay" else {})
            self.source = open_source(spec, **opts)
            s = self.context.settings
            cfg = SeamConfig(arc_roi=tuple(s.get("seam_arc_roi")) if s.get("seam_arc_roi") else None,
                             search_roi=tuple(s.get("seam_search_roi")) if s.get("seam_search_roi") else None)
            self.pipeline = SeamPipeline(self._model(), cfg)
            if port == SIM_PORT or not port:
                from core.sim.controller import PtyPair, VirtualController

                from core.sim.controller import wait_for

                self.pair = PtyPair()
                self.controller = VirtualController(self.pair.b, self.baud.value(), framing,
                                                    scene=getattr(self.source, "scene", None)).start()
                # it listens before the first frame (opening a port discards what waits in it)
                ctl = self.controller
                wait_for(lambda: ctl.stats().connected, 2.0)
                dev = self.pair.a
            else:
                dev = port
            # the watchdog trips after 3 missed frames (at least 100 ms)
            fps = float(getattr(self.source, "nominal_fps", 0) or 30.0)
            self.link = SerialLink(dev, self.baud.value(), framing, SafetyParams(watchdog_s=max(0.1, 3.0 / fps)),
                                   require_acks=self.controller is not None,
                                   on_event=lambda k, i: self._bridge.link_event.emit(k, i)
                                   if k in LINK_EVENTS else None)
            self.link.start()
            self.link_panel.set_port(port or SIM_PORT, framing)
            self.session = TrackingSession(self.source, self.pipeline, self.link, frames=frames,
                                           on_result=lambda r, f: self._bridge.result.emit(r, f), keep_stages=3)
            self.session.start()
        except WeldscopeError as exc:
            self.status.setText(f"Cannot start tracking: {exc}")
            self._teardown()
            return False
        if port and port != SIM_PORT:
            self.context.settings.set("serial_port", port)
        self.context.settings.set("serial_baud", self.baud.value())
        self.context.settings.set("serial_protocol", framing)
        self.plot.clear()
        self._t_started = time.monotonic()
        note = self._pause_window_source()
        self.status.setText(f"Tracking {self.source_box.currentText() if spec == self.source_box.currentData() else spec}"
                            f" -> {port or SIM_PORT} ({framing}).{note}")
        if not self.track_btn.isChecked():
            self.track_btn.blockSignals(True)
            self.track_btn.setChecked(True)
            self.track_btn.blockSignals(False)
        self.track_btn.setText("Stop")
        if self.record_btn.isChecked():
            self._start_recording()
        return True

    def stop_tracking(self) -> None:
        if self.session is None:
            return
        info = self._stop_recording() if self.record_btn.isChecked() else None
        summary = None
        self.session.stop(5.0)
        summary = self.session.summary
        self._teardown()
        self.track_btn.blockSignals(True)
        self.track_btn.setChecked(False)
        self.track_btn.blockSignals(False)
        self.track_btn.setText("Track")
        if summary is not None:
            lat = f", frame->serial p99 {summary.latency_p99_ms:.1f} ms" if summary.latency_p99_ms else ""
            self.status.setText(f"Stopped: {summary.frames_processed} frames, {summary.valid} sent as offsets, "
                                f"{summary.held} held{lat}." + (f" Recorded to {info['folder']}." if info else ""))

    def _pause_window_source(self) -> str:
        """The window's own source (other pages) pauses while this page tracks: a camera can be
        opened once, and the tracking frames get the CPU. Returns a note for the status line."""
        runner = getattr(self.context, "source_runner", None)
        spec = getattr(runner, "spec", "") if runner is not None else ""
        if not spec:
            return ""
        self._paused_window_source = spec
        runner.close_source()
        msg = "Seam tracking reads its own source; the window's source is paused until tracking stops."
        if hasattr(self.context, "status_message"):
            self.context.status_message.emit(msg)
        return " " + msg

    def _resume_window_source(self) -> None:
        spec, self._paused_window_source = self._paused_window_source, None
        if spec and hasattr(self.context, "request_source"):
            self.context.request_source(spec)

    def _teardown(self) -> None:
        if self.session is not None:
            self.session.stop(5.0)
        self.session = None
        self._resume_window_source()
        if hasattr(self.context, "set_link_state"):
            self.context.set_link_state("off", "")
        if self.link is not None:
            self.link.stop()
            self.link_panel.set_stats(self.link.stats())
        self.link = None
        if self.controller is not None:
            self.controller.stop()
        self.controller = None
        if self.pair is not None:
            self.pair.close()
        self.pair = None
        if self.source is not None:
            try:
                self.source.close()
            except Exception:  # noqa: BLE001
                pass
        self.source = None

    def shutdown(self) -> None:
        """Stop every thread this page started (bounded); safe to call twice."""
        self._paint_timer.stop()
        self._link_timer.stop()
        self.plot.stop()
        if self.session is not None:
            self.stop_tracking()
        self._teardown()

    def closeEvent(self, event) -> None:  # noqa: N802
        self.shutdown()
        super().closeEvent(event)

    def _on_track_toggled(self, on: bool) -> None:
        if on:
            if not self.start_tracking():
                self.track_btn.blockSignals(True)
                self.track_btn.setChecked(False)
                self.track_btn.blockSignals(False)
        else:
            self.stop_tracking()

    # ------------------------------------------------------------------ recording
    def _on_record_toggled(self, on: bool) -> None:
        if self.session is None:
            self.status.setText("Recording starts with tracking." if on else "Recording off.")
            return
        if on:
            self._start_recording()
        else:
            info = self._stop_recording()
            if info:
                self.status.setText(f"Recorded {info['frames']} frames (+ results and every sent frame) to "
                                    f"{info['folder']}" + (f"; {info['dropped']} frames skipped (disk too slow)"
                                                           if info["dropped"] else "") + ".")

    def _start_recording(self) -> None:
        from core.io.recording import RecordingWriter

        folder = Path(self.context.data_dir) / "recordings" / time.strftime("seam-%Y%m%d-%H%M%S")
        k = 1
        while folder.exists():
            folder = folder.with_name(f"{folder.name}-{k}")
            k += 1
        writer = RecordingWriter(folder, self.source.name if self.source else "seam",
                                 {"mode": "seam", "pipeline": self.pipeline.config.to_dict() if self.pipeline else {}})
        self._recording_folder = folder
        self.session.start_recording(writer)
        self.status.setText(f"Recording to {folder}")

    def _stop_recording(self) -> dict | None:
        if self.session is None:
            return None
        return self.session.stop_recording()

    # ------------------------------------------------------------------ ROIs
    def _keep_rois(self) -> None:
        p = self.pipeline
        if p is None or p.arc_roi is None or p.search_roi is None:
            self.status.setText("No ROIs yet: start tracking so they are located on the first frame.")
            return
        s = self.context.settings
        s.set("seam_arc_roi", list(p.arc_roi))
        s.set("seam_search_roi", list(p.search_roi))
        s.save()
        self.status.setText(f"Kept ROI1 {tuple(p.arc_roi)} and search band {tuple(p.search_roi)} for this sensor.")

    def _relocate_rois(self) -> None:
        s = self.context.settings
        s.set("seam_arc_roi", None)
        s.set("seam_search_roi", None)
        s.save()
        if self.pipeline is not None:
            self.pipeline.arc_roi = None
            self.pipeline.search_roi = None
        self.status.setText("The ROIs will be located again on the next frame.")

    # ------------------------------------------------------------------ results (GUI thread)
    def _on_result(self, res, frame) -> None:
        truth = (frame.meta or {}).get("truth") or {}
        x = frame.meta.get("encoder_mm", frame.t_s) if frame.meta else frame.t_s
        self.plot.add(x, res.deviation_mm if res.valid else None, res.confidence, truth.get("deviation_mm"))
        if res.stages is not None or self._latest is None:
            self._latest = (res, frame)

    def _on_link_event(self, kind: str, info: dict) -> None:
        from app.commands.track import _event_message

        if kind == "disconnected":
            self.status.setText(f"Link lost on {info.get('port')}: {info.get('error')}. Tracking continues; "
                                "offsets are held back until the port returns.")
        elif kind == "connected" and info.get("reconnect"):
            self.status.setText(f"Link back on {info.get('port')}.")
        elif kind in ("controller_silent", "controller_answering", "blocked", "unblocked"):
            msg = _event_message(kind, info) or kind
            self.status.setText(msg[len("link: "):] if msg.startswith("link: ") else msg)

    def _poll_link(self) -> None:
        if self.link is not None:
            st = self.link.stats()
            self.link_panel.set_stats(st)
            if hasattr(self.context, "set_link_state"):
                state, text = LinkPanel.summary(st)
                self.context.set_link_state(state, text)
        if self.session is not None and not self.session.running:
            err = self.session.error
            self.stop_tracking()  # the source ended, or the session failed
            if err is not None:
                self.status.setText(f"Tracking stopped: {err}")

    def _paint(self) -> None:
        if self._latest is None or self._latest is self._last_shown:
            return
        self._last_shown = self._latest
        res, frame = self._latest
        self.view.set_image(frame.image)
        self._refresh_overlays()
        dev = f"{res.deviation_mm:+.3f} mm" if res.valid else "<span style='color:#ff4d4d'>HOLD</span>"
        truth = ((frame.meta or {}).get("truth") or {}).get("deviation_mm")
        t = res.timings_ms or {}
        self.figures.setText(
            f"<b>deviation {dev}</b> &nbsp; confidence {res.confidence:.2f} &nbsp; noise {res.noise or '-'}"
            + (f" &nbsp; truth {truth:+.3f} mm" if truth is not None else "")
            + f"<br>arc centreline U<sub>p</sub> {res.arc_u_px or float('nan'):.2f} px, seam "
              f"{res.seam_u_px or float('nan'):.2f} px; pipeline {res.elapsed_ms:.1f} ms "
              f"(ROI2 {t.get('roi2', 0):.1f}, arc {t.get('arc', 0):.1f}, seam point {t.get('seam_point', 0):.1f})"
            + (f"<br><span style='color:#ff9f1a'>held: {res.reason}</span>" if not res.valid and res.reason else ""))

    def overlays_for(self, res) -> list:
        """The overlays of the enabled stages for one result (public for tests)."""
        st = res.stages or {}
        on = {k: cb.isChecked() for k, cb in self.stage_boxes.items()}
        ov: list = []
        if on["roi1"] and st.get("arc_roi"):
            x, y, w, h = st["arc_roi"]
            ov += [Rect(x, y, w, h, COL["roi1"], 1), Text(x, y - 18, "ROI1", COL["roi1"])]
            if st.get("band"):
                bx, by, bw, bh = st["band"]
                ov += [Rect(bx, by, bw, bh, COL["band"], 1), Text(bx, by + bh + 2, "seam search band", COL["band"])]
        arc = st.get("arc")
        if on["arc"] and arc is not None and len(arc.edge_points):
            ov.append(Points(arc.edge_points[::2], COL["edge"], 3))
            a0, a1, a2 = arc.coeffs
            if np.isfinite(a2):
                u = np.linspace(arc.edge_points[:, 0].min(), arc.edge_points[:, 0].max(), 60)
                ov.append(Polyline(np.column_stack([u, a0 + a1 * u + a2 * u * u]), COL["parabola"], 2))
            if arc.ok:
                h_img = self.view.image_size()[1] if self.view.image_size() else 1024
                ov += [Polyline(np.array([[arc.u_p_px, 0], [arc.u_p_px, h_img - 1]]), COL["centre"], 1),
                       Text(arc.u_p_px + 4, 4, f"U_p {arc.u_p_px:.1f}", COL["centre"])]
        roi = st.get("roi")
        if on["windows"] and roi is not None:
            for x, y in roi.hog_windows:
                ov.append(Rect(x, y, 64, 128, COL["hog"], 1))
            for x, y in roi.lbp_windows:
                ov.append(Rect(x, y, 64, 128, COL["lbp"], 1))
            if roi.ok:
                x, y, w, h = roi.roi
                ov += [Rect(x, y, w, h, COL["roi2"], 2), Text(x + w + 4, y, "ROI2", COL["roi2"])]
        sp = st.get("seam_point")
        if on["canny"] and sp is not None and sp.edges is not None and sp.crop is not None:
            vv, uu = np.nonzero(sp.edges)
            ov.append(Points(np.column_stack([uu + sp.crop[0], vv + sp.crop[1]]), COL["canny"], 2))
        if on["curvature"] and sp is not None and len(sp.curvature) and sp.crop is not None:
            k = sp.curvature
            x0 = sp.crop[0] + sp.crop[2] + 10
            scale = 60.0 / max(float(k.max()), 1e-6)
            ov += [Polyline(np.column_stack([x0 + k * scale, sp.contour[:, 1]]), COL["curv"], 1),
                   Polyline(np.array([[x0, sp.crop[1]], [x0, sp.crop[1] + sp.crop[3]]]), COL["band"], 1),
                   Text(x0, sp.crop[1] - 18, "curvature", COL["curv"])]
        if on["seam"] and res.seam_u_px is not None:
            ov.append(Points(np.array([[res.seam_u_px, res.seam_v_px]]), COL["seam"], 9))
            if res.seam_tip_u_px is not None:
                ov.append(Points(np.array([[res.seam_tip_u_px, res.seam_v_px]]), COL["tip"], 5))
            label = f"{res.deviation_mm:+.3f} mm" if res.valid else "HOLD"
            ov.append(Text(res.seam_u_px + 10, res.seam_v_px + 10, label, COL["seam"], 12))
        return ov

    def _refresh_overlays(self, force: bool = False) -> None:
        if self._last_shown is None:
            return
        self.view.set_overlays(self.overlays_for(self._last_shown[0]))


class SeamLabelPage(QWidget):
    """Label real frames by clicking the seam point, then train a seam-window model from them.

    Labels are kept in ``DATA_DIR/seam_labels/labels.json`` (the ``weldscope train-seam --labels``
    format), written atomically after every change. "Add current frame" saves the frame the
    tracking view shows; "Add images..." takes image files. A click sets the seam point (where the
    seam meets the pool); "No seam" marks a frame without one (it yields negative windows only).
    "Train" fits the HOG and LBP SVMs on these frames plus simulated ones (a worker thread), saves
    the model under ``DATA_DIR/models/`` and selects it (setting ``seam_model``).
    """

    def __init__(self, context: Any, current_frame=None, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.context = context
        self._current_frame = current_frame or (lambda: None)
        self.folder = Path(context.data_dir) / "seam_labels"
        self.labels_path = self.folder / "labels.json"
        self.frames: list[dict] = []
        self.i = -1
        self.task = None
        self._load()
        self.view = ImageView(placeholder="Add frames to label: click the point where the seam meets the pool")
        self.view.clicked.connect(self._on_click)
        row = QHBoxLayout()
        self.add_current_btn = QPushButton("Add current frame")
        self.add_current_btn.clicked.connect(self.add_current_frame)
        self.add_files_btn = QPushButton("Add images...")
        self.add_files_btn.clicked.connect(self._ask_images)
        self.prev_btn = QPushButton("< Previous")
        self.prev_btn.clicked.connect(lambda: self.show_index(self.i - 1))
        self.next_btn = QPushButton("Next >")
        self.next_btn.clicked.connect(lambda: self.show_index(self.i + 1))
        self.no_seam_btn = QPushButton("No seam")
        self.no_seam_btn.clicked.connect(self.mark_no_seam)
        self.sim_frames = QSpinBox()
        self.sim_frames.setRange(0, 1000)
        self.sim_frames.setValue(100)
        self.sim_frames.setToolTip("simulated frames added to the labelled ones")
        self.train_btn = QPushButton("Train")
        self.train_btn.clicked.connect(self.train)
        for wdg in (self.add_current_btn, self.add_files_btn, self.prev_btn, self.next_btn, self.no_seam_btn):
            row.addWidget(wdg)
        row.addStretch(1)
        row.addWidget(QLabel("+ simulated frames"))
        row.addWidget(self.sim_frames)
        row.addWidget(self.train_btn)
        self.info = QLabel()
        self.info.setObjectName("seamLabelInfo")
        self.info.setWordWrap(True)
        lay = QVBoxLayout(self)
        lay.addLayout(row)
        lay.addWidget(self.view, 1)
        lay.addWidget(self.info)
        self.show_index(len(self.frames) - 1)

    # ---- storage
    def _load(self) -> None:
        import json

        if self.labels_path.exists():
            try:
                self.frames = json.loads(self.labels_path.read_text(encoding="utf-8")).get("frames", [])
            except (OSError, ValueError):
                self.frames = []

    def _save(self) -> None:
        from core.io.atomic import write_json_atomic

        write_json_atomic(self.labels_path, {"schema_version": 1, "frames": self.frames})

    # ---- frames
    def add_image(self, image: np.ndarray) -> None:
        import cv2

        self.folder.mkdir(parents=True, exist_ok=True)
        name = time.strftime("frame-%Y%m%d-%H%M%S") + f"-{len(self.frames):04d}.png"
        cv2.imwrite(str(self.folder / name), image)
        self.frames.append({"image": name, "seam_u_px": None, "seam_v_px": None, "labelled": False})
        self._save()
        self.show_index(len(self.frames) - 1)

    def add_current_frame(self) -> None:
        img = self._current_frame()
        if img is None:
            self.info.setText("No frame yet: start tracking (or add image files).")
            return
        self.add_image(img)

    def add_files(self, paths: list[str]) -> None:
        import cv2

        for p in paths:
            img = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
            if img is None:
                self.info.setText(f"{p} is not a readable image.")
                continue
            self.add_image(img)

    def _ask_images(self) -> None:
        paths, _ = QFileDialog.getOpenFileNames(self, "Frames to label", "", "Images (*.png *.jpg *.jpeg *.tif *.tiff *.bmp)")
        self.add_files(paths)

    def show_index(self, i: int) -> None:
        import cv2

        if not self.frames:
            self.i = -1
            self.view.set_image(None)
            self.info.setText("No frames yet.")
            return
        self.i = int(np.clip(i, 0, len(self.frames) - 1))
        f = self.frames[self.i]
        img = cv2.imread(str(self.folder / f["image"]), cv2.IMREAD_UNCHANGED)
        self.view.set_image(img)
        self._draw()

    def _draw(self) -> None:
        f = self.frames[self.i]
        ov = []
        if f.get("seam_u_px") is not None:
            u, v = f["seam_u_px"], f["seam_v_px"]
            ov = [Points(np.array([[u, v]]), COL["seam"], 10), Text(u + 10, v + 10, f"seam ({u:.1f}, {v:.1f})", COL["seam"])]
        self.view.set_overlays(ov)
        n_done = sum(1 for x in self.frames if x.get("labelled"))
        state = ("no seam" if f.get("labelled") and f.get("seam_u_px") is None
                 else "labelled" if f.get("labelled") else "click the seam point")
        self.info.setText(f"Frame {self.i + 1} of {len(self.frames)} ({state}); {n_done} labelled. "
                          f"Labels: {self.labels_path}")

    def _on_click(self, u: float, v: float) -> None:
        if self.i < 0:
            return
        self.frames[self.i].update(seam_u_px=round(float(u), 2), seam_v_px=round(float(v), 2), labelled=True)
        self._save()
        self._draw()

    def mark_no_seam(self) -> None:
        if self.i < 0:
            return
        self.frames[self.i].update(seam_u_px=None, seam_v_px=None, labelled=True)
        self._save()
        self._draw()

    # ---- training
    def train(self) -> None:
        from app.workers import run_task

        labelled = [f for f in self.frames if f.get("labelled")]
        if not labelled and self.sim_frames.value() == 0:
            self.info.setText("Nothing to train on: label frames, or add simulated frames.")
            return
        out = Path(self.context.data_dir) / "models" / time.strftime("seam_svm-%Y%m%d-%H%M%S.json")
        self.train_btn.setEnabled(False)
        self.info.setText(f"Training on {len(labelled)} labelled + {self.sim_frames.value()} simulated frames...")
        self.task = run_task(self, _train_job, str(self.folder), labelled, self.sim_frames.value(), str(out),
                             on_done=self._trained, on_error=self._train_failed,
                             on_progress=lambda f, t: self.info.setText(f"{int(f * 100)} % {t}"))

    def _trained(self, result: dict) -> None:
        self.train_btn.setEnabled(True)
        self.context.settings.set("seam_model", result["path"])
        self.context.settings.save()
        ho = result.get("held_out") or {}
        acc = (f"held-out accuracy HOG {ho['hog']['accuracy']:.3f}, LBP {ho['lbp']['accuracy']:.3f}; "
               if ho.get("hog") else "")
        self.info.setText(f"Model saved to {result['path']} and selected for tracking ({acc}"
                          f"{result['positives']} positive / {result['negatives']} negative windows).")

    def _train_failed(self, exc: BaseException, tb: str) -> None:
        self.train_btn.setEnabled(True)
        self.info.setText(f"Training failed: {exc}")


def _train_job(folder: str, labelled: list[dict], sim_frames: int, out: str, progress=None) -> dict:
    """Worker: windows from the labelled frames (+ simulated ones), train, save."""
    import cv2

    from core.seam.model_file import save_model
    from core.seam.training import WindowSet, simulated_windows, train_seam_model, windows_from_labels

    sets, settings = [], {}
    if sim_frames > 0:
        ws, settings = simulated_windows(sim_frames, progress=progress)
        sets.append(ws)
    if labelled:
        imgs = [cv2.imread(str(Path(folder) / f["image"]), cv2.IMREAD_UNCHANGED) for f in labelled]
        pts = [None if f.get("seam_u_px") is None else (f["seam_u_px"], f["seam_v_px"]) for f in labelled]
        lw = windows_from_labels(imgs, pts)
        lw.group = lw.group + 100000
        sets.append(lw)
        settings["labelled_frames"] = len(labelled)
    model = train_seam_model(WindowSet.concat(sets), settings, progress=progress)
    save_model(out, model)
    return {"path": out, "positives": model.report["positives"], "negatives": model.report["negatives"],
            "held_out": model.report["held_out"]}


def _factory(context: Any) -> QWidget:
    return SeamTrackingPage(context)


MODE = InspectMode(key="seam", title="Seam tracking", order=20, factory=_factory,
                   description="Live K-TIG seam tracking (paper 003) and the torch-offset serial link")

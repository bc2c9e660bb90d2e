"""``weldscope screenshot --out FILE.png``: open the main window on the simulated cell, wait for
frames, grab the whole window (3-D views included) and save it as PNG.

    weldscope screenshot --out inspect.png --workspace inspect --mode live --wait-s 3
    weldscope screenshot --out calib.png --workspace calibrate --step camera

Needs a display; headless: ``xvfb-run -a -s "-screen 0 1600x1000x24" weldscope screenshot ...``.
The user's settings are read (calibration states show as they are) but never written.
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from core.errors import InputError


def register(subparsers) -> None:
    p = subparsers.add_parser("screenshot", help="save a PNG of the main window (CI, documentation, review)",
                              description=__doc__.split("\n\n")[0])
    p.add_argument("--out", required=True, metavar="FILE.png", help="PNG file to write")
    p.add_argument("--workspace", choices=["calibrate", "inspect", "review"], default="inspect")
    p.add_argument("--mode", metavar="KEY", help="inspect mode to show (e.g. live)")
    p.add_argument("--step", metavar="KEY", help="calibration step to show (e.g. camera)")
    p.add_argument("--source", metavar="SPEC", default="sim", help="frame source (default: the simulated cell)")
    p.add_argument("--scene", metavar="NAME", help="simulated scene (same as --source sim:NAME)")
    p.add_argument("--wait-s", type=float, default=3.0, help="seconds to let the window run before the grab")
    p.add_argument("--timeout-s", type=float, default=60.0,
                   help="longest wait for the first frame when the source is slow (default 60)")
    p.add_argument("--size", default="1600x1000", metavar="WxH", help="window size in px (default 1600x1000)")
    p.add_argument("--json", action="store_true", help="print what was captured as JSON")
    p.set_defaults(func=handler)


def _parse_size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(x) for x in text.lower().split("x"))
    except ValueError as exc:
        raise InputError(f"--size must look like 1600x1000, not '{text}'.") from exc
    if w < 400 or h < 300:
        raise InputError(f"--size {text} is too small; use at least 400x300.")
    return w, h


def capture(window, out: Path) -> dict:
    """Grab ``window`` into ``out`` (PNG). 3-D views are checked: if a view grabbed blank while
    VTK rendered content, VTK's own image is pasted over it."""
    import numpy as np
    from PySide6.QtCore import QPoint
    from PySide6.QtGui import QImage, QPainter

    from widgets.scene3d import Scene3D

    pix = window.grab()
    patched = 0
    views = [v for v in window.findChildren(Scene3D) if v.isVisible() and not v.closed]
    for v in views:
        v.render_now()
        part = v.grab().toImage().convertToFormat(QImage.Format.Format_RGB888)
        arr = np.frombuffer(part.constBits(), np.uint8, count=part.bytesPerLine() * part.height())
        if arr.size and arr.std() < 1.0:  # blank grab: composite VTK's screenshot instead
            shot = v.screenshot()
            if shot is not None:
                img = QImage(np.ascontiguousarray(shot).data, shot.shape[1], shot.shape[0], shot.shape[1] * 3,
                             QImage.Format.Format_RGB888).scaled(v.width(), v.height())
                p = QPainter(pix)
                p.drawImage(v.mapTo(window, QPoint(0, 0)), img)
                p.end()
                patched += 1
    out.parent.mkdir(parents=True, exist_ok=True)
    if not pix.save(str(out), "PNG"):
        raise InputError(f"Could not write {out}; check that the folder is writable.")
    rects = []
    for v in views:
        tl = v.mapTo(window, QPoint(0, 0))
        rects.append([tl.x(), tl.y(), v.width(), v.height()])
    return {"out": str(out), "width": pix.width(), "height": pix.height(), "views_3d": len(views),
            "views_3d_rects": rects, "views_3d_composited": patched}


def handler(args: argparse.Namespace) -> int:
    from PySide6.QtCore import QEventLoop, QTimer

    from app.context import AppContext
    from app.main_window import MainWindow, check_display, ensure_app, finish_threads

    check_display()
    out = Path(args.out)
    if out.suffix.lower() != ".png":
        raise InputError(f"--out must name a .png file, not '{out.name}'.")
    w, h = _parse_size(args.size)
    spec = f"sim:{args.scene}" if args.scene else (args.source or "sim")
    app = ensure_app()
    context = AppContext()
    window = MainWindow(context, persist=False)
    window.resize(w, h)
    window.show_workspace(args.workspace)
    problem = ""
    if args.mode and not window.inspect.select_mode(args.mode):
        problem = f"No inspect mode '{args.mode}'. Known: {', '.join(m.key for m in window.inspect.modes)}."
    elif args.step and not window.calibrate.select_step(args.step):
        known = ", ".join(s.key for s in window.calibrate.steps) or "none installed"
        problem = f"No calibration step '{args.step}'. Known: {known}."
    if problem:
        window.shutdown()          # finalise VTK before the error leaves (else the exit aborts)
        window.close()
        finish_threads()
        raise InputError(problem)
    window.show()
    frames = {"n": 0}
    context.frame_arrived.connect(lambda f: frames.__setitem__("n", frames["n"] + 1))
    window.start_source(spec)

    t0 = time.monotonic()
    loop = QEventLoop()

    def tick() -> None:
        elapsed = time.monotonic() - t0
        failed = window.runner.state in ("error", "ended")
        if (elapsed >= args.wait_s and (frames["n"] > 0 or failed)) or elapsed >= max(args.wait_s, args.timeout_s):
            loop.quit()

    timer = QTimer()
    timer.timeout.connect(tick)
    timer.start(100)
    loop.exec()
    timer.stop()
    # let the last frame paint and the 3-D view render. (Not app.processEvents(flags, ms) in a
    # loop: in PySide6 6.12 on Python 3.11 that overload leaks a reference to None per call and
    # aborts the process with "none_dealloc".)
    settle = QEventLoop()
    QTimer.singleShot(400, settle.quit)
    settle.exec()
    state = {"workspace": window.current_workspace(), "source": spec, "frames_received": frames["n"],
             "source_state": window.runner.state, "source_fps": round(window.runner.fps, 2),
             "source_error": window.runner.error}
    try:
        info = capture(window, out)
    finally:
        window.shutdown()
        window.close()
        finish_threads()
    info.update(state)
    if args.json:
        print(json.dumps(info, indent=2))
    else:
        print(f"saved {out} ({info['width']}x{info['height']}, {frames['n']} frames received)")
    if frames["n"] == 0 and args.workspace == "inspect":
        print("warning: no frame arrived before the grab" +
              (f": {window.runner.error}" if window.runner.error else ""), file=__import__("sys").stderr)
    return 0

"""``weldscope track --source sim|replay:DIR|camera:N --port DEVICE ...``: headless seam tracking.

Runs the live pipeline and sends protocol-v1 offsets (docs/offset-protocol.md) to the
controller on DEVICE; prints a summary (frames processed, sent, held, latency p50/p99).
``--port sim`` makes a virtual serial cable (socat) with the simulated controller at its far
end; with ``--source sim`` it moves the simulated torch, so the loop is closed.
"""
from __future__ import annotations

import json
import sys
import time

from core.errors import InputError


def register(subparsers) -> None:
    p = subparsers.add_parser("track", help="Track the seam live and send torch offsets over serial.",
                              description=__doc__.splitlines()[0])
    p.add_argument("--source", default="sim", help="sim (K-TIG simulator) | sim:SCENE | replay:DIR | camera:N")
    p.add_argument("--port", required=True, help="serial device (e.g. /dev/ttyUSB0), or 'sim' for the simulated controller")
    p.add_argument("--baud", type=int, default=115200)
    p.add_argument("--protocol", choices=("binary", "ascii"), default="binary")
    p.add_argument("--frames", type=int, default=None, help="stop after N frames (default: end of the source)")
    p.add_argument("--rate", type=float, default=None, help="pace at HZ frames/s (default: as the source delivers)")
    p.add_argument("--mm-per-px", type=float, default=0.023)
    p.add_argument("--arc-roi", help="ROI1 x,y,w,h (default: located on the first frame)")
    p.add_argument("--search-roi", help="seam search band x,y,w,h (default: found on the first frames)")
    p.add_argument("--model", help="seam-window model file")
    p.add_argument("--max-offset-mm", type=float, default=2.5)
    p.add_argument("--max-rate-mm-s", type=float, default=10.0)
    p.add_argument("--min-quality", type=int, default=50, help="offsets below this quality (0-100) are held")
    p.add_argument("--watchdog-ms", type=float, default=None,
                   help="hold when no frame was processed for this long (default: 3 frame periods, at least 100 ms)")
    p.add_argument("--heartbeat-hz", type=float, default=10.0)
    p.add_argument("--ack-timeout-ms", type=float, default=300.0,
                   help="alarm 'controller not answering' when a frame is not acknowledged for this long, once "
                        "acknowledgements have been seen (default 300 ms; 0 = no alarm, for controllers that do not "
                        "acknowledge every frame)")
    p.add_argument("--require-acks", action="store_true",
                   help="the controller acknowledges every frame: alarm also when it never answered "
                        "(default with --port sim)")
    p.add_argument("--record", help="new folder: record frames, results and every sent frame")
    p.add_argument("--realtime", action="store_true", help="simulator/replay at their own frame rate")
    p.add_argument("--seed", type=int, default=0, help="simulator seed")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=run)


def _event_message(kind: str, info: dict) -> str | None:
    """The stderr line for a link event (None: not reported)."""
    port = info.get("port", "")
    if kind == "disconnected":
        return f"link: port {port} lost ({info['error']}); tracking continues, reconnecting"
    if kind == "connected" and info.get("reconnect"):
        return f"link: port {port} back"
    if kind == "controller_silent":
        last = info.get("last_ack_seq")
        what = ("it has not acknowledged any frame yet" if info.get("never_acked")
                else f"last acknowledged sequence {last}")
        return (f"link: controller on {port} not answering: no acknowledgement for {info['silent_ms']:.0f} ms "
                f"({what}); offsets are still sent, check the controller and the cable")
    if kind == "controller_answering":
        return (f"link: controller on {port} answering again after {info['silent_ms'] / 1000:.1f} s; "
                f"{info['unacknowledged']} frames were not acknowledged")
    if kind == "blocked":
        return (f"link: {port} takes no data (the far end does not read, or flow control holds the line); "
                "offsets are dropped until it does")
    if kind == "unblocked":
        return f"link: {port} takes data again"
    return None


def run(args) -> int:
    from app.commands.seam import parse_rect
    from core.link.safety import SafetyParams
    from core.link.serial_link import SerialLink
    from core.seam.model_file import load_model
    from core.seam.pipeline import SeamConfig, SeamPipeline
    from core.seam.session import TrackingSession
    from core.sources import open_source

    spec = "sim:ktig" if args.source == "sim" else args.source
    kind = spec.partition(":")[0]
    opts = {}
    if kind == "sim":
        opts = {"realtime": bool(args.realtime), "seed": args.seed}
    elif kind == "replay":
        opts = {"realtime": bool(args.realtime)}
    source = open_source(spec, **opts)
    cfg = SeamConfig(arc_roi=parse_rect(args.arc_roi, "--arc-roi"), search_roi=parse_rect(args.search_roi, "--search-roi"),
                     mm_per_px=args.mm_per_px, min_confidence=args.min_quality / 100.0)
    pipeline = SeamPipeline(load_model(args.model), cfg)
    fps = float(args.rate or getattr(source, "nominal_fps", 0) or 30.0)
    watchdog_s = args.watchdog_ms / 1000.0 if args.watchdog_ms else max(0.1, 3.0 / fps)
    safety = SafetyParams(max_offset_mm=args.max_offset_mm, max_rate_mm_s=args.max_rate_mm_s,
                          min_quality=args.min_quality, watchdog_s=watchdog_s,
                          heartbeat_hz=args.heartbeat_hz)
    pair = controller = None
    port = args.port
    if port == "sim":
        from core.sim.controller import PtyPair, VirtualController

        pair = PtyPair()
        port = pair.a
        controller = VirtualController(pair.b, args.baud, args.protocol, scene=getattr(source, "scene", None)).start()
        from core.sim.controller import wait_for

        # the controller listens before the first frame (opening a port discards what waits in it)
        wait_for(lambda: controller.stats().connected, 5.0)

    def on_event(kind: str, info: dict) -> None:
        msg = _event_message(kind, info)
        if msg:
            print(msg, file=sys.stderr, flush=True)

    if args.ack_timeout_ms < 0:
        raise InputError("--ack-timeout-ms must be 0 (no alarm) or positive")
    link = SerialLink(port, args.baud, args.protocol, safety, on_event=on_event,
                      ack_timeout_s=args.ack_timeout_ms / 1000.0 if args.ack_timeout_ms else None,
                      require_acks=bool(args.require_acks or controller is not None))
    recorder = None
    if args.record:
        from core.io.recording import RecordingWriter

        recorder = RecordingWriter(args.record, source.name, {"command": "track", "protocol": args.protocol,
                                                              "seam_config": cfg.to_dict()})
    link.start()
    t_open = time.monotonic()
    while not link.connected and time.monotonic() - t_open < 2.0:
        time.sleep(0.02)
    if not link.connected:
        print(f"link: cannot open {port} yet ({link.stats().last_error}); tracking starts, offsets are "
              "dropped until the port opens", file=sys.stderr)
    session = TrackingSession(source, pipeline, link, recorder, frames=args.frames, rate_hz=args.rate)
    try:
        summary = session.run()
    except KeyboardInterrupt:
        session.stop()
        summary = session.summary
    finally:
        link.stop()
        if controller is not None:
            controller.stop()
        if pair is not None:
            pair.close()
        source.close()
    out = summary.to_dict() if summary else {}
    out.update({"port": args.port, "protocol": args.protocol, "source": spec})
    if controller is not None:
        cs = controller.stats()
        out["controller"] = {"frames": cs.frames, "valid": cs.valid, "holds": cs.holds, "crc_errors": cs.crc_errors,
                             "lost": cs.lost, "repeated": cs.repeated, "torch_correction_mm": round(cs.correction_mm, 4)}
    if args.json:
        print(json.dumps(out, indent=2, default=float))
    else:
        def ms(v):
            return f"{v:.2f} ms" if v is not None else "n/a"
        print(f"frames processed {out.get('frames_processed', 0)}  sent {out.get('sent', 0)} "
              f"(valid {out.get('sent_valid', 0)}, held {out.get('sent_held', 0)}, heartbeats {out.get('heartbeats', 0)})  "
              f"held frames {out.get('held', 0)}")
        print(f"latency frame->serial p50 {ms(out.get('latency_p50_ms'))}  p99 {ms(out.get('latency_p99_ms'))}   "
              f"pipeline p50 {ms(out.get('pipeline_p50_ms'))}  p99 {ms(out.get('pipeline_p99_ms'))}")
        if out.get("error_mean_abs_mm") is not None:
            print(f"vs simulator truth: mean |error| {out['error_mean_abs_mm']:.4f} mm, max {out['error_max_abs_mm']:.4f} mm")
        if out.get("recorded_frames") is not None:
            print(f"recorded {out['recorded_frames']} frames to {args.record}"
                  + (f" ({out['recorded_frames_dropped']} skipped: the disk could not keep up; results and "
                     "every sent frame are all recorded)" if out.get("recorded_frames_dropped") else ""))
        if out.get("controller_silences") or out.get("unacknowledged") or out.get("dropped_blocked"):
            print(f"controller silent {out.get('controller_silences', 0)} times, {out.get('unacknowledged', 0)} frames "
                  f"not acknowledged, {out.get('dropped_blocked', 0)} offsets dropped on a blocked line")
        if "controller" in out:
            print(f"simulated controller: {out['controller']}")
    return 0

"""bench link: frame-to-serial latency of live tracking at 100 frames/s through a real pty.

    .venv/bin/python -m bench link [--frames 1000] [--rate 100]

Pre-rendered K-TIG frames (1280 x 1024) are fed at ``--rate`` frames/s into the tracking
session (pipeline thread -> SerialLink thread -> socat pty -> simulated controller, which checks
every CRC and sequence number and acknowledges). Latency = from the moment the frame is handed
to the pipeline to the return of the port write. Bar: p99 <= 20 ms at 100 frames/s. Baseline in
the same run: the link alone (a measurement submitted and written, no image processing), i.e.
the floor the pipeline adds to. Both framings. Wall-clock on a shared machine.
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from bench._util import table
from core.frame import Frame
from core.link.safety import Measurement
from core.link.serial_link import SerialLink
from core.seam.model_file import load_model
from core.seam.pipeline import SeamPipeline
from core.seam.session import TrackingSession
from core.sim.controller import PtyPair, VirtualController, wait_for
from core.sim.ktig import KtigScene


class LoopSource:
    """Cycles pre-rendered frames (so rendering does not count), with fresh indices and times."""

    name = "bench:ktig"

    def __init__(self, frames: list[Frame], n: int, fps: float) -> None:
        self.frames, self.n, self.fps, self.i = frames, n, fps, 0
        self.nominal_fps = fps

    def read(self) -> Frame | None:
        if self.i >= self.n:
            return None
        f = self.frames[self.i % len(self.frames)]
        out = Frame(self.i, self.i / self.fps, f.image, meta=f.meta)
        self.i += 1
        return out

    def close(self) -> None:
        pass


def _controller_process(port: str, framing: str, done, out) -> None:
    """The controller runs in its own process, as a real one does on its own machine."""
    ctl = VirtualController(port, framing=framing).start()
    done.wait()
    time.sleep(0.3)  # read what is still in flight
    c = ctl.stats()
    ctl.stop()
    out.put({"frames": c.frames, "crc": c.crc_errors, "lost": c.lost, "repeated": c.repeated, "valid": c.valid})


class RemoteController:
    def __init__(self, port: str, framing: str) -> None:
        import multiprocessing as mp

        ctx = mp.get_context("spawn")
        self.done, self.out = ctx.Event(), ctx.Queue()
        self.proc = ctx.Process(target=_controller_process, args=(port, framing, self.done, self.out), daemon=True)
        self.proc.start()

    def finish(self) -> dict:
        self.done.set()
        r = self.out.get(timeout=20)
        self.proc.join(5)
        return r


def run_tracking(frames: list[Frame], n: int, rate: float, framing: str) -> tuple[dict, dict]:
    with PtyPair() as (a, b):
        ctl = RemoteController(b, framing)
        link = SerialLink(a, framing=framing)
        link.start()
        wait_for(lambda: link.connected and link.stats().acks > 0, 10)  # acks: the controller is up
        session = TrackingSession(LoopSource(frames, n, rate), SeamPipeline(load_model()), link, rate_hz=rate)
        s = session.run()
        ls = link.stats(with_latencies=True)
        link.stop()
        c = ctl.finish()
    lat = np.array(ls.latencies_ms)
    return ({"p50": float(np.percentile(lat, 50)), "p99": float(np.percentile(lat, 99)), "max": float(lat.max()),
             "fps": s.frames_per_s, "pipe_p50": s.pipeline_p50_ms, "pipe_p99": s.pipeline_p99_ms,
             "cpu_p50": s.pipeline_cpu_p50_ms, "cpu_p99": s.pipeline_cpu_p99_ms, "sent": ls.sent,
             "valid": s.valid, "held": s.held},
            {**c, "sent": ls.sent})


def run_link_only(n: int, rate: float, framing: str) -> dict:
    with PtyPair() as (a, b):
        ctl = RemoteController(b, framing)
        link = SerialLink(a, framing=framing)
        link.start()
        wait_for(lambda: link.connected and link.stats().acks > 0, 10)
        link.set_active(True)
        period = 1.0 / rate
        t_next = time.perf_counter()
        for i in range(n):
            t_next += period
            link.submit(Measurement(time.perf_counter(), True, 0.01 * (i % 50), 0.9, index=i))
            d = t_next - time.perf_counter()
            if d > 0:
                time.sleep(d)
        time.sleep(0.05)
        ls = link.stats(with_latencies=True)
        link.stop()
        ctl.finish()
    lat = np.array(ls.latencies_ms)
    return {"p50": float(np.percentile(lat, 50)), "p99": float(np.percentile(lat, 99)), "max": float(lat.max())}


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(prog="bench link", description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=1000)
    ap.add_argument("--rate", type=float, default=100.0)
    ap.add_argument("--distinct", type=int, default=40, help="distinct pre-rendered frames")
    a = ap.parse_args(argv)
    scene = KtigScene(seed=3, fps=a.rate)
    frames = [scene.render(int(i)) for i in np.linspace(100, scene.n_frames - 1, a.distinct)]
    rows, ok = [], True
    for framing in ("binary", "ascii"):
        r, c = run_tracking(frames, a.frames, a.rate, framing)
        base = run_link_only(a.frames, a.rate, framing)
        ok &= r["p99"] <= 20.0 and c["crc"] == 0 and c["lost"] == 0 and c["repeated"] == 0
        rows.append((f"{framing}: tracking, frame -> serial", r["p50"], r["p99"], r["max"],
                     f"{r['fps']:.1f}", f"got {c['frames']} crc {c['crc']} lost {c['lost']} rep {c['repeated']}"))
        rows.append((f"{framing}: pipeline wall time", r["pipe_p50"], r["pipe_p99"], float("nan"), "", ""))
        rows.append((f"{framing}: pipeline CPU time", r["cpu_p50"], r["cpu_p99"], float("nan"), "", ""))
        rows.append((f"{framing}: baseline, link alone", base["p50"], base["p99"], base["max"], f"{a.rate:.0f}", ""))
    import os

    print(f"{a.frames} frames at {a.rate:.0f} frames/s, 1280 x 1024, real pty (socat) to the simulated controller "
          f"(own process); load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    print(table(rows, ("", "p50 ms", "p99 ms", "max ms", "frames/s", "controller")))
    print(f"bar p99 <= 20 ms at 100 frames/s, no CRC error, no lost or repeated sequence number: {'PASS' if ok else 'FAIL'}"
          " (paper 003 processed every third frame offline; it reports no latency)")
    return 0 if ok else 1


if __name__ == "__main__":
    import sys

    sys.exit(main(sys.argv[1:]))

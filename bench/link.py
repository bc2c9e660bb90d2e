"""bench link: frame-to-serial latency of live tracking at 100 frames/s through a real pty.

    .venv/bin/python -m bench link [--frames 1000] [--rate 100]

A simulated camera delivers pre-rendered K-TIG frames (1280 x 1024; rendering does not count)
captured at ``--rate`` frames/s: ``read()`` returns the newest frame captured and not yet read,
waiting for the next when there is none, so a pipeline that falls behind gets fresh frames and
the camera drops the others (counted), as a camera does. They go through the tracking session
(pipeline thread -> SerialLink thread -> socat pty -> simulated controller in its own process,
which checks every CRC and sequence number and acknowledges). Latency = from the frame's
capture (its tick) to the end of the port write, so the wait for the pipeline counts.
Bar: p99 <= 20 ms at 100 frames/s. Baseline in the same run: the link alone (a measurement
submitted and written, no image processing), i.e. the floor the pipeline adds to. Both
framings. Wall clock next to CPU time (pipeline per frame; link thread per frame sent; the
process per frame), on a machine shared with other jobs: the CPU figures are what the work
costs, the wall figures what the load makes of it.
"""
from __future__ import annotations

import argparse
import os
import threading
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


class CameraLoop:
    """A simulated camera cycling pre-rendered frames, captured at fixed ticks of 1/fps (see the
    module docstring); frames the reader was too slow for are dropped (``dropped``)."""

    name = "bench:ktig-camera"

    def __init__(self, frames: list[Frame], n: int, fps: float) -> None:
        self.frames, self.n, self.fps = frames, n, fps
        self.nominal_fps = fps
        self.delivered = 0
        self.dropped = 0
        self._next = 0
        self._t0: float | None = None

    def read(self) -> Frame | None:
        if self.delivered >= self.n:
            return None
        now = time.perf_counter()
        if self._t0 is None:
            self._t0 = now
        newest = int((now - self._t0) * self.fps)        # the last tick that has passed
        if newest < self._next:                           # nothing new: wait for the next capture
            time.sleep(self._t0 + self._next / self.fps - now)
            newest = self._next
        self.dropped += newest - self._next
        i = newest
        self._next = i + 1
        self.delivered += 1
        f = self.frames[i % len(self.frames)]
        return Frame(i, i / self.fps, f.image, meta=f.meta)

    def close(self) -> None:
        pass


def _thread_cpu_s(thread: threading.Thread | None) -> float:
    try:
        return time.clock_gettime(time.pthread_getcpuclockid(thread.ident))
    except Exception:  # noqa: BLE001 - not available / thread gone
        return float("nan")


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
        cam = CameraLoop(frames, n, rate)
        session = TrackingSession(cam, SeamPipeline(load_model()), link)
        p0, l0 = time.process_time(), _thread_cpu_s(link._thread)
        s = session.run()
        p1, l1 = time.process_time(), _thread_cpu_s(link._thread)
        ls = link.stats(with_latencies=True)
        link.stop()
        c = ctl.finish()
    lat = np.array(ls.latencies_ms)
    return ({"p50": float(np.percentile(lat, 50)), "p99": float(np.percentile(lat, 99)), "max": float(lat.max()),
             "fps": s.frames_per_s, "pipe_p50": s.pipeline_p50_ms, "pipe_p99": s.pipeline_p99_ms,
             "cpu_p50": s.pipeline_cpu_p50_ms, "cpu_p99": s.pipeline_cpu_p99_ms, "sent": ls.sent,
             "valid": s.valid, "held": s.held, "stale": ls.stale, "dropped_camera": cam.dropped,
             "link_cpu_per_frame_ms": (l1 - l0) / max(1, ls.sent) * 1e3,
             "process_cpu_per_frame_ms": (p1 - p0) / max(1, s.frames_processed) * 1e3,
             "wait_p50": s.source_delay_p50_ms, "wait_p99": s.source_delay_p99_ms},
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
        l0 = _thread_cpu_s(link._thread)
        for i in range(n):
            t_next += period
            link.submit(Measurement(time.perf_counter(), True, 0.01 * (i % 50), 0.9, index=i))
            d = t_next - time.perf_counter()
            if d > 0:
                time.sleep(d)
        time.sleep(0.05)
        l1 = _thread_cpu_s(link._thread)
        ls = link.stats(with_latencies=True)
        link.stop()
        ctl.finish()
    lat = np.array(ls.latencies_ms)
    return {"p50": float(np.percentile(lat, 50)), "p99": float(np.percentile(lat, 99)), "max": float(lat.max()),
            "link_cpu_per_frame_ms": (l1 - l0) / max(1, ls.sent) * 1e3}


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(prog="bench link", description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=1000)
    ap.add_argument("--rate", type=float, default=100.0)
    ap.add_argument("--distinct", type=int, default=40, help="distinct pre-rendered frames")
    a = ap.parse_args(argv)
    scene = KtigScene(seed=3, fps=a.rate)
    frames = [scene.render(int(i)) for i in np.linspace(100, scene.n_frames - 1, a.distinct)]
    rows, ok = [], True
    load0 = os.getloadavg()[0]
    notes = []
    for framing in ("binary", "ascii"):
        r, c = run_tracking(frames, a.frames, a.rate, framing)
        base = run_link_only(a.frames, a.rate, framing)
        ok &= r["p99"] <= 20.0 and c["crc"] == 0 and c["lost"] == 0 and c["repeated"] == 0
        rows.append((f"{framing}: tracking, capture -> serial (wall)", r["p50"], r["p99"], r["max"],
                     f"{r['fps']:.1f}", f"got {c['frames']} crc {c['crc']} lost {c['lost']} rep {c['repeated']}"))
        rows.append((f"{framing}:   of which waiting for the pipeline (wall)", r["wait_p50"], r["wait_p99"],
                     float("nan"), "", f"camera dropped {r['dropped_camera']}"))
        rows.append((f"{framing}: pipeline per frame, wall", r["pipe_p50"], r["pipe_p99"], float("nan"), "", ""))
        rows.append((f"{framing}: pipeline per frame, CPU", r["cpu_p50"], r["cpu_p99"], float("nan"), "", ""))
        rows.append((f"{framing}: baseline, link alone (wall)", base["p50"], base["p99"], base["max"], f"{a.rate:.0f}", ""))
        notes.append(f"{framing}: CPU per frame - whole process {r['process_cpu_per_frame_ms']:.2f} ms, link thread "
                     f"{r['link_cpu_per_frame_ms']:.3f} ms (link alone {base['link_cpu_per_frame_ms']:.3f} ms); "
                     f"{r['valid']} valid, {r['held']} held by the pipeline, {r['stale']} sent stale")
    print(f"{a.frames} frames at {a.rate:.0f} frames/s, 1280 x 1024, real pty (socat) to the simulated controller "
          f"(own process); load average {load0:.1f} -> {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    print(table(rows, ("", "p50 ms", "p99 ms", "max ms", "frames/s", "controller / camera")))
    for n in notes:
        print(n)
    print(f"bar p99 <= 20 ms at 100 frames/s, no CRC error, no lost or repeated sequence number: {'PASS' if ok else 'FAIL'}"
          " (paper 003 processed every third frame offline; it reports no latency)")
    return 0 if ok else 1


if __name__ == "__main__":
    import sys

    sys.exit(main(sys.argv[1:]))

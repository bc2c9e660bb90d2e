"""The offset link over a real pty pair (socat, pyserial): throughput and integrity, losing and
regaining the far end, watchdog holds, and never blocking the pipeline."""
from __future__ import annotations

import os
import subprocess
import threading
import time

import numpy as np
import pytest

from core.link.protocol import FLAG_HOLD, FLAG_VALID, FLAG_WATCHDOG, TYPE_HEARTBEAT
from core.link.safety import Measurement, SafetyParams
from core.link.serial_link import SerialLink
from core.sim.controller import VirtualController, wait_for


def _socat(a: str, b: str) -> subprocess.Popen:
    for p in (a, b):
        if os.path.lexists(p):
            os.unlink(p)
    proc = subprocess.Popen(["socat", f"pty,raw,echo=0,link={a}", f"pty,raw,echo=0,link={b}"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    assert wait_for(lambda: os.path.exists(a) and os.path.exists(b), 5)
    return proc


@pytest.mark.parametrize("framing,n", [("binary", 10000), ("ascii", 3000)])
def test_frames_through_a_real_pty_arrive_intact_and_in_sequence(pty_pair, framing, n):
    a, b, _ = pty_pair
    sent_log: list[tuple[int, int]] = []
    ctl = VirtualController(b, framing=framing, keep_seqs=True).start()
    link = SerialLink(a, framing=framing, queue_size=1024,
                      safety=SafetyParams(max_rate_mm_s=1e6, max_offset_mm=10.0, max_age_s=5.0, heartbeat_hz=1.0),
                      on_event=lambda k, i: sent_log.append((i["type"], i["dy_um"])) if k == "sent" else None)
    try:
        assert wait_for(lambda: ctl.stats().connected, 5)  # the far end listens before the first frame
        link.start()
        link.set_active(True)
        assert wait_for(lambda: link.connected, 5)
        values = np.round(np.sin(np.arange(n) * 0.01) * 1.5, 3)
        t0 = time.perf_counter()
        for i in range(n):  # full speed (not paced to a camera rate); wait only if the queue is half full
            link.submit(Measurement(time.perf_counter(), True, float(values[i]), 0.9, index=i))
            while link.pending > 512:
                time.sleep(0.001)
        assert wait_for(lambda: ctl.stats().valid >= n, 30), ctl.stats()
        rate = n / (time.perf_counter() - t0)
        assert rate > 500, f"only {rate:.0f} frames/s through the pty"
        # compare both ends at rest: everything sent has arrived and been acknowledged
        assert wait_for(lambda: ctl.stats().frames == link.stats().sent and link.stats().acks == link.stats().sent, 10), \
            (link.stats().sent, link.stats().acks, ctl.stats().frames, ctl.seqs[:3])
        s, c = link.stats(), ctl.stats()
        assert s.dropped_queue == 0
        assert c.crc_errors == 0 and c.bad_frames == 0
        assert c.lost == 0 and c.repeated == 0 and c.gaps == 0
        seqs = np.array(ctl.seqs)
        assert len(seqs) == s.sent and np.all(np.diff(seqs) == 1)  # every frame sent arrived, once, in order
        offs = np.array([dy for typ, dy in sent_log if typ == 1])
        # the values sent are the values submitted (heartbeats aside), in micrometres
        assert np.array_equal(offs, np.round(values * 1000).astype(int))
        assert s.ack_status_errors == 0 and s.rx_crc_errors == 0  # the controller saw no error either
    finally:
        link.stop()
        ctl.stop()


def test_far_end_lost_is_reported_pipeline_keeps_going_and_link_resumes(pty_pair):
    a, b, proc = pty_pair
    events: list[tuple[str, dict]] = []
    link = SerialLink(a, reconnect_s=0.05, on_event=lambda k, i: events.append((k, i)) if k != "sent" else None)
    ctl = VirtualController(b).start()
    stop = threading.Event()
    submitted = [0]
    worst = [0.0]

    def pipeline() -> None:  # a 200 Hz "pipeline" that must never be held up by the link
        while not stop.is_set():
            t = time.perf_counter()
            link.submit(Measurement(time.perf_counter(), True, 0.1, 0.9))
            worst[0] = max(worst[0], time.perf_counter() - t)
            submitted[0] += 1
            time.sleep(0.005)

    th = threading.Thread(target=pipeline)
    proc2 = None
    try:
        link.start()
        link.set_active(True)
        th.start()
        assert wait_for(lambda: ctl.stats().valid > 20, 5)
        # the far end goes away: controller closes its port and the cable (socat) is gone
        ctl.stop()
        proc.terminate()
        proc.wait(3)
        assert wait_for(lambda: link.stats().disconnects >= 1, 3), "the lost port was not reported"
        assert any(k == "disconnected" for k, _ in events)
        assert not link.connected
        n0 = submitted[0]
        time.sleep(0.4)
        assert submitted[0] - n0 >= 40, "the pipeline stalled while the port was gone"
        assert link.stats().dropped_disconnected > 0  # dropped, never sent late as fresh
        # the port comes back
        proc2 = _socat(a, b)
        ctl = VirtualController(b).start()
        assert wait_for(lambda: ctl.stats().valid > 20, 5), "the link did not resume"
        s = link.stats()
        assert s.connected and s.reconnects >= 1
        assert any(k == "connected" and i.get("reconnect") for k, i in events)
        c = ctl.stats()
        assert c.crc_errors == 0 and c.lost == 0 and c.repeated == 0  # clean on the new connection
        assert worst[0] < 0.02, f"submit blocked for {worst[0] * 1e3:.1f} ms"
    finally:
        stop.set()
        th.join(2)
        link.stop()
        ctl.stop()
        if proc2 is not None:
            proc2.terminate()
            proc2.wait(3)


def test_heartbeats_when_idle_and_watchdog_holds_when_the_pipeline_stalls(pty_pair):
    a, b, _ = pty_pair
    frames: list[dict] = []
    link = SerialLink(a, safety=SafetyParams(heartbeat_hz=50.0, watchdog_s=0.05),
                      on_event=lambda k, i: frames.append(i) if k == "sent" else None)
    ctl = VirtualController(b).start()
    try:
        link.start()
        assert wait_for(lambda: link.connected, 5)
        time.sleep(0.3)  # idle: heartbeats only
        idle = list(frames)
        assert len(idle) >= 8 and all(f["type"] == TYPE_HEARTBEAT for f in idle)
        link.set_active(True)
        for _ in range(5):
            link.submit(Measurement(time.perf_counter(), True, 0.2, 0.9))
            time.sleep(0.01)
        n = len(frames)
        time.sleep(0.3)  # the pipeline stalls
        stalled = [f for f in frames[n:] if f["type"] != TYPE_HEARTBEAT]  # heartbeats until the watchdog trips
        assert len(stalled) >= 5
        assert all(f["flags"] == FLAG_HOLD | FLAG_WATCHDOG and f["dy_um"] == 0 for f in stalled)
        link.submit(Measurement(time.perf_counter(), True, 0.25, 0.9))
        assert wait_for(lambda: frames[-1]["flags"] & FLAG_VALID and frames[-1]["dy_um"] == 250, 2)
        assert wait_for(lambda: ctl.stats().watchdog >= len(stalled), 2)
    finally:
        link.stop()
        ctl.stop()


def test_submit_never_blocks_when_nobody_reads(pty_pair):
    a, _b, _ = pty_pair  # nobody opens the far end: the pty buffers fill up
    link = SerialLink(a, queue_size=64, write_timeout_s=0.02, reconnect_s=0.05)
    try:
        link.start()
        link.set_active(True)
        worst = 0.0
        for i in range(20000):
            t = time.perf_counter()
            link.submit(Measurement(time.perf_counter(), True, 0.1, 0.9))
            worst = max(worst, time.perf_counter() - t)
        assert worst < 0.02
        s = link.stats()
        assert s.sent + s.dropped_queue + s.dropped_disconnected + 64 >= 20000 - 5
    finally:
        assert link.stop(3.0)

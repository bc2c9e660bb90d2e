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
        assert s.dropped_queue == 0 and s.dropped_blocked == 0
        assert s.disconnects == 0 and s.write_errors == 0  # no spurious port failure (acks would be lost)
        assert not s.controller_silent and s.silences == 0 and s.unacknowledged == 0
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
        # never held up by the link (a generous bound: a loaded machine deschedules threads for
        # tens of ms; test_submit_never_blocks_when_nobody_reads checks it structurally)
        assert worst[0] < 0.5, f"submit blocked for {worst[0] * 1e3:.1f} ms"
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
    """Structural: the far end is open but never read, so the pty fills up and the link thread
    waits on a line that takes no data; the pipeline's submits go on regardless, and even with
    the link's own lock held by someone else (submit shares no lock with the link thread)."""
    import serial

    a, b, _ = pty_pair
    far = serial.Serial(b, timeout=0)  # opened, never read: the line blocks (not a lost port)
    link = SerialLink(a, queue_size=64, write_timeout_s=0.02, reconnect_s=0.05,
                      safety=SafetyParams(max_age_s=5.0, max_rate_mm_s=1e6))
    try:
        link.start()
        link.set_active(True)
        assert wait_for(lambda: link.connected, 5)
        n, t_end = 0, time.monotonic() + 20
        while not link.stats().line_blocked and time.monotonic() < t_end:
            link.submit(Measurement(time.perf_counter(), True, 0.1, 0.9))
            n += 1
            if n % 200 == 0:
                time.sleep(0.001)
        s = link.stats()
        assert s.line_blocked and s.blocked_episodes == 1, s
        assert s.connected and s.disconnects == 0  # a full line is reported as blocked, not as a lost port
        # now the link thread is stuck on the full line: 20000 more submits all return
        done = threading.Event()
        worst = [0.0]

        def pipeline(k: int) -> None:
            for _ in range(k):
                t = time.perf_counter()
                link.submit(Measurement(time.perf_counter(), True, 0.1, 0.9))
                worst[0] = max(worst[0], time.perf_counter() - t)
            done.set()

        th = threading.Thread(target=pipeline, args=(20000,))
        th.start()
        th.join(30)
        assert done.is_set(), "submit blocked behind the stuck link thread"
        assert link.stats().line_blocked
        # ... also while the link's lock is held (e.g. by a slow stats reader): no shared lock
        done.clear()
        with link._lock:
            th = threading.Thread(target=pipeline, args=(1000,))
            th.start()
            th.join(10)
            assert done.is_set(), "submit waits for the link's lock"
        assert worst[0] < 0.5, f"slowest submit {worst[0] * 1e3:.0f} ms"  # generous: timing bars live in bench
        s = link.stats()
        total = n + 21000
        assert s.dropped_queue > 0 and s.dropped_blocked > 0
        assert s.sent + s.dropped_queue + s.dropped_blocked + s.dropped_disconnected + link.pending >= total - 2
    finally:
        assert link.stop(3.0)
        far.close()


def test_a_descheduled_link_thread_loses_no_frame_and_no_ack(pty_pair, monkeypatch):
    """What load does (QA: 256-294 acks missing in the 10,000-frame test): the link thread loses
    the CPU right after a complete write. pyserial's write then raised "Write timeout" although
    every byte was out; the link took the port for failed, reopened it and the acknowledgements
    waiting in it were discarded. Emulated deterministically: every 300th write by the link
    thread is followed by an 80 ms pause (longer than the 50 ms write timeout)."""
    a, b, _ = pty_pair
    real_write = os.write
    count = [0]

    def write(fd, data):
        n = real_write(fd, data)
        if threading.current_thread().name.startswith("offset-link"):
            count[0] += 1
            if count[0] % 300 == 0:
                time.sleep(0.08)
        return n

    monkeypatch.setattr(os, "write", write)
    ctl = VirtualController(b, keep_seqs=True).start()
    link = SerialLink(a, queue_size=1024, safety=SafetyParams(max_rate_mm_s=1e6, max_age_s=5.0, heartbeat_hz=1.0))
    n = 1500
    try:
        assert wait_for(lambda: ctl.stats().connected, 5)
        link.start()
        link.set_active(True)
        assert wait_for(lambda: link.connected, 5)
        for i in range(n):
            link.submit(Measurement(time.perf_counter(), True, 0.001 * (i % 100), 0.9, index=i))
            while link.pending > 512:
                time.sleep(0.001)
        assert wait_for(lambda: ctl.stats().valid >= n, 30), ctl.stats()
        assert wait_for(lambda: link.stats().acks == link.stats().sent == ctl.stats().frames, 10), \
            (link.stats().sent, link.stats().acks, ctl.stats().frames)
        s, c = link.stats(), ctl.stats()
        assert count[0] >= n and s.disconnects == 0 and s.write_errors == 0, (s.last_error, s.disconnects)
        assert c.lost == 0 and c.repeated == 0 and np.all(np.diff(ctl.seqs) == 1)
        assert s.unacknowledged == 0 and s.silences == 0
    finally:
        link.stop()
        ctl.stop()


def test_controller_silent_is_reported_counted_and_its_return_too(pty_pair):
    """QA: a far-end reader that died went unnoticed (69 frames vanished, nothing reported).
    The controller stops acknowledging (its program ended; the cable, socat, stays): the link
    raises 'controller not answering' within the ack timeout, keeps sending, and reports the
    return with the number of frames never acknowledged - checked against what the two
    controller instances actually received."""
    a, b, _ = pty_pair
    events: list[tuple[str, dict]] = []
    link = SerialLink(a, ack_timeout_s=0.3,
                      on_event=lambda k, i: events.append((k, i)) if k not in ("sent", "ack") else None)
    ctl1 = VirtualController(b, keep_seqs=True).start()
    ctl2 = None
    stop = threading.Event()

    def pipeline() -> None:  # 100 frames/s
        while not stop.is_set():
            link.submit(Measurement(time.perf_counter(), True, 0.05, 0.9))
            time.sleep(0.01)

    th = threading.Thread(target=pipeline)
    try:
        assert wait_for(lambda: ctl1.stats().connected, 5)
        link.start()
        link.set_active(True)
        th.start()
        assert wait_for(lambda: link.stats().acks > 30, 10)
        assert not link.stats().controller_silent
        ctl1.stop()                                   # the controller dies
        t_dead = time.monotonic()
        assert wait_for(lambda: link.stats().controller_silent, 5), "the silent controller was not reported"
        assert time.monotonic() - t_dead < 2.0
        s = link.stats()
        assert s.silences == 1 and s.connected and s.disconnects == 0  # alarm, not a lost port
        assert "not answering" in s.last_error
        kinds = [k for k, _ in events]
        assert "controller_silent" in kinds and "disconnected" not in kinds
        info = dict(events)["controller_silent"]
        assert info["silent_ms"] >= 300 and info["last_ack_seq"] == s.last_ack_seq
        last_acked = s.last_ack_seq
        time.sleep(0.5)
        sent_meanwhile = link.stats().sent - s.sent
        assert sent_meanwhile >= 20  # the link keeps sending; the pipeline is not held up
        ctl2 = VirtualController(b, keep_seqs=True).start()  # the controller comes back
        assert wait_for(lambda: not link.stats().controller_silent, 5), "the return was not reported"
        ans = dict(events)["controller_answering"]
        assert wait_for(lambda: len(ctl2.seqs) > 0, 2)
        # every frame after the last acknowledged one and before the first the new controller
        # acknowledged went unacknowledged: that is the count reported
        assert ans["unacknowledged"] == ((ans["seq"] - last_acked) & 0xFFFF) - 1
        assert ans["unacknowledged"] >= sent_meanwhile
        assert ans["seq"] == ctl2.seqs[0]  # the new controller's first frame
        lost = set(range(last_acked + 1, ctl2.seqs[0])) - set(ctl1.seqs)  # reached neither controller
        assert len(lost) <= ans["unacknowledged"] and len(lost) >= sent_meanwhile
        assert link.stats().unacknowledged == ans["unacknowledged"]
        assert link.stats().silences == 1
    finally:
        stop.set()
        if th.is_alive():
            th.join(2)
        link.stop()
        ctl1.stop()
        if ctl2 is not None:
            ctl2.stop()


def test_require_acks_alarms_on_a_controller_that_never_answers(pty_pair):
    a, b, _ = pty_pair
    ctl = VirtualController(b, ack=False).start()  # reads, checks, never acknowledges
    quiet = SerialLink(a, ack_timeout_s=0.2)
    try:
        assert wait_for(lambda: ctl.stats().connected, 5)
        quiet.start()
        quiet.set_active(True)
        for _ in range(30):
            quiet.submit(Measurement(time.perf_counter(), True, 0.05, 0.9))
            time.sleep(0.01)
        time.sleep(0.4)
        s = quiet.stats()
        assert s.sent >= 30 and s.acks == 0
        assert not s.controller_silent  # acks never flowed: no alarm unless they are required
    finally:
        quiet.stop()
    strict = SerialLink(a, ack_timeout_s=0.2, require_acks=True)
    try:
        strict.start()
        strict.set_active(True)
        for _ in range(30):
            strict.submit(Measurement(time.perf_counter(), True, 0.05, 0.9))
            time.sleep(0.01)
        assert wait_for(lambda: strict.stats().controller_silent, 3)
        assert strict.stats().silences == 1
    finally:
        strict.stop()
        ctl.stop()


def test_age_is_checked_when_the_line_takes_the_frame(pty_pair):
    """A measurement taken off the queue while the line is full waits for room; when room comes
    0.3 s later it is too old (max age 0.1 s) and must go out as a stale hold, never as a value."""
    import serial

    a, b, _ = pty_pair
    far = serial.Serial(b, timeout=0)  # open, not read yet: the line fills and blocks
    sent: list[dict] = []
    link = SerialLink(a, write_timeout_s=1.0, queue_size=4096,
                      safety=SafetyParams(max_age_s=0.1, max_rate_mm_s=1e6, watchdog_s=5.0),
                      on_event=lambda k, i: sent.append(i) if k == "sent" else None)
    stop = threading.Event()
    try:
        link.start()
        link.set_active(True)
        assert wait_for(lambda: link.connected, 5)
        t_end = time.monotonic() + 20
        while not link.stats().line_blocked and time.monotonic() < t_end:
            link.submit(Measurement(time.perf_counter(), True, 0.1, 0.9))
            if link.pending > 100:
                time.sleep(0.001)
        assert link.stats().line_blocked
        for _ in range(5):  # fresh measurements, taken while the line is full
            link.submit(Measurement(time.perf_counter(), True, 0.2, 0.9, index=777))
        n_before = len(sent)
        time.sleep(0.3)

        def drain() -> None:
            while not stop.is_set():
                far.read(65536)
                time.sleep(0.002)

        threading.Thread(target=drain, daemon=True).start()
        assert wait_for(lambda: any(f["index"] == 777 for f in sent[n_before:]), 5)
        late = [f for f in sent[n_before:] if f["type"] == 1]
        assert late and late[0]["kind"] == "stale" and late[0]["flags"] == FLAG_HOLD | FLAG_WATCHDOG
        assert all(f["dy_um"] == 0 for f in late if f["index"] == 777)
        # no value ever left older than the limit when its write began (the write of 24 bytes
        # into a line with room is immediate; 50 ms allows for the thread being descheduled)
        assert all(f["latency_ms"] <= 100 + 50 for f in sent if f["type"] == 1 and f["flags"] & FLAG_VALID)
        s = link.stats()
        assert s.disconnects == 0 and not s.line_blocked
    finally:
        stop.set()
        link.stop()
        far.close()


def test_t_us_never_decreases_over_offset_frames(pty_pair):
    """QA: a watchdog hold stamped with its send time was followed by an offset captured
    earlier (86 times in a run). A watchdog hold repeats the newest capture time sent; a
    measurement captured before a frame already sent goes out as a stale hold."""
    a, b, _ = pty_pair
    ctl = VirtualController(b, dump=True).start()
    link = SerialLink(a, safety=SafetyParams(watchdog_s=0.05, heartbeat_hz=50.0, max_age_s=0.5, max_rate_mm_s=1e6))
    try:
        assert wait_for(lambda: ctl.stats().connected, 5)
        link.start()
        link.set_active(True)
        time.sleep(0.15)  # watchdog holds before the first measurement
        for k in range(3):
            link.submit(Measurement(time.perf_counter(), True, 0.1, 0.9, index=k))
            time.sleep(0.01)
        # a frame captured now, processed slowly: the pipeline is silent for 0.2 s (watchdog
        # holds go out meanwhile), then its measurement arrives, younger than max_age
        t_slow = time.perf_counter()
        time.sleep(0.2)
        link.submit(Measurement(t_slow, True, 0.1, 0.9, index=10))
        time.sleep(0.02)
        link.submit(Measurement(time.perf_counter(), True, 0.1, 0.9, index=11))
        time.sleep(0.02)
        link.submit(Measurement(t_slow - 0.01, True, 0.1, 0.9, index=12))  # out of order
        time.sleep(0.1)
        link.stop()
        assert wait_for(lambda: ctl.stats().frames >= link.stats().sent, 5)
    finally:
        link.stop()
        ctl.stop()
    from core.link.protocol import StreamDecoder

    frames = StreamDecoder("binary").feed(b"".join(d for _, d in ctl.chunks))
    offs = [f for f in frames if f.type == 1]
    t = np.array([f.t_us for f in offs])
    assert len(offs) >= 10 and np.all(np.diff(t) >= 0), t
    wd = [f for f in offs if f.flags & FLAG_WATCHDOG]
    assert len(wd) >= 4
    assert any(f.t_us == 0 for f in wd)  # before the first measurement: nothing newer than the start
    valid = [f for f in offs if f.flags & FLAG_VALID]
    assert len(valid) >= 5  # the slow measurement (index 10) is valid: young enough, in order
    assert offs[-1].flags == FLAG_HOLD | FLAG_WATCHDOG and offs[-1].dy_um == 0  # index 12: stale hold


def _burst(link: SerialLink, n: int) -> bool:
    """Submit ``n`` fresh measurements (a pipeline running flat out); True."""
    for _ in range(n):
        link.submit(Measurement(time.perf_counter(), True, 0.1, 0.9))
    return True


def test_cable_pulled_while_the_line_is_blocked_is_a_lost_port_with_a_plain_message(pty_pair):
    """The far end does not read (line blocked, a frame cut in two waiting), then the cable
    (socat) goes: the write fails with the port lost (core.link.serial_io.PortLost) and the
    technician reads which port failed and the system's reason; the link goes on reconnecting."""
    import serial

    a, b, proc = pty_pair
    far = serial.Serial(b, timeout=0)  # open, never read
    events: list[tuple[str, dict]] = []
    link = SerialLink(a, reconnect_s=0.05, safety=SafetyParams(max_age_s=5.0, max_rate_mm_s=1e6),
                      on_event=lambda k, i: events.append((k, i)) if k in ("blocked", "disconnected") else None)
    try:
        link.start()
        link.set_active(True)
        assert wait_for(lambda: link.connected, 5)
        assert wait_for(lambda: _burst(link, 50) and link.stats().line_blocked, 20, 0.001)
        assert link.stats().disconnects == 0
        proc.terminate()
        proc.wait(3)
        # measurements keep coming: the link tries to write them
        assert wait_for(lambda: _burst(link, 1) and link.stats().disconnects >= 1, 5), link.stats()
        s = link.stats()
        assert s.write_errors == 1 and not s.connected
        # (last_error moves on to the reopen attempts: "cannot open ...")
        assert [i["error"] for k, i in events if k == "disconnected"] == \
            [f"write failed on {a}: [Errno 5] Input/output error"]
        assert s.last_error.startswith(f"cannot open {a}")
    finally:
        link.stop()
        far.close()

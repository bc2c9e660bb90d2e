"""The simulated controller at the far end of a real pty closes the loop: the torch converges
onto the seam; frames without a seam go out as holds and do not move the torch."""
from __future__ import annotations

import time

import numpy as np

from core.link.protocol import FLAG_HOLD, FLAG_VALID
from core.link.serial_link import SerialLink
from core.seam.model_file import load_model
from core.seam.pipeline import SeamPipeline
from core.seam.session import TrackingSession
from core.sim.controller import VirtualController, wait_for
from core.sources import SimulatedSource


def test_closed_loop_converges_and_holds_where_there_is_no_seam(pty_pair):
    a, b, _ = pty_pair
    src = SimulatedSource("ktig", realtime=False, seed=6, no_seam=[(22.0, 28.0)], frames=105)
    ctl = VirtualController(b, scene=src.scene, gain=0.5).start()
    sent: list[dict] = []
    link = SerialLink(a, on_event=lambda k, i: sent.append(i) if k == "sent" else None)
    rows = []

    def on_result(res, frame):
        t = frame.meta["truth"]
        rows.append((frame.index, frame.meta["encoder_mm"], t["seam_present"], t["deviation_at_torch_mm"],
                     t["deviation_mm"], res.valid, t["torch_correction_mm"]))

    try:
        assert wait_for(lambda: ctl.stats().connected, 10)  # the far end listens before the first frame
        link.start()
        assert wait_for(lambda: link.connected, 10), link.stats()
        summary = TrackingSession(src, SeamPipeline(load_model()), link, on_result=on_result).run()
        link.stop()  # no more heartbeats, then let the controller read everything
        assert wait_for(lambda: ctl.stats().frames >= link.stats().sent, 10)
    finally:
        link.stop()
        ctl.stop()
    c = ctl.stats()
    assert c.crc_errors == 0 and c.lost == 0 and c.repeated == 0
    assert summary.frames_processed == 105
    # starts 1.5 mm off the seam; converges within the first 40 frames and stays on it
    first = rows[0]
    assert abs(first[4]) > 1.3
    gap = [r[0] for r in rows if not r[2]]
    settled = np.abs([r[4] for r in rows if 40 <= r[0] < gap[0]])
    # (the loop's timing varies run to run: the controller acts asynchronously, like a real one)
    assert settled.max() < 0.1 and settled.mean() < 0.03, (settled.max(), settled.mean())
    # while held the torch keeps its correction and the path drifts off the seam a little;
    # after the seam returns the loop closes again
    assert max(abs(r[4]) for r in rows if r[0] > gap[-1] + 12) < 0.1
    # the torch really moved: its correction now equals the programmed path's offset from the seam
    programmed = src.scene.programmed_deviation(rows[-1][1])
    assert abs(rows[-1][6] - programmed) < 0.1 and rows[-1][6] > 0.8
    # where there is no seam: every frame sent for those images is a hold, with no number
    no_seam = {r[0] for r in rows if not r[2]}
    assert len(no_seam) >= 15
    held = [f for f in sent if f["index"] in no_seam]
    assert len(held) == len(no_seam)
    assert all(f["flags"] & FLAG_HOLD and not f["flags"] & FLAG_VALID and f["dy_um"] == 0 for f in held)
    # and the torch did not move while held
    corr = {r[0]: r[6] for r in rows}
    idx = sorted(no_seam)
    assert np.ptp([corr[i] for i in idx[1:]]) < 1e-9


def test_controller_reports_its_lost_port_and_reopens_it(tmp_path):
    """The cable (socat) goes away under a running controller: it reports the lost port with
    the system's text (core.link.serial_io.PortLost), closes it, and reopens it when the cable
    is back; frames then flow again, clean, and are acknowledged."""
    import serial

    from core.link.protocol import StreamDecoder, encode
    from core.link.protocol import OffsetFrame as F
    from core.sim.controller import PtyPair

    pair = PtyPair(str(tmp_path))
    ctl = VirtualController(pair.b, reconnect_s=0.05).start()
    try:
        assert wait_for(lambda: ctl.stats().connected, 5)
        pair.kill()
        assert wait_for(lambda: not ctl.stats().connected, 5), "the lost port was not noticed"
        c = ctl.stats()
        assert c.opens == 1 and c.last_error in ("[Errno 5] Input/output error",
                                                  "[Errno 5] the port reports data but returned none (disconnected)")
        pair.restart()
        assert wait_for(lambda: ctl.stats().connected and ctl.stats().opens >= 2, 5), ctl.stats()
        with serial.Serial(pair.a, timeout=0.05) as s:
            s.write(b"".join(encode(F(1, k, 1000 * k, 100, 0, 90, FLAG_VALID), "binary") for k in range(5)))
            dec, acks = StreamDecoder("binary"), []
            t_end = time.monotonic() + 5
            while len(acks) < 5 and time.monotonic() < t_end:
                acks += dec.feed(s.read(4096))
        assert [f.seq for f in acks] == list(range(5))
        c = ctl.stats()
        assert c.valid == 5 and c.crc_errors == 0 and c.lost == 0
    finally:
        ctl.stop()
        pair.close()

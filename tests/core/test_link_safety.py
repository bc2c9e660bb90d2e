"""Safety gate: clamps, rate limit, hold, staleness - a hold never carries a number."""
from __future__ import annotations

from core.link.protocol import FLAG_CLAMPED, FLAG_HOLD, FLAG_VALID, FLAG_WATCHDOG, TYPE_HEARTBEAT
from core.link.safety import Measurement, SafetyGate, SafetyParams


def gate(**kw) -> SafetyGate:
    return SafetyGate(SafetyParams(**kw))


def test_valid_offset_passes_in_micrometres():
    g = gate()
    f, kind = g.offset(Measurement(10.0, True, 0.1234, 0.93), now=10.005, t_us=5)
    assert kind == "valid" and f.flags == FLAG_VALID and f.dy_um == 123 and f.quality == 93


def test_low_confidence_and_invalid_hold_with_zero_values():
    g = gate(min_quality=50)
    for m in (Measurement(1.0, True, 0.8, 0.49), Measurement(1.0, False, None, 0.9), Measurement(1.0, False, 0.7, 0.9)):
        f, kind = g.offset(m, now=1.001, t_us=0)
        assert kind == "hold"
        assert f.flags & FLAG_HOLD and not f.flags & FLAG_VALID
        assert f.dy_um == 0 and f.dz_um == 0


def test_clamp_to_limit_sets_bit2_and_stays_valid():
    g = gate(max_offset_mm=1.0, max_rate_mm_s=1e9)
    f, kind = g.offset(Measurement(0.0, True, -3.7, 0.9), now=0.001, t_us=0)
    assert kind == "clamped" and f.dy_um == -1000 and f.flags == FLAG_VALID | FLAG_CLAMPED


def test_rate_limit_against_the_last_valid_value():
    g = gate(max_offset_mm=5.0, max_rate_mm_s=2.0)
    g.offset(Measurement(0.00, True, 0.0, 0.9), now=0.001, t_us=0)
    f, kind = g.offset(Measurement(0.01, True, 0.5, 0.9), now=0.011, t_us=0)  # 0.5 mm in 10 ms > 2 mm/s
    assert kind == "clamped" and f.dy_um == 20  # 2 mm/s * 10 ms
    f, _ = g.offset(Measurement(0.02, True, 0.5, 0.9), now=0.021, t_us=0)
    assert f.dy_um == 40  # climbs at the rate limit, from the value actually sent


def test_stale_measurement_is_not_sent_as_fresh():
    g = gate(max_age_s=0.05)
    f, kind = g.offset(Measurement(1.0, True, 0.3, 0.99), now=1.2, t_us=0)
    assert kind == "stale" and f.flags == FLAG_HOLD | FLAG_WATCHDOG and f.dy_um == 0


def test_watchdog_and_heartbeat_frames():
    g = gate()
    w = g.watchdog(7)
    assert w.flags == FLAG_HOLD | FLAG_WATCHDOG and w.dy_um == 0 and w.t_us == 7
    assert g.heartbeat(9).type == TYPE_HEARTBEAT

"""The health check and failsafe alone: why the law may not fly, and the engage/failsafe events and counts."""

from __future__ import annotations

import pytest

from autopilot.health import Failsafe
from autopilot.telemetry import Sample
from autopilot.tick_records import (
    LEVEL_DEBUG,
    LEVEL_ERROR,
    LEVEL_INFO,
    BridgeCounters,
    Records,
)

PERIOD_NS = 20_000_000


def _failsafe(released: str = "trim"):
    records, counters = Records(), BridgeCounters()
    failsafe = Failsafe(period_ns=PERIOD_NS, telemetry_timeout_ticks=4, heartbeat_timeout_s=1.0, released=released,
                        records=records, counters=counters)
    return failsafe, records, counters


def _sample(stamp_ns: int, reason: str | None = None) -> Sample:
    return Sample(201.0, None, stamp_ns, stamp_ns, reason)


@pytest.mark.parametrize(
    ("heartbeat", "airspeed", "pitch", "expected"),
    [
        (None, _sample(0), _sample(0), "no vehicle heartbeat yet"),
        (0, _sample(0), _sample(0), "vehicle heartbeat lost (none for more than 1 s)"),  # at 1.01 s
        (500_000_000, None, _sample(0), "no airspeed telemetry yet"),
        (500_000_000, _sample(1_000_000_000), None, "no pitch telemetry yet"),
        (500_000_000, _sample(1_000_000_000, "airspeed is nan"), _sample(1_000_000_000),
         "freshest airspeed rejected: airspeed is nan"),
        (500_000_000, _sample(1_010_000_000 - 4 * PERIOD_NS), _sample(1_000_000_000), None),  # exactly 4 ticks old
        (500_000_000, _sample(1_000_000_000), _sample(1_010_000_000 - 4 * PERIOD_NS - 1),
         "pitch telemetry stale (older than 4 ticks, 80 ms)"),
    ],
)
def test_reasons_not_to_fly(heartbeat, airspeed, pitch, expected) -> None:
    failsafe, _, _ = _failsafe()
    assert failsafe.check(1_010_000_000, heartbeat, airspeed, pitch) == expected


def test_the_heartbeat_is_fresh_up_to_its_timeout() -> None:
    failsafe, _, _ = _failsafe()
    assert failsafe.vehicle_fresh(1_000_000_000, 0) and not failsafe.vehicle_fresh(1_000_000_001, 0)
    assert not failsafe.vehicle_fresh(0, None)


def test_engage_failsafe_and_waiting_events_and_counts() -> None:
    failsafe, records, counters = _failsafe(released="override released")
    failsafe.disengage("no vehicle heartbeat yet", 1, 0.0)
    failsafe.disengage("no vehicle heartbeat yet", 2, 0.02)  # the same reason: said once
    assert failsafe.engage(3, 0.04) and not failsafe.engage(4, 0.06)  # engages once
    assert failsafe.engaged and failsafe.reason is None
    failsafe.disengage("airspeed telemetry stale", 5, 0.08)
    assert not failsafe.engaged and failsafe.reason == "airspeed telemetry stale"
    assert (counters.engages, counters.failsafes) == (1, 1)
    taken, messages = records.take()
    assert [(p["level"], p["name"]) for _, _, p in taken] == [
        (LEVEL_DEBUG, "waiting"), (LEVEL_INFO, "engage"), (LEVEL_ERROR, "failsafe"),
    ]
    assert messages[2] == "failsafe at t = 0.080 s: airspeed telemetry stale; override released"
    failsafe.stop("signal")
    assert not failsafe.engaged and failsafe.reason == "signal" and records.take() == ([], ())
    assert [mono_ns for _, mono_ns, _ in taken] == [1, 3, 5]

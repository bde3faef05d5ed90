"""A synthetic run written through the real recorder, for tests and benchmarks.

Every channel of ``logs/channels.py`` gets records that follow its schema:
a first-order airspeed/pitch response to setpoint steps, commands with
limits and saturation, loop timing, events, the simulator's true state, and
real MAVLink 2 frames (pymavlink) on ``/mavlink/in`` and ``/mavlink/out``.
The numbers are plausible, not a flight: the committed sample under
``tests/data/`` is meant to be a real lockstep run when one can be flown.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from autopilot.recording import Recorder
from logs import channels as ch

TRIM_AIRSPEED_M_S = 201.0
TRIM_PITCH_RAD = 0.04
ELEVATOR_LIMITS_RAD = (-0.35, 0.35)


@dataclass(frozen=True)
class SyntheticRun:
    rate_hz: float = 50.0
    duration_s: float = 20.0
    seed: int = 1
    airspeed_step_m_s: float = 4.0
    pitch_step_rad: float = 0.05
    tau_airspeed_s: float = 2.0
    tau_pitch_s: float = 0.6
    failsafe_at_s: float | None = 16.0


def synthetic_controller_document() -> dict:
    """A minimal controller document with a correct ``sha256`` (contract 2)."""
    import hashlib
    import json

    body = {"format": "hil-autopilot/controller", "format_version": 1, "rate_hz": 50.0, "synthetic": True}
    canonical = json.dumps(body, sort_keys=True, separators=(",", ":")).encode()
    return {**body, "sha256": hashlib.sha256(canonical).hexdigest()}


def record_synthetic_run(
    recorder: Recorder,
    spec: SyntheticRun = SyntheticRun(),
    *,
    t0_mono_ns: int | None = None,
    pace: Callable[[int], None] | None = None,
) -> int:
    """Record ``spec`` into ``recorder``; returns the number of ticks.

    ``t0_mono_ns`` is the monotonic time of tick 0 (default: now). ``pace``,
    if given, is called with each tick's monotonic time before it is
    recorded (e.g. to sleep until then, to make a run in real time).
    """
    from pymavlink.dialects.v20 import common as mavlink

    mav_in = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    mav_out = mavlink.MAVLink(None, srcSystem=255, srcComponent=191)
    rng = np.random.default_rng(spec.seed)
    dt = 1.0 / spec.rate_hz
    dt_ns = int(round(1e9 / spec.rate_hz))
    n = int(round(spec.duration_s * spec.rate_hz))
    t0 = time.monotonic_ns() if t0_mono_ns is None else t0_mono_ns
    airspeed, pitch = TRIM_AIRSPEED_M_S, TRIM_PITCH_RAD
    x = [0.0, 0.0]
    overruns = 0
    engaged = True
    for k in range(n):
        tick_ns = t0 + k * dt_ns
        if pace is not None:
            pace(tick_ns)
        ft = k * dt
        sp_airspeed = TRIM_AIRSPEED_M_S + (spec.airspeed_step_m_s if ft >= 2.0 else 0.0)
        sp_pitch = TRIM_PITCH_RAD + (spec.pitch_step_rad if ft >= 8.0 else 0.0)
        airspeed += (sp_airspeed - airspeed) * dt / spec.tau_airspeed_s + rng.normal(0.0, 0.02)
        pitch += (sp_pitch - pitch) * dt / spec.tau_pitch_s + rng.normal(0.0, 0.0005)
        arrival = tick_ns - 200_000
        vehicle_us = int(ft * 1e6)
        frames = [
            (mavlink.MAVLink_vfr_hud_message(airspeed, airspeed, 90, 55, 1000.0, 0.0), "VFR_HUD"),
            (mavlink.MAVLink_attitude_message(int(ft * 1000), 0.0, pitch, 0.0, 0.0, 0.0, 0.0), "ATTITUDE"),
        ]
        for msg, name in frames:
            recorder.record_raw(ch.MAVLINK_IN.topic, arrival, bytes(msg.pack(mav_in)))
            recorder.record(
                ch.TELEMETRY.topic,
                arrival,
                {
                    "arrival_mono_ns": arrival,
                    "message": name,
                    "vehicle_time_us": float(vehicle_us),
                    "airspeed_m_s": airspeed if name == "VFR_HUD" else None,
                    "groundspeed_m_s": airspeed if name == "VFR_HUD" else None,
                    "pitch_rad": pitch if name == "ATTITUDE" else None,
                    "pitch_rate_rad_s": 0.0 if name == "ATTITUDE" else None,
                    "roll_rad": 0.0 if name == "ATTITUDE" else None,
                    "altitude_m": 1000.0 if name == "VFR_HUD" else None,
                    "climb_m_s": 0.0 if name == "VFR_HUD" else None,
                    "throttle_pct": 55.0 if name == "VFR_HUD" else None,
                    "accepted": True,
                    "reject_reason": None,
                },
            )
        q = [math.cos(pitch / 2), 0.0, math.sin(pitch / 2), 0.0]
        hil = mavlink.MAVLink_hil_state_quaternion_message(
            vehicle_us, q, 0.0, 0.0, 0.0, 0, 0, 1_000_000, 0, 0, 0, int(airspeed * 100), int(airspeed * 100), 0, 0, 0
        )
        recorder.record_raw(ch.MAVLINK_IN.topic, arrival, bytes(hil.pack(mav_in)))
        recorder.record(
            ch.SIM_TRUE_STATE.topic,
            arrival,
            {
                "arrival_mono_ns": arrival,
                "vehicle_time_us": float(vehicle_us),
                "airspeed_m_s": airspeed,
                "pitch_rad": pitch,
                "pitch_rate_rad_s": 0.0,
                "altitude_m": 1000.0,
                "distance_m": airspeed * ft,
            },
        )
        if spec.failsafe_at_s is not None and engaged and ft >= spec.failsafe_at_s:
            engaged = False
            recorder.record(ch.EVENTS.topic, tick_ns, _event(tick_ns, ch.LEVEL_WARNING, "failsafe", "telemetry stale"))
        if k == 0:
            recorder.record(ch.EVENTS.topic, tick_ns, _event(tick_ns, ch.LEVEL_INFO, "engage", "loop engaged"))
        e = [(sp_airspeed - airspeed) / TRIM_AIRSPEED_M_S, sp_pitch - pitch]
        x = [0.98 * x[0] + dt * e[0], 0.9 * x[1] + dt * e[1]]
        elevator_unlimited = -4.0 * e[1] - 2.0 * x[1]
        throttle_unlimited = 0.55 + 8.0 * e[0] + 1.5 * x[0]
        elevator = min(max(elevator_unlimited, ELEVATOR_LIMITS_RAD[0]), ELEVATOR_LIMITS_RAD[1]) if engaged else 0.0
        throttle = min(max(throttle_unlimited, 0.0), 1.0) if engaged else 0.55
        elevator_norm = 2.0 * (elevator - ELEVATOR_LIMITS_RAD[0]) / (ELEVATOR_LIMITS_RAD[1] - ELEVATOR_LIMITS_RAD[0]) - 1.0
        tick = {"tick": k, "tick_mono_ns": tick_ns, "flight_time_s": ft}
        recorder.record(ch.SETPOINT.topic, tick_ns, {**tick, "airspeed_m_s": sp_airspeed, "pitch_rad": sp_pitch})
        recorder.record(
            ch.CONTROLLER_STATE.topic,
            tick_ns,
            {**tick, "error_model": e, "x": list(x), "measured_airspeed_m_s": airspeed, "measured_pitch_rad": pitch},
        )
        sent = tick_ns + 150_000
        controls = [0.0, elevator_norm, 0.0, throttle] + [0.0] * 12
        out = mavlink.MAVLink_hil_actuator_controls_message(vehicle_us, controls, 0, 1)
        recorder.record_raw(ch.MAVLINK_OUT.topic, sent, bytes(out.pack(mav_out)))
        recorder.record(
            ch.COMMAND.topic,
            sent,
            {
                **tick,
                "engaged": engaged,
                "output": "hil",
                "elevator_rad": elevator,
                "throttle_norm": throttle,
                "elevator_norm": elevator_norm,
                "elevator_pwm_us": None,
                "throttle_pwm_us": None,
                "elevator_unlimited_rad": elevator_unlimited,
                "throttle_unlimited_norm": throttle_unlimited,
                "elevator_saturated": engaged and elevator != elevator_unlimited,
                "throttle_saturated": engaged and throttle != throttle_unlimited,
            },
        )
        lateness_us = float(abs(rng.normal(40.0, 15.0)))
        if k % 397 == 396:
            overruns += 1
            lateness_us += 1.5e6 / spec.rate_hz
        recorder.record(
            ch.LOOP_TIMING.topic,
            sent,
            {
                **tick,
                "deadline_mono_ns": tick_ns,
                "wake_mono_ns": tick_ns + int(lateness_us * 1000),
                "lateness_us": lateness_us,
                "compute_us": 150.0 + float(abs(rng.normal(0.0, 10.0))),
                "telemetry_to_command_us": 350.0 + float(abs(rng.normal(0.0, 10.0))),
                "overruns": overruns,
                "early": k % 3 != 0,
            },
        )
    return n


def _event(mono_ns: int, level: int, name: str, message: str) -> dict:
    return {
        "timestamp": {"sec": mono_ns // 1_000_000_000, "nsec": mono_ns % 1_000_000_000},
        "level": level,
        "message": message,
        "name": name,
        "file": "tests/logs/synthetic.py",
        "line": 0,
    }

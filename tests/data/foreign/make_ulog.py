"""Write sample.ulg: a PX4 ULog made here, from our own simulator's flight tests/data/sample_run.mcap.

    PYTHONPATH=. python tests/data/foreign/make_ulog.py tests/data/foreign/sample.ulg

There is no PX4 here, and pyulog's writer (``ULog.write_ulog``) only writes
back a ULog it has read, so this writes the ULog file format itself, from the
specification (https://docs.px4.io/main/en/dev_log/ulog_file_format.html):
header, flag bits, formats, info, one parameter, subscriptions, data and
one logged text message, with PX4's topic and field names. The values are
the run log's: telemetry (pitch, roll, pitch rate, airspeed) as
vehicle_attitude / vehicle_angular_velocity / airspeed_validated, the
setpoints as tecs_status.equivalent_airspeed_sp and
vehicle_attitude_setpoint.q_d, the commands as vehicle_torque_setpoint.xyz[1]
(= -elevator_norm: PX4's pitch torque is positive nose up) and
vehicle_thrust_setpoint.xyz[0] (= throttle_norm), every second sample
(25 Hz). Times: the simulator's clock (telemetry's vehicle_time_us; a tick at
its flight time on that clock), from 1 s after "boot".
"""

import math
import struct
import sys

import numpy as np

from logs.reader import open_run

MAGIC = b"ULog\x01\x12\x35"
VERSION = 1
HEADER = struct.Struct("<7sBQ")
MSG_HEAD = struct.Struct("<HB")
BOOT_US = 1_000_000

FORMATS = {
    "vehicle_attitude": [("uint64_t", "timestamp"), ("float[4]", "q")],
    "vehicle_angular_velocity": [("uint64_t", "timestamp"), ("float[3]", "xyz")],
    "airspeed_validated": [
        ("uint64_t", "timestamp"),
        ("float", "indicated_airspeed_m_s"),
        ("float", "calibrated_airspeed_m_s"),
        ("float", "true_airspeed_m_s"),
    ],
    "tecs_status": [("uint64_t", "timestamp"), ("float", "equivalent_airspeed_sp")],
    "vehicle_attitude_setpoint": [("uint64_t", "timestamp"), ("float[4]", "q_d")],
    "vehicle_torque_setpoint": [("uint64_t", "timestamp"), ("float[3]", "xyz")],
    "vehicle_thrust_setpoint": [("uint64_t", "timestamp"), ("float[3]", "xyz")],
}


def message(kind: bytes, body: bytes) -> bytes:
    return MSG_HEAD.pack(len(body), kind[0]) + body


def info(key_type: str, key: str, value: bytes) -> bytes:
    k = f"{key_type} {key}".encode()
    return message(b"I", bytes([len(k)]) + k + value)


def quaternion(pitch: float, roll: float = 0.0) -> tuple[float, float, float, float]:
    cp, sp, cr, sr = math.cos(pitch / 2), math.sin(pitch / 2), math.cos(roll / 2), math.sin(roll / 2)
    return (cr * cp, sr * cp, cr * sp, -sr * sp)  # yaw 0, ZYX order


def samples(run):
    tel = run.arrays("/telemetry")
    known = np.isfinite(tel["vehicle_time_us"])  # VFR_HUD has no stamp: interpolate by arrival
    tel["vehicle_time_us"] = np.interp(
        tel["arrival_mono_ns"], tel["arrival_mono_ns"][known], tel["vehicle_time_us"][known]
    )
    sp, cmd = run.arrays("/setpoint"), run.arrays("/command")
    # the vehicle (simulated) clock: telemetry's own stamps; a tick's is that of the latest telemetry it had
    latest = np.searchsorted(tel["arrival_mono_ns"], sp["tick_mono_ns"][0], side="right") - 1
    engage_us = tel["vehicle_time_us"][latest] - sp["flight_time_s"][0] * 1e6
    t0 = tel["vehicle_time_us"][0]

    def us(a):
        t = a["vehicle_time_us"] if "vehicle_time_us" in a else engage_us + a["flight_time_s"] * 1e6
        return (BOOT_US + np.round(t - t0)).astype(np.int64)

    att = {k: v[tel["message"] == "ATTITUDE"] for k, v in tel.items()}
    hud = {k: v[tel["message"] == "VFR_HUD"] for k, v in tel.items()}
    pitch_roll = zip(att["pitch_rad"], att["roll_rad"], strict=True)
    yield "vehicle_attitude", us(att), [quaternion(p, r) for p, r in pitch_roll]
    yield "vehicle_angular_velocity", us(att), [(0.0, q, 0.0) for q in att["pitch_rate_rad_s"]]
    yield "airspeed_validated", us(hud), [(a, a, a) for a in hud["airspeed_m_s"]]
    yield "tecs_status", us(sp), [(a,) for a in sp["airspeed_m_s"]]
    yield "vehicle_attitude_setpoint", us(sp), [quaternion(p) for p in sp["pitch_rad"]]
    yield "vehicle_torque_setpoint", us(cmd), [(0.0, -e, 0.0) for e in cmd["elevator_norm"]]
    yield "vehicle_thrust_setpoint", us(cmd), [(t, 0.0, 0.0) for t in cmd["throttle_norm"]]


def main(run_path: str, out: str) -> None:
    run = open_run(run_path)
    parts = [HEADER.pack(MAGIC, VERSION, BOOT_US), message(b"B", bytes(16) + bytes(24))]
    for name, fields in FORMATS.items():
        parts.append(message(b"F", f"{name}:{''.join(f'{t} {n};' for t, n in fields)}".encode()))
    parts.append(info("char[3]", "sys_name", b"PX4"))
    parts.append(info("char[16]", "ver_sw", b"sample-made-here"))
    parts.append(
        message(b"P", bytes([len(b"float FW_AIRSPD_TRIM")]) + b"float FW_AIRSPD_TRIM" + struct.pack("<f", 201.0))
    )
    ids = {name: i for i, name in enumerate(FORMATS)}
    for name, i in ids.items():
        parts.append(message(b"A", struct.pack("<BH", 0, i) + name.encode()))
    rows = []
    for name, t_us, values in samples(run):
        for t, v in list(zip(t_us, values, strict=True))[::2]:
            rows.append((int(t), ids[name], struct.pack(f"<HQ{len(v)}f", ids[name], t, *v)))
    rows.sort(key=lambda r: (r[0], r[1]))
    parts.extend(message(b"D", body) for _, _, body in rows)
    parts.append(
        message(b"L", struct.pack("<BQ", ord("6"), rows[-1][0]) + b"sample made from tests/data/sample_run.mcap")
    )
    with open(out, "xb") as f:
        f.write(b"".join(parts))


if __name__ == "__main__":
    main(sys.argv[2] if len(sys.argv) > 2 else "tests/data/sample_run.mcap", sys.argv[1])

"""Fly ArduPlane SITL briefly (run through run-sitl, see README.md here); argv[1]: MAVLink URL (default SITL_GCS_URL).

Takeoff, then CRUISE with two airspeed target changes (MAV_CMD_DO_CHANGE_SPEED), then
FBWA with two pitch demands from an RC2 override. SITL writes the .BIN under
$SITL_DIR/logs; ``shrink_dataflash.py`` keeps the message types the importer reads.
"""

import os
import sys
import time

from pymavlink import mavutil

URL = sys.argv[1] if len(sys.argv) > 1 else os.environ["SITL_GCS_URL"]
m = mavutil.mavlink_connection(URL, source_system=255)
m.wait_heartbeat(timeout=60)
m.mav.request_data_stream_send(m.target_system, m.target_component, mavutil.mavlink.MAV_DATA_STREAM_ALL, 10, 1)


def mode(n):
    m.mav.set_mode_send(m.target_system, mavutil.mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, n)


def speed(v):
    m.mav.command_long_send(
        m.target_system, m.target_component, mavutil.mavlink.MAV_CMD_DO_CHANGE_SPEED, 0, 0, v, -1, 0, 0, 0, 0
    )


def wait(seconds, rc2=None):
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        if rc2 is not None:
            m.mav.rc_channels_override_send(m.target_system, m.target_component, 0, rc2, 0, 0, 0, 0, 0, 0)
        m.recv_match(blocking=True, timeout=0.1)


time.sleep(15)  # EKF settles
mode(13)
m.mav.command_long_send(
    m.target_system, m.target_component, mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0
)
wait(25)
mode(7)
wait(10)
speed(26)
wait(12)
speed(20)
wait(12)
mode(5)
wait(6, rc2=1500)
wait(6, rc2=1650)
wait(6, rc2=1350)
wait(2, rc2=1500)
print("flown", file=sys.stderr)

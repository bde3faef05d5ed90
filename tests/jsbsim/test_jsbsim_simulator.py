"""The JSBSim vehicle behind the MAVLink simulator: lockstep over real UDP with a pymavlink client.

``design/aircraft/c172p.toml`` says ``[simulator] fdm = "jsbsim"``; the simulator
flies the trimmed nonlinear c172p with the same wire as the linear vehicle.
"""

from __future__ import annotations

import time

import pytest
from pymavlink import mavutil

pytest.importorskip("jsbsim")

from design.aircraft_file import builtin_aircraft_path, parse_aircraft, read_aircraft_file
from hil.sim import SimConfig, run_simulator_thread
from hil.sim.errors import SimError
from hil.sim.flight_model import flight_model
from hil.sim.jsbsim_vehicle import JSBSimVehicle

mavlink = mavutil.mavlink
LEAVE_ALONE = 65535


class _Client:
    def __init__(self, url: str) -> None:
        self.conn = mavutil.mavlink_connection(url, source_system=255, source_component=191)

    def frame(self) -> dict:
        """The messages of one lockstep frame, by type, up to its HIL_STATE_QUATERNION."""
        out = {}
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline:
            msg = self.conn.recv_match(blocking=True, timeout=0.5)
            if msg is None or msg.get_type() == "BAD_DATA":
                continue
            out[msg.get_type()] = msg
            if msg.get_type() == "HIL_STATE_QUATERNION":
                return out
        raise AssertionError("no lockstep frame within 10 s")


@pytest.mark.slow
def test_the_simulator_flies_the_jsbsim_c172p_in_lockstep_over_udp():
    aircraft = read_aircraft_file(builtin_aircraft_path("c172p"))
    elevator, throttle = aircraft.input("elevator"), aircraft.input("throttle")
    config = SimConfig(aircraft=aircraft, lockstep=True, turbulence="off", sensor_noise=False, lockstep_timeout_s=10.0)
    with run_simulator_thread(config) as sim:
        assert isinstance(sim.vehicle, JSBSimVehicle)
        client = _Client(sim.connect_url)
        client.conn.mav.heartbeat_send(mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        frames = []
        controls = [0.0] * 16
        controls[1] = elevator.trim  # the wire's -1..1 spans the file's elevator range [-1, 1]
        controls[3] = throttle.trim + 0.05
        for k in range(300):
            frame = client.frame()
            frames.append(frame)
            if k < 50:
                client.conn.mav.rc_channels_override_send(1, 1, *([LEAVE_ALONE] * 8))
            else:
                client.conn.mav.hil_actuator_controls_send(frame["HIL_STATE_QUATERNION"].time_usec, controls, 0, 1)
        stats = sim.stats()
    assert stats["lockstep_timeouts"] == 0 and stats["rejected_total"] == 0
    trim_ias = aircraft.output("airspeed").trim
    level = frames[49]
    assert level["VFR_HUD"].airspeed == pytest.approx(trim_ias, abs=0.05), "VFR_HUD airspeed is indicated"
    assert level["HIL_STATE_QUATERNION"].ind_airspeed / 100 == pytest.approx(trim_ias, abs=0.05)
    assert level["HIL_STATE_QUATERNION"].true_airspeed / 100 > trim_ias + 2.0, "true above indicated at 4000 ft"
    assert abs(level["VFR_HUD"].climb) < 0.1
    assert level["VFR_HUD"].alt == pytest.approx(1219.2, abs=0.5)
    assert frames[-1]["VFR_HUD"].airspeed > trim_ias + 0.3, "more throttle, faster"
    assert frames[-1]["VFR_HUD"].throttle == round(100 * (throttle.trim + 0.05))


JSBSIM_TABLE = (
    '[simulator.jsbsim]\nmodel = "c172p"\nairspeed_m_s = 51.44444444444445\n'
    'airspeed_kind = "indicated"\naltitude_m = 1219.2\n'
)


@pytest.mark.parametrize(
    "old, new, message",
    [
        ('fdm = "jsbsim"', 'fdm = "yasim"', r"simulator\.fdm: got 'yasim'; allowed: 'jsbsim' or 'linear'"),
        (
            "altitude_m = 1219.2\n",
            "altitude_m = -5.0\n",
            r"simulator\.jsbsim\.altitude_m: got -5\.0; allowed: a finite number >= 0",
        ),
        (
            'airspeed_kind = "indicated"\n',
            "",
            r"simulator\.jsbsim\.airspeed_kind: missing; allowed: 'equivalent' or 'indicated' or 'true'",
        ),
        (JSBSIM_TABLE, "", r"simulator\.jsbsim: missing \(fdm = 'jsbsim' needs it\)"),
        (
            "airspeed_m_s = 51.44444444444445\n",
            "airspeed_m_s = 5000.0\n",
            r"airspeed 5000\.0 m/s is outside \[1, 1500\] m/s",
        ),
    ],
)
def test_the_flight_model_table_is_checked(old, new, message):
    text = builtin_aircraft_path("c172p").read_text()
    assert JSBSIM_TABLE in text
    chosen = flight_model(parse_aircraft(text))
    assert chosen.fdm == "jsbsim" and chosen.model == "c172p" and chosen.condition.airspeed_kind == "indicated"
    start = text.index("[simulator.jsbsim]")
    broken = text[:start] + text[start:].replace(old, new, 1) if old != 'fdm = "jsbsim"' else text.replace(old, new)
    with pytest.raises(SimError, match=message):
        flight_model(parse_aircraft(broken))

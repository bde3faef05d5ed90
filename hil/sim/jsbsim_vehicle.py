"""The JSBSim airframe behind the simulated vehicle's step interface (:class:`hil.sim.vehicle.Vehicle`'s).

``JSBSimVehicle`` loads the model with its directives stripped
(:mod:`hil.jsbsim.models`), trims it straight and level at the condition with
JSBSim's FGTrim, and then steps the nonlinear model at ``physics_rate_hz``
(JSBSim's own ``dt``). The same calls as the linear vehicle:
``set_commands(elevator=, throttle=)`` in the aircraft file's engineering
units, ``step(count)``, ``snapshot()`` (a :class:`hil.sim.vehicle.VehicleState`),
``time_us``, ``steps``, ``true_airspeed_pitch()``, and per input an actuator
view with ``signal``, ``command``, ``position`` and ``clipped_commands``.

Commands: the elevator is the total pitch command of the aircraft file
(``fcs/elevator-cmd-norm + fcs/pitch-trim-cmd-norm``, the pitch trim held at
its trimmed value), the throttle goes to every engine. Both are clipped to the
file's limits (counted). The dynamics between a command and its effect are
the model's own (FCS, engine); no lag is added here.

Telemetry from the model's own properties: true airspeed
(``velocities/vtrue-kts``), indicated = calibrated (``velocities/vc-kts``),
equivalent, pitch, pitch rate, angle of attack, flight-path angle, climb
rate (``velocities/h-dot-fps``), altitude above MSL, geodetic position,
ground track and speed. The measured airspeed and pitch pass through the
aircraft file's sensor models (noise, bias, delay), seeded; the airspeed the
sensor sees is the file's airspeed kind.

Turbulence: JSBSim's MIL-F-8785C Dryden model (``atmosphere/turb-type`` 3),
seeded by ``atmosphere/randomseed``, at named levels: ``light`` = 15 kt wind
at 20 ft with probability of exceedance 1e-2 (JSBSim severity index 3),
``moderate`` = 30 kt, 1e-3 (4), ``severe`` = 45 kt, 1e-5 (6) (MIL-F-8785C's
low-altitude intensities).

Not done: the paper's impulse disturbance on JSBSim (:meth:`apply_impulse`
refuses it with a :class:`~hil.sim.errors.SimError`, which the simulator
reports to the sender as for any refused impulse).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from design.aircraft_file import Aircraft, Signal
from hil.jsbsim.condition import FOOT_M, KNOT_M_S, SPEED_PROPERTY_KTS, FlightCondition
from hil.jsbsim.models import MessageLog, open_fdm, prepared_model
from hil.jsbsim.trim import TrimResult, trim
from hil.sim.errors import SimError
from hil.sim.sensors import Sensor
from hil.sim.settings import TURBULENCE_LEVELS, VehicleSettings
from hil.sim.vehicle import VehicleState

#: JSBSim turbulence per level: (wind at 20 ft AGL in knots, MIL-F-8785C severity index).
TURBULENCE = {"light": (15.0, 3), "moderate": (30.0, 4), "severe": (45.0, 6)}
_MILSPEC_DRYDEN = 3


class CommandedInput:
    """One input as the vehicle sees it: the clipped command, and the position JSBSim was given."""

    __slots__ = ("clipped_commands", "command", "position", "signal")

    def __init__(self, signal: Signal) -> None:
        self.signal = signal
        self.command = signal.trim
        self.position = signal.trim
        self.clipped_commands = 0

    def set_command(self, value: float) -> float:
        lo, hi = self.signal.min, self.signal.max
        if value < lo or value > hi:
            self.clipped_commands += 1
            value = lo if value < lo else hi
        self.command = self.position = value
        return value


class JSBSimVehicle:
    """A trimmed JSBSim model stepped like :class:`hil.sim.vehicle.Vehicle`."""

    def __init__(
        self,
        aircraft: Aircraft,
        settings: VehicleSettings,
        *,
        model: str,
        condition: FlightCondition,
        physics_rate_hz: float,
        turbulence: str = "off",
        sensor_noise: bool = False,
        seed: int = 0,
    ) -> None:
        if turbulence not in TURBULENCE_LEVELS:
            raise SimError(f"turbulence: got {turbulence!r}, allowed {list(TURBULENCE_LEVELS)}")
        self.aircraft = aircraft
        self.dt_s = 1.0 / physics_rate_hz
        self._step_us = 1e6 / physics_rate_hz
        self.elevator = CommandedInput(aircraft.input("elevator"))
        self.throttle = CommandedInput(aircraft.input("throttle"))
        self._airspeed_signal = aircraft.output("airspeed")
        self._kind = condition.airspeed_kind
        with prepared_model(model) as prepared:  # JSBSim has read every file once loaded and trimmed
            self._fdm, self.trim_result = self._start(prepared, condition, settings, physics_rate_hz, turbulence, seed)
        self._engines = self.trim_result.engines
        self.elevator.set_command(self.trim_result.elevator_norm)
        self.throttle.set_command(self.trim_result.throttle_norm)
        self.steps = 0
        self._height0_m = self._altitude_m()
        self._speed_prev = self._fdm["velocities/vtrue-kts"] * KNOT_M_S
        self._accel = 0.0
        rngs = [np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(2)]
        no_noise = {"noise_std": 0.0, "bias": 0.0, "delay_s": 0.0}
        self._sensors = []
        for name, initial, rng in (
            ("airspeed", self._speed(self._kind), rngs[0]),
            ("pitch", self._fdm["attitude/theta-rad"], rngs[1]),
        ):
            sensor_settings = settings.sensors[name] if sensor_noise else type(settings.sensors[name])(**no_noise)
            self._sensors.append(Sensor(sensor_settings, dt_s=self.dt_s, initial=initial, rng=rng))

    def _start(
        self,
        prepared: Any,
        condition: FlightCondition,
        settings: VehicleSettings,
        physics_rate_hz: float,
        turbulence: str,
        seed: int,
    ) -> tuple[Any, TrimResult]:
        log = MessageLog()
        fdm = open_fdm(prepared, log)
        fdm.set_dt(1.0 / physics_rate_hz)
        fdm["ic/lat-geod-deg"] = settings.latitude_deg
        fdm["ic/long-gc-deg"] = settings.longitude_deg
        fdm["atmosphere/randomseed"] = int(seed) % 2**31
        result = trim(fdm, prepared.source.name, condition, log)
        if turbulence != "off":
            wind_kt, severity = TURBULENCE[turbulence]
            fdm["atmosphere/turb-type"] = _MILSPEC_DRYDEN
            fdm["atmosphere/turbulence/milspec/windspeed_at_20ft_AGL-fps"] = wind_kt * KNOT_M_S / FOOT_M
            fdm["atmosphere/turbulence/milspec/severity"] = severity
        return fdm, result

    def close(self) -> None:
        """Release the model (its private root was removed once it was loaded)."""
        self._fdm = None

    def __enter__(self) -> JSBSimVehicle:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def time_us(self) -> int:
        return round(self.steps * self._step_us)

    def set_commands(self, *, elevator: float | None = None, throttle: float | None = None) -> None:
        """Command the elevator (total pitch command) and throttle, engineering units, clipped to the limits."""
        for channel, value in ((self.elevator, elevator), (self.throttle, throttle)):
            if value is None:
                continue
            if not math.isfinite(value):
                raise SimError(f"{channel.signal.name} command must be finite, got {value!r}")
            channel.set_command(value)

    def apply_impulse(self, e0: Sequence[float]) -> None:
        """Refused: the paper's impulse disturbance is not mapped onto a JSBSim model (yet)."""
        raise SimError(
            f"impulse e0 {list(e0)!r} refused: the paper's impulse disturbance is not mapped onto the JSBSim model"
        )

    def step(self, count: int = 1) -> None:
        """Advance ``count`` JSBSim steps with the commands held."""
        fdm = self._fdm
        fdm["fcs/elevator-cmd-norm"] = self.elevator.command - self.trim_result.pitch_trim_norm
        for i in range(self._engines):
            fdm[f"fcs/throttle-cmd-norm[{i}]"] = self.throttle.command
        speed_prop = SPEED_PROPERTY_KTS[self._kind]
        airspeed = np.empty(count)
        pitch = np.empty(count)
        before = self._speed_prev
        for k in range(count):
            if not fdm.run():
                raise SimError(f"JSBSim stopped at step {self.steps + k}")
            airspeed[k] = fdm[speed_prop] * KNOT_M_S
            pitch[k] = fdm["attitude/theta-rad"]
            if k == count - 2:
                before = fdm["velocities/vtrue-kts"] * KNOT_M_S
        self.steps += count
        now = fdm["velocities/vtrue-kts"] * KNOT_M_S
        self._accel = (now - before) / self.dt_s
        self._speed_prev = now
        self._sensors[0].push(airspeed)
        self._sensors[1].push(pitch)

    def _speed(self, kind: str) -> float:
        return self._fdm[SPEED_PROPERTY_KTS[kind]] * KNOT_M_S

    def _altitude_m(self) -> float:
        return self._fdm["position/h-sl-ft"] * FOOT_M

    def true_airspeed_pitch(self) -> tuple[float, float]:
        """True airspeed (m/s) and pitch (rad) now, without reading the sensors."""
        return self._speed("true"), self._fdm["attitude/theta-rad"]

    def snapshot(self) -> VehicleState:
        """The state now, from the model's own properties (reads each sensor once)."""
        fdm = self._fdm
        altitude = self._altitude_m()
        return VehicleState(
            time_us=self.time_us,
            airspeed_m_s=self._speed("true"),
            indicated_airspeed_m_s=self._speed("indicated"),
            measured_airspeed_m_s=self._sensors[0].read(),
            pitch_rad=fdm["attitude/theta-rad"],
            measured_pitch_rad=self._sensors[1].read(),
            pitch_rate_rad_s=fdm["velocities/q-rad_sec"],
            alpha_rad=fdm["aero/alpha-rad"],
            gamma_rad=fdm["flight-path/gamma-rad"],
            climb_m_s=fdm["velocities/h-dot-fps"] * FOOT_M,
            altitude_m=altitude,
            height_above_start_m=altitude - self._height0_m,
            latitude_deg=fdm["position/lat-geod-deg"],
            longitude_deg=fdm["position/long-gc-deg"],
            course_deg=math.degrees(fdm["flight-path/psi-gt-rad"]) % 360.0,
            groundspeed_m_s=fdm["velocities/vg-fps"] * FOOT_M,
            acceleration_m_s2=self._accel,
            elevator_rad=self.elevator.position,
            throttle_norm=fdm["fcs/throttle-pos-norm[0]"],
            elevator_command=self.elevator.command,
            throttle_command=self.throttle.command,
        )

    def equivalent_airspeed_m_s(self) -> float:
        """Equivalent airspeed now (m/s)."""
        return self._speed("equivalent")

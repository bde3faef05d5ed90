"""The simulated airframe: linear longitudinal model about trim, stepped exactly.

State ``x`` in the aircraft file's model units (paper: ``[v, alpha, q, theta]``,
``v = (V - V0) / V0`` with ``V0`` the airspeed output's ``per_model_unit``,
201 m/s for the paper's aircraft; angles rad). Per physics step of ``dt`` s::

    x[k+1] = Ad x[k] + Bd [u[k]; v_g[k]; alpha_g[k]]        zero-order hold, exact

with ``u`` the actuator positions' deviations from trim (model units) and the
gusts entering through ``E = -F[:, (v, alpha)]`` (the aerodynamics see the
air-relative speed and angle of attack). Outputs::

    y = H x + w                           w: impulse output disturbance, paper (3)
    engineering = trim + per_model_unit * y
    indicated airspeed (m/s) = trim + per_model_unit * (y_airspeed - v_g)   air-relative

Implementation: the plant, the gust filters and the impulse-disturbance
filters form one linear system ``z = [x; x_gust; x_dist]`` stepped exactly
(``z[k+1] = Phi z[k] + Gamma [u[k]; xi[k]]``, ``xi`` the gust filters' white
noise); a run of up to ``chunk_steps`` steps with the actuator positions known
for each step (actuators do not depend on the plant) is one matrix product
with the lifted matrices ``[z_k; C_o z_k] = Phi^k z_0 + sum_j Phi^(k-1-j) Gamma v_j``,
so the result is the same as stepping one by one.

Kinematics (no wind mean, wings level, straight course): flight-path angle
``gamma = theta_eng - alpha_eng`` with ``alpha_eng = pitch trim + alpha`` (the trim
is level flight, so trim pitch = trim angle of attack); ``h' = V sin gamma``,
``s' = V cos gamma`` with ``V`` the true airspeed in m/s, integrated with the
trapezoidal rule at the physics rate.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from design.aircraft_file import Aircraft
from hil.sim.actuators import Actuator
from hil.sim.discretize import zoh
from hil.sim.disturbance import ImpulseDisturbance
from hil.sim.errors import SimError
from hil.sim.sensors import Sensor
from hil.sim.settings import SensorSettings, VehicleSettings
from hil.sim.turbulence import DrydenTurbulence

EARTH_RADIUS_M = 6_371_000.0
#: An impulse disturbance that would move an output more than this (model units: 100 % of the trim speed,
#: 1 rad) from trim at once is refused; unbounded impulses overflow the telemetry fields (int32 degE7, mm).
MAX_DISTURBED_OUTPUT = 1.0
GRAVITY_M_S2 = 9.80665

_NO_SENSOR = SensorSettings(noise_std=0.0, bias=0.0, delay_s=0.0)


#: Step counts up to this get a contiguous copy of their block of the lifted matrix.
_CACHED_COUNTS = 16

def _turbulence(
    settings: VehicleSettings, level: str, airspeed_m_s: float, dt_s: float, seed: np.random.SeedSequence
) -> DrydenTurbulence | None:
    """The Dryden gusts at the named level, or ``None`` when that level is calm."""
    sigma = settings.turbulence_sigma_m_s(level)
    if sigma <= 0.0:
        return None
    return DrydenTurbulence(
        sigma_m_s=sigma,
        airspeed_m_s=airspeed_m_s,
        length_scale_u_m=settings.length_scale_u_m,
        length_scale_w_m=settings.length_scale_w_m,
        dt_s=dt_s,
        rng=np.random.default_rng(seed),
    )


class VehicleState(NamedTuple):
    """Everything telemetry needs at one physics instant (engineering units).

    Pitch positive nose up; elevator positive trailing edge down; throttle
    0..1; climb positive up; course in degrees from north.
    """

    time_us: int
    airspeed_m_s: float            # true airspeed (inertial speed, no mean wind)
    indicated_airspeed_m_s: float  # air-relative, before sensor imperfections
    measured_airspeed_m_s: float   # what the airspeed sensor reads
    pitch_rad: float               # true
    measured_pitch_rad: float
    pitch_rate_rad_s: float
    alpha_rad: float
    gamma_rad: float
    climb_m_s: float
    altitude_m: float              # above mean sea level
    height_above_start_m: float
    latitude_deg: float
    longitude_deg: float
    course_deg: float
    groundspeed_m_s: float
    acceleration_m_s2: float       # dV/dt
    elevator_rad: float            # position
    throttle_norm: float           # position
    elevator_command: float
    throttle_command: float


class Vehicle:
    """The airframe: plant, actuators, turbulence, impulse disturbance, sensors, kinematics."""

    def __init__(
        self,
        aircraft: Aircraft,
        settings: VehicleSettings,
        *,
        physics_rate_hz: float,
        turbulence: str,
        sensor_noise: bool,
        actuator_lags: bool,
        seed: int,
        chunk_steps: int = 10,
    ) -> None:
        self.aircraft = aircraft
        self.dt_s = 1.0 / physics_rate_hz
        self._step_us = 1e6 / physics_rate_hz
        names = list(aircraft.state_names)
        for needed in ("v", "alpha", "q"):
            if needed not in names:
                raise SimError(f"{aircraft.source}: model.state_names must include {needed!r} for the simulator, got {names}")
        self._iv, self._ia, self._iq = names.index("v"), names.index("alpha"), names.index("q")
        self.elevator = self._actuator(aircraft, "elevator", settings.elevator_time_constant_s, actuator_lags)
        self.throttle = self._actuator(aircraft, "throttle", settings.throttle_time_constant_s, actuator_lags)
        self._inputs = [self.elevator if s.name == "elevator" else self.throttle for s in aircraft.inputs]
        try:
            self._airspeed = aircraft.output("airspeed")
            self._pitch = aircraft.output("pitch")
        except ValueError as exc:
            raise SimError(f"the simulator needs outputs named 'airspeed' and 'pitch': {exc}") from exc
        out_names = [s.name for s in aircraft.outputs]
        self._ias, self._ipitch = out_names.index("airspeed"), out_names.index("pitch")
        self.v0_m_s = self._airspeed.per_model_unit
        seeds = np.random.SeedSequence(seed).spawn(1 + len(out_names))
        self._turbulence = _turbulence(settings, turbulence, self._airspeed.trim, self.dt_s, seeds[0])
        self.disturbance = ImpulseDisturbance(settings.impulse_filters, out_names, dt_s=self.dt_s)
        self._build_step(aircraft, chunk_steps)
        self._sensors = [
            Sensor(
                settings.sensors[name] if sensor_noise else _NO_SENSOR,
                dt_s=self.dt_s,
                initial=aircraft.output(name).trim,
                rng=np.random.default_rng(seeds[1 + i]),
            )
            for i, name in enumerate(out_names)
        ]
        self._out_trim = np.array([s.trim for s in aircraft.outputs])
        self._out_scale = np.array([s.per_model_unit for s in aircraft.outputs])
        self.steps = 0
        self._course_rad = math.radians(settings.course_deg)
        self._lat0, self._lon0 = settings.latitude_deg, settings.longitude_deg
        self._alt0 = settings.altitude_m
        self._height_m = 0.0
        self._distance_m = 0.0
        self._out = np.zeros(self._n_out)
        speed = self._airspeed.trim
        self._motion = (speed, 0.0, speed)
        self._accel = 0.0

    def _actuator(self, aircraft: Aircraft, name: str, tau_s: float, lagged: bool) -> Actuator:
        try:
            signal = aircraft.input(name)
        except ValueError as exc:
            raise SimError(f"the simulator needs inputs named 'elevator' and 'throttle': {exc}") from exc
        return Actuator(signal, time_constant_s=tau_s, dt_s=self.dt_s, lagged=lagged)

    def _build_step(self, aircraft: Aircraft, chunk_steps: int) -> None:
        """Assemble ``Phi, Gamma, C_o`` of ``z`` and their lifted form for ``chunk_steps`` steps."""
        n, m = aircraft.G.shape
        turb = self._turbulence
        ng = 3 if turb is not None else 0
        dist = self.disturbance
        nd = dist.phi.shape[0]
        nz = n + ng + nd
        b_aug = np.hstack([aircraft.G, -aircraft.F[:, [self._iv, self._ia]]])
        ad, bd = zoh(aircraft.F, b_aug, self.dt_s)
        phi = np.zeros((nz, nz))
        phi[:n, :n] = ad
        nv = m + ng
        gamma = np.zeros((nz, nv))
        gamma[:n, :m] = bd[:, :m]
        if turb is not None:
            gust_model = turb.c / self.v0_m_s  # [v_g, alpha_g] = gust_model x_gust
            phi[:n, n:n + ng] = bd[:, m:] @ gust_model
            phi[n:n + ng, n:n + ng] = turb.ad
            gamma[n:n + ng, m:] = turb.noise_gain
        phi[n + ng:, n + ng:] = dist.phi
        # output rows: y_true (m), y_sensed (m: airspeed air-relative), alpha (1)
        c_out = np.zeros((2 * m + 1, nz))
        c_out[:m, :n] = aircraft.H
        c_out[:m, n + ng:] = dist.c
        c_out[m:2 * m] = c_out[:m]
        if turb is not None:
            c_out[m + self._ias, n:n + ng] -= gust_model[0]
        c_out[2 * m, self._ia] = 1.0
        rows = nz + c_out.shape[0]
        lifted = np.zeros((rows * chunk_steps, nz + nv * chunk_steps))
        powers = [np.eye(nz)]
        for _ in range(chunk_steps):
            powers.append(phi @ powers[-1])
        for k in range(1, chunk_steps + 1):
            r = slice(rows * (k - 1), rows * k)
            lifted[r, :nz] = np.vstack([powers[k], c_out @ powers[k]])
            for j in range(k):
                block = powers[k - 1 - j] @ gamma
                lifted[r, nz + nv * j:nz + nv * (j + 1)] = np.vstack([block, c_out @ block])
        self._n, self._m, self._nz, self._nv, self._ng = n, m, nz, nv, ng
        self._n_out = c_out.shape[0]
        self._rows = rows
        self._chunk = chunk_steps
        self._lifted = lifted
        #: contiguous copies of the leading blocks of ``lifted`` for short runs (up to
        #: ``_CACHED_COUNTS`` steps, about 1 MB in all), by step count
        self._lifted_by_count: dict[int, np.ndarray] = {chunk_steps: lifted}
        self._c_out = c_out
        self._dist_slice = slice(n + ng, nz)
        self._z = np.zeros(nz)

    @property
    def time_us(self) -> int:
        """Simulated time of the current state, microseconds since start."""
        return int(round(self.steps * self._step_us))

    @property
    def state(self) -> np.ndarray:
        """Copy of the model state ``x`` (model units)."""
        return self._z[: self._n].copy()

    def outputs_model(self) -> np.ndarray:
        """``y = H x + w`` now (model units, aircraft output order)."""
        return self._out[: self._m].copy()

    def true_airspeed_pitch(self) -> tuple[float, float]:
        """True airspeed (m/s) and pitch (rad) now, without reading the sensors."""
        return self._motion[2], self._pitch.trim + self._pitch.per_model_unit * float(self._out[self._ipitch])

    def set_commands(self, *, elevator: float | None = None, throttle: float | None = None) -> None:
        """Command actuator positions in engineering units (finite; clipped to limits)."""
        for actuator, value in ((self.elevator, elevator), (self.throttle, throttle)):
            if value is None:
                continue
            if not math.isfinite(value):
                raise SimError(f"{actuator.signal.name} command must be finite, got {value!r}")
            actuator.set_command(value)

    def apply_impulse(self, e0: Sequence[float]) -> None:
        """The paper's impulse disturbance ``e0`` (model units·s, one per output), now."""
        if len(e0) != self._m or not all(math.isfinite(v) for v in e0):
            raise SimError(f"impulse e0 must be {self._m} finite numbers, got {list(e0)!r}")
        for i, value in enumerate(e0):
            if value != 0.0 and not self.disturbance.has_filter(i):
                name = self.aircraft.outputs[i].name
                raise SimError(f"no impulse-disturbance filter for output {name!r} in [simulator.impulse_disturbance]")
        z = self._z.copy()
        z[self._dist_slice] += self.disturbance.b @ np.asarray(e0, dtype=float)
        out = self._c_out @ z
        if not np.all(np.abs(out[: self._m]) <= MAX_DISTURBED_OUTPUT):
            raise SimError(
                f"impulse e0 {list(e0)!r} refused: it would move the outputs to {out[: self._m].tolist()} "
                f"model units, allowed within +-{MAX_DISTURBED_OUTPUT:g}"
            )
        self._z, self._out = z, out

    def step(self, count: int = 1) -> None:
        """Advance ``count`` physics steps."""
        while count > 0:
            chunk = min(count, self._chunk)
            self._advance(chunk)
            count -= chunk

    def _advance(self, count: int) -> None:
        nz, nv, m = self._nz, self._nv, self._m
        stacked = np.empty(nz + nv * count)
        stacked[:nz] = self._z
        inputs = stacked[nz:].reshape(count, nv)
        for j, actuator in enumerate(self._inputs):
            inputs[:, j] = actuator.advance(count)
        if self._turbulence is not None:
            inputs[:, m:] = self._turbulence.draw(count)
        rows = self._rows
        lifted = self._lifted_by_count.get(count)
        if lifted is None:
            lifted = self._lifted[: rows * count, : nz + nv * count]
            if count <= _CACHED_COUNTS:
                lifted = self._lifted_by_count[count] = np.ascontiguousarray(lifted)
        result = (lifted @ stacked).reshape(count, rows)
        self._z = result[-1, :nz].copy()
        outs = result[:, nz:]
        self._out = outs[-1].copy()
        self.steps += count
        self._integrate_kinematics(outs)
        sensed = self._out_trim + self._out_scale * outs[:, m:2 * m]
        for i, sensor in enumerate(self._sensors):
            sensor.push(sensed[:, i])

    def _integrate_kinematics(self, outs: np.ndarray) -> None:
        air, pitch = self._airspeed, self._pitch
        speed = air.trim + air.per_model_unit * outs[:, self._ias]
        gamma = pitch.per_model_unit * outs[:, self._ipitch] - outs[:, 2 * self._m]
        horizontal = speed * np.cos(gamma)
        vertical = speed * np.sin(gamma)
        prev_h, prev_v, prev_speed = self._motion
        dt = self.dt_s
        self._distance_m += dt * (0.5 * prev_h + float(horizontal.sum()) - 0.5 * float(horizontal[-1]))
        self._height_m += dt * (0.5 * prev_v + float(vertical.sum()) - 0.5 * float(vertical[-1]))
        before = float(speed[-2]) if len(speed) > 1 else prev_speed
        self._accel = (float(speed[-1]) - before) / dt
        self._motion = (float(horizontal[-1]), float(vertical[-1]), float(speed[-1]))

    def _gamma_rad(self) -> float:
        return self._pitch.per_model_unit * float(self._out[self._ipitch]) - float(self._out[2 * self._m])

    def snapshot(self) -> VehicleState:
        """The state now, for telemetry (reads each sensor once)."""
        horizontal, vertical, speed = self._motion
        north = self._distance_m * math.cos(self._course_rad)
        east = self._distance_m * math.sin(self._course_rad)
        lat = self._lat0 + math.degrees(north / EARTH_RADIUS_M)
        lon = self._lon0 + math.degrees(east / (EARTH_RADIUS_M * math.cos(math.radians(self._lat0))))
        air, pitch = self._airspeed, self._pitch
        return VehicleState(
            time_us=self.time_us,
            airspeed_m_s=speed,
            indicated_airspeed_m_s=air.trim + air.per_model_unit * float(self._out[self._m + self._ias]),
            measured_airspeed_m_s=self._sensors[self._ias].read(),
            pitch_rad=pitch.trim + pitch.per_model_unit * float(self._out[self._ipitch]),
            measured_pitch_rad=self._sensors[self._ipitch].read(),
            pitch_rate_rad_s=float(self._z[self._iq]),
            alpha_rad=pitch.trim + float(self._z[self._ia]),
            gamma_rad=self._gamma_rad(),
            climb_m_s=vertical,
            altitude_m=self._alt0 + self._height_m,
            height_above_start_m=self._height_m,
            latitude_deg=lat,
            longitude_deg=lon,
            course_deg=math.degrees(self._course_rad),
            groundspeed_m_s=horizontal,
            acceleration_m_s2=self._accel,
            elevator_rad=self.elevator.position,
            throttle_norm=self.throttle.position,
            elevator_command=self.elevator.command,
            throttle_command=self.throttle.command,
        )

"""The vehicle's physical settings: the aircraft file's ``[simulator]`` table.

Everything here describes the simulated airframe (servo and engine lags,
sensor imperfections, turbulence intensities, the impulse-disturbance
filters, the starting point); how the simulator *runs* (rates, seed,
switches) is :class:`hil.sim.config.SimConfig`. Layout, with the defaults used
when a key is absent::

    [simulator]
    fdm = "linear"                     # or "jsbsim" with [simulator.jsbsim] (hil/sim/flight_model.py)
    latitude_deg = 0.0                 # start point and course (straight, level)
    longitude_deg = 0.0
    altitude_m = 1000.0                # above mean sea level; also "home" altitude
    course_deg = 90.0                  # direction flown, degrees from north

    [simulator.actuators]
    elevator_time_constant_s = 0.05    # first-order servo lag
    throttle_time_constant_s = 0.5     # first-order engine spool lag

    [simulator.turbulence]             # Dryden (MIL-F-8785C form) on v and alpha
    length_scale_u_m = 533.4           # L_u, longitudinal gust scale
    length_scale_w_m = 533.4           # L_w, vertical gust scale
    sigma_m_s = { light = 1.5, moderate = 3.0, severe = 6.0 }   # per level, u and w

    [simulator.sensors.airspeed]       # one table per aircraft output
    noise_std = 0.2                    # engineering units, white, per sample read
    bias = 0.0                         # engineering units
    delay_s = 0.02                     # transport delay, rounded to physics steps

    [simulator.impulse_disturbance.airspeed]   # one table per aircraft output
    t = { roots = [-0.1] }             # numerator t_i of T_i = t_i / psi_i (3)
    psi = { roots = [-0.01, -0.005] }  # denominator psi_i

Polynomials are written as in the rest of the aircraft file
(:mod:`design.polynomials`: ``{ coefficients = [...] }`` highest power first,
or ``{ roots = [...], gain = g }``).

The validated settings are a frozen :class:`VehicleSettings`; every broken
rule raises :class:`hil.sim.errors.SimError` naming the key, the value and what is
allowed.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Literal

import msgspec
import numpy as np

from design import polynomials
from design.aircraft_file import Aircraft, PolynomialTable, polynomial
from design.files import Finite, NonEmpty, NonNegative, Positive, Table, decode, number
from hil.sim.errors import SimFileError

#: Turbulence levels understood by ``SimConfig.turbulence``, mildest first.
TURBULENCE_LEVELS = ("off", "light", "moderate", "severe")



class ActuatorsTable(Table):
    """``[simulator.actuators]``: first-order lags."""

    elevator_time_constant_s: Positive = 0.05
    throttle_time_constant_s: Positive = 0.5


class SigmaTable(Table):
    """``sigma_m_s``: gust standard deviation per turbulence level, m/s."""

    light: NonNegative
    moderate: NonNegative
    severe: NonNegative


class TurbulenceTable(Table):
    """``[simulator.turbulence]``: the Dryden scales and intensities."""

    length_scale_u_m: Positive = 533.4
    length_scale_w_m: Positive = 533.4
    sigma_m_s: SigmaTable = msgspec.field(default_factory=lambda: SigmaTable(light=1.5, moderate=3.0, severe=6.0))


class SensorTable(Table):
    """``[simulator.sensors.<output>]``: imperfections of one measured output."""

    noise_std: NonNegative = 0.0
    bias: Finite = 0.0
    delay_s: NonNegative = 0.0


class ImpulseTable(Table):
    """``[simulator.impulse_disturbance.<output>]``: ``T_i = t_i / psi_i`` (3)."""

    t: PolynomialTable
    psi: PolynomialTable


class JSBSimTable(Table):
    """``[simulator.jsbsim]``: the JSBSim model and the trim condition it starts from (``fdm = "jsbsim"``)."""

    model: NonEmpty
    airspeed_m_s: Positive
    airspeed_kind: Literal["true", "indicated", "equivalent"]
    altitude_m: NonNegative


class SimulatorTable(Table):
    """The aircraft file's ``[simulator]`` table."""

    fdm: Literal["linear", "jsbsim"] = "linear"
    jsbsim: JSBSimTable | None = None

    latitude_deg: number(ge=-89.0, le=89.0) = 0.0
    longitude_deg: number(ge=-180.0, le=180.0) = 0.0
    altitude_m: NonNegative = 1000.0
    course_deg: number(ge=0.0, le=360.0) = 90.0
    actuators: ActuatorsTable = msgspec.field(default_factory=ActuatorsTable)
    turbulence: TurbulenceTable = msgspec.field(default_factory=TurbulenceTable)
    sensors: dict[str, SensorTable] = msgspec.field(default_factory=dict)
    impulse_disturbance: dict[str, ImpulseTable] = msgspec.field(default_factory=dict)


@dataclass(frozen=True)
class SensorSettings:
    """Imperfections of one measured output, in that output's engineering units."""

    noise_std: float
    bias: float
    delay_s: float


@dataclass(frozen=True)
class ImpulseFilter:
    """``T_i(s) = t_i(s) / psi_i(s)`` of one output channel, paper (3).

    Strictly proper (``deg t < deg psi``); coefficients highest power first.
    """

    t: np.ndarray
    psi: np.ndarray


@dataclass(frozen=True)
class VehicleSettings:
    """The validated ``[simulator]`` table of an aircraft file."""

    latitude_deg: float
    longitude_deg: float
    altitude_m: float
    course_deg: float
    elevator_time_constant_s: float
    throttle_time_constant_s: float
    length_scale_u_m: float
    length_scale_w_m: float
    sigma_m_s: Mapping[str, float]
    sensors: Mapping[str, SensorSettings]
    impulse_filters: Mapping[str, ImpulseFilter]

    def turbulence_sigma_m_s(self, level: str) -> float:
        """Gust standard deviation (m/s, both u and w) of a turbulence level."""
        if level == "off":
            return 0.0
        return self.sigma_m_s[level]


def vehicle_settings(aircraft: Aircraft) -> VehicleSettings:
    """Validate the aircraft's ``[simulator]`` table (defaults where absent)."""
    source = aircraft.source
    table = decode(aircraft.simulator, SimulatorTable, source=source, at="simulator", error=SimFileError)
    outputs = [s.name for s in aircraft.outputs]
    for key in ("sensors", "impulse_disturbance"):
        for name, value in getattr(table, key).items():
            if name not in outputs:
                raise SimFileError(source, f"simulator.{key}.{name}", msgspec.structs.asdict(value),
                                   f"a table per output of the aircraft: {outputs}",
                                   problem=f"{name!r}: not outputs of the aircraft")
    filters = {}
    for name, sub in table.impulse_disturbance.items():
        key = f"simulator.impulse_disturbance.{name}"
        t = polynomial(sub.t, f"{key}.t", source=source, error=SimFileError)
        psi = polynomial(sub.psi, f"{key}.psi", source=source, error=SimFileError)
        if polynomials.degree(t) >= polynomials.degree(psi):
            raise SimFileError(source, key, {"t": t.tolist(), "psi": psi.tolist()},
                               "a strictly proper t/psi (deg t < deg psi)",
                               problem=f"t/psi must be strictly proper, got deg t = {polynomials.degree(t)}, "
                                       f"deg psi = {polynomials.degree(psi)}")
        filters[name] = ImpulseFilter(t=t / psi[0], psi=psi / psi[0])
    sensors = {name: table.sensors.get(name, SensorTable()) for name in outputs}
    return VehicleSettings(
        latitude_deg=table.latitude_deg,
        longitude_deg=table.longitude_deg,
        altitude_m=table.altitude_m,
        course_deg=table.course_deg,
        elevator_time_constant_s=table.actuators.elevator_time_constant_s,
        throttle_time_constant_s=table.actuators.throttle_time_constant_s,
        length_scale_u_m=table.turbulence.length_scale_u_m,
        length_scale_w_m=table.turbulence.length_scale_w_m,
        sigma_m_s=msgspec.structs.asdict(table.turbulence.sigma_m_s),
        sensors={
            name: SensorSettings(noise_std=v.noise_std, bias=v.bias, delay_s=v.delay_s) for name, v in sensors.items()
        },
        impulse_filters=filters,
    )

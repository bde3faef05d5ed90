"""The vehicle's physical settings: the aircraft file's ``[simulator]`` table.

Everything here describes the simulated airframe (servo and engine lags,
sensor imperfections, turbulence intensities, the impulse-disturbance
filters, the starting point); how the simulator *runs* (rates, seed,
switches) is :class:`hil.sim.config.SimConfig`. Layout, with the defaults used
when a key is absent::

    [simulator]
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

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from design import polynomials
from design.aircraft_file import Aircraft
from hil.sim.errors import SimError

#: Turbulence levels understood by ``SimConfig.turbulence``, mildest first.
TURBULENCE_LEVELS = ("off", "light", "moderate", "severe")

_DEFAULT_SIGMA_M_S = {"light": 1.5, "moderate": 3.0, "severe": 6.0}
_DEFAULT_SENSOR = {"noise_std": 0.0, "bias": 0.0, "delay_s": 0.0}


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
    table = aircraft.simulator
    where = f"{aircraft.source}: simulator"
    act = _table(table, "actuators", where)
    turb = _table(table, "turbulence", where)
    sensors_table = _table(table, "sensors", where)
    impulse_table = _table(table, "impulse_disturbance", where)
    outputs = [s.name for s in aircraft.outputs]
    for key, sub in (("sensors", sensors_table), ("impulse_disturbance", impulse_table)):
        unknown = sorted(set(sub) - set(outputs))
        if unknown:
            raise SimError(f"{where}.{key}: {unknown} are not outputs of the aircraft; outputs are {outputs}")
    sigma_in = turb.get("sigma_m_s", _DEFAULT_SIGMA_M_S)
    if not isinstance(sigma_in, Mapping) or set(sigma_in) != set(TURBULENCE_LEVELS[1:]):
        raise SimError(
            f"{where}.turbulence.sigma_m_s: expected a table with keys {list(TURBULENCE_LEVELS[1:])}, got {sigma_in!r}"
        )
    sigma = {k: _number(v, f"{where}.turbulence.sigma_m_s.{k}", minimum=0.0) for k, v in sigma_in.items()}
    sensors = {}
    for name in outputs:
        sub = _table(sensors_table, name, f"{where}.sensors")
        values = {**_DEFAULT_SENSOR, **sub}
        unknown = sorted(set(values) - set(_DEFAULT_SENSOR))
        if unknown:
            raise SimError(f"{where}.sensors.{name}: unknown keys {unknown}; allowed {sorted(_DEFAULT_SENSOR)}")
        sensors[name] = SensorSettings(
            noise_std=_number(values["noise_std"], f"{where}.sensors.{name}.noise_std", minimum=0.0),
            bias=_number(values["bias"], f"{where}.sensors.{name}.bias"),
            delay_s=_number(values["delay_s"], f"{where}.sensors.{name}.delay_s", minimum=0.0),
        )
    filters = {}
    for name, sub in impulse_table.items():
        key = f"{where}.impulse_disturbance.{name}"
        if not isinstance(sub, Mapping) or set(sub) != {"t", "psi"}:
            raise SimError(f"{key}: expected a table with keys t and psi, got {sub!r}")
        t = _polynomial(sub["t"], f"{key}.t")
        psi = _polynomial(sub["psi"], f"{key}.psi")
        if polynomials.degree(t) >= polynomials.degree(psi):
            raise SimError(
                f"{key}: t/psi must be strictly proper, got deg t = {polynomials.degree(t)}, "
                f"deg psi = {polynomials.degree(psi)}"
            )
        filters[name] = ImpulseFilter(t=t / psi[0], psi=psi / psi[0])
    return VehicleSettings(
        latitude_deg=_number(table.get("latitude_deg", 0.0), f"{where}.latitude_deg", minimum=-89.0, maximum=89.0),
        longitude_deg=_number(table.get("longitude_deg", 0.0), f"{where}.longitude_deg", minimum=-180.0, maximum=180.0),
        altitude_m=_number(table.get("altitude_m", 1000.0), f"{where}.altitude_m", minimum=0.0),
        course_deg=_number(table.get("course_deg", 90.0), f"{where}.course_deg", minimum=0.0, maximum=360.0),
        elevator_time_constant_s=_number(
            act.get("elevator_time_constant_s", 0.05), f"{where}.actuators.elevator_time_constant_s", positive=True
        ),
        throttle_time_constant_s=_number(
            act.get("throttle_time_constant_s", 0.5), f"{where}.actuators.throttle_time_constant_s", positive=True
        ),
        length_scale_u_m=_number(turb.get("length_scale_u_m", 533.4), f"{where}.turbulence.length_scale_u_m", positive=True),
        length_scale_w_m=_number(turb.get("length_scale_w_m", 533.4), f"{where}.turbulence.length_scale_w_m", positive=True),
        sigma_m_s=sigma,
        sensors=sensors,
        impulse_filters=filters,
    )


def _table(parent: Mapping[str, Any], key: str, where: str) -> Mapping[str, Any]:
    value = parent.get(key, {})
    if not isinstance(value, Mapping):
        raise SimError(f"{where}.{key}: expected a table, got {value!r}")
    return value


def _number(
    value: Any,
    key: str,
    *,
    positive: bool = False,
    minimum: float | None = None,
    maximum: float | None = None,
) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise SimError(f"{key}: expected a finite number, got {value!r}")
    number = float(value)
    if positive and number <= 0.0:
        raise SimError(f"{key}: must be > 0, got {value!r}")
    if minimum is not None and number < minimum:
        raise SimError(f"{key}: must be >= {minimum}, got {value!r}")
    if maximum is not None and number > maximum:
        raise SimError(f"{key}: must be <= {maximum}, got {value!r}")
    return number


def _polynomial(value: Any, key: str) -> np.ndarray:
    if not isinstance(value, Mapping) or len({"roots", "coefficients"} & set(value)) != 1:
        raise SimError(f"{key}: expected {{ coefficients = [...] }} or {{ roots = [...], gain = g }}, got {value!r}")
    if "coefficients" in value:
        items = value["coefficients"]
        if not isinstance(items, list) or not items:
            raise SimError(f"{key}.coefficients: expected a non-empty list, got {items!r}")
        poly = np.array([_number(c, f"{key}.coefficients[{i}]") for i, c in enumerate(items)])
    else:
        items = value["roots"]
        if not isinstance(items, list):
            raise SimError(f"{key}.roots: expected a list, got {items!r}")
        roots: list[complex] = []
        for i, root in enumerate(items):
            if isinstance(root, list) and len(root) == 2:
                re_part = _number(root[0], f"{key}.roots[{i}]")
                im_part = _number(root[1], f"{key}.roots[{i}]")
                roots += [complex(re_part, im_part), complex(re_part, -im_part)]
            else:
                roots.append(complex(_number(root, f"{key}.roots[{i}]")))
        poly = polynomials.from_roots(roots, _number(value.get("gain", 1.0), f"{key}.gain"))
    poly = polynomials.trim(poly)
    if not np.any(poly):
        raise SimError(f"{key}: is the zero polynomial")
    return poly

"""Which vehicle flies the aircraft: the aircraft file's ``[simulator] fdm``.

Layout (read by hil/ only)::

    [simulator]
    fdm = "linear"                 # default: the file's own linear model (hil.sim.vehicle.Vehicle)
    # fdm = "jsbsim"               # the nonlinear JSBSim model (hil.sim.jsbsim_vehicle.JSBSimVehicle)

    [simulator.jsbsim]             # required with fdm = "jsbsim"
    model = "c172p"                # a model shipped with the jsbsim package, or a path to a model folder
    airspeed_m_s = 51.444          # the trim condition flown from
    airspeed_kind = "indicated"    # true | indicated | equivalent
    altitude_m = 1219.2            # above mean sea level

Both vehicles have the same step interface; the JSBSim one is trimmed by
JSBSim's FGTrim at the stated condition when the simulator starts. The linear
vehicle's switches that the JSBSim model decides for itself (actuator lags:
the model's FCS and engine; impulse filters) do not apply to it.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from design.aircraft_file import Aircraft
from hil.jsbsim.condition import AIRSPEED_KINDS, FlightCondition
from hil.jsbsim.errors import ConditionError
from hil.sim.config import SimConfig
from hil.sim.errors import SimError
from hil.sim.jsbsim_vehicle import JSBSimVehicle
from hil.sim.settings import VehicleSettings
from hil.sim.vehicle import Vehicle

FDMS = ("linear", "jsbsim")
_JSBSIM_KEYS = {"model", "airspeed_m_s", "airspeed_kind", "altitude_m"}


@dataclass(frozen=True)
class FlightModel:
    """The validated choice: ``fdm`` and, for JSBSim, the model and its trim condition."""

    fdm: str
    model: str = ""
    condition: FlightCondition | None = None


def flight_model(aircraft: Aircraft) -> FlightModel:
    """Read ``[simulator] fdm`` and ``[simulator.jsbsim]``; every broken rule a :class:`SimError`."""
    table = aircraft.simulator
    where = f"{aircraft.source}: simulator"
    fdm = table.get("fdm", "linear")
    if fdm not in FDMS:
        raise SimError(f"{where}.fdm: got {fdm!r}, allowed {list(FDMS)}")
    if fdm == "linear":
        return FlightModel("linear")
    sub = table.get("jsbsim")
    if not isinstance(sub, Mapping) or set(sub) != _JSBSIM_KEYS:
        raise SimError(
            f"{where}.jsbsim: fdm = 'jsbsim' needs a table with exactly the keys {sorted(_JSBSIM_KEYS)}, got {sub!r}"
        )
    model = sub["model"]
    if not isinstance(model, str) or not model:
        raise SimError(f"{where}.jsbsim.model: expected a model name or path, got {model!r}")
    if sub["airspeed_kind"] not in AIRSPEED_KINDS:
        raise SimError(f"{where}.jsbsim.airspeed_kind: got {sub['airspeed_kind']!r}, allowed {list(AIRSPEED_KINDS)}")
    try:
        condition = FlightCondition(_number(sub["airspeed_m_s"]), sub["airspeed_kind"], _number(sub["altitude_m"]))
    except ConditionError as exc:
        raise SimError(f"{where}.jsbsim: {exc}") from exc
    return FlightModel("jsbsim", model, condition)


def _number(value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return float("nan")  # refused by FlightCondition with the value in the message
    return float(value)


def make_vehicle(
    aircraft: Aircraft, settings: VehicleSettings, config: SimConfig, *, chunk_steps: int
) -> Vehicle | JSBSimVehicle:
    """The vehicle the aircraft file names, built from the simulator's config."""
    chosen = flight_model(aircraft)
    if chosen.fdm == "jsbsim":
        assert chosen.condition is not None
        return JSBSimVehicle(
            aircraft,
            settings,
            model=chosen.model,
            condition=chosen.condition,
            physics_rate_hz=config.physics_rate_hz,
            turbulence=config.turbulence,
            sensor_noise=config.sensor_noise,
            seed=config.seed,
        )
    return Vehicle(
        aircraft,
        settings,
        physics_rate_hz=config.physics_rate_hz,
        turbulence=config.turbulence,
        sensor_noise=config.sensor_noise,
        actuator_lags=config.actuator_lags,
        seed=config.seed,
        chunk_steps=chunk_steps,
    )

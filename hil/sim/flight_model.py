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

from dataclasses import dataclass

import msgspec

from design.aircraft_file import Aircraft
from design.files import decode, known_keys
from hil.jsbsim.condition import FlightCondition
from hil.jsbsim.errors import ConditionError
from hil.sim.config import SimConfig
from hil.sim.errors import SimFileError
from hil.sim.jsbsim_vehicle import JSBSimVehicle
from hil.sim.settings import JSBSimTable, SimulatorTable, VehicleSettings
from hil.sim.vehicle import Vehicle


@dataclass(frozen=True)
class FlightModel:
    """The validated choice: ``fdm`` and, for JSBSim, the model and its trim condition."""

    fdm: str
    model: str = ""
    condition: FlightCondition | None = None


def flight_model(aircraft: Aircraft) -> FlightModel:
    """Read ``[simulator] fdm`` and ``[simulator.jsbsim]`` (decoded by :class:`hil.sim.settings.SimulatorTable`)."""
    source = aircraft.source
    table = decode(aircraft.simulator, SimulatorTable, source=source, at="simulator", error=SimFileError)
    if table.fdm == "linear":
        return FlightModel("linear")
    sub = table.jsbsim
    if sub is None:
        raise SimFileError(
            source,
            "simulator.jsbsim",
            None,
            f"a table with the keys {known_keys(JSBSimTable)}",
            problem="missing (fdm = 'jsbsim' needs it)",
        )
    try:
        condition = FlightCondition(sub.airspeed_m_s, sub.airspeed_kind, sub.altitude_m)
    except ConditionError as exc:
        raise SimFileError(
            source, "simulator.jsbsim", msgspec.structs.asdict(sub), "a condition JSBSim can trim at", problem=str(exc)
        ) from exc
    return FlightModel("jsbsim", sub.model, condition)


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

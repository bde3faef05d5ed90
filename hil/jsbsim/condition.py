"""A straight-and-level flight condition: airspeed (with its kind) and altitude.

Values with units are read from text such as ``100kt``, ``51.4m/s``,
``185km/h``, ``4000ft`` or ``1219m``; inside, everything is SI (m/s, m).

Airspeed kinds, as JSBSim sets them in its initial condition:

* ``true``: true airspeed, ``ic/vt-kts``;
* ``indicated``: calibrated airspeed, ``ic/vc-kts`` (JSBSim models no
  instrument or position error, so indicated = calibrated);
* ``equivalent``: equivalent airspeed, ``ic/ve-kts``.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

from hil.jsbsim.errors import ConditionError

KNOT_M_S = 1852.0 / 3600.0
FOOT_M = 0.3048

AIRSPEED_KINDS = ("true", "indicated", "equivalent")
#: JSBSim initial-condition property (knots) per airspeed kind.
IC_PROPERTY_KTS = {"true": "ic/vt-kts", "indicated": "ic/vc-kts", "equivalent": "ic/ve-kts"}
#: JSBSim run-time property (knots) per airspeed kind.
SPEED_PROPERTY_KTS = {
    "true": "velocities/vtrue-kts",
    "indicated": "velocities/vc-kts",
    "equivalent": "velocities/ve-kts",
}
#: Short label per kind, as pilots write it (KTAS, KCAS, KEAS).
KIND_LABEL = {"true": "TAS", "indicated": "CAS", "equivalent": "EAS"}

_SPEED_UNITS = {"kt": KNOT_M_S, "kts": KNOT_M_S, "m/s": 1.0, "km/h": 1.0 / 3.6}
_LENGTH_UNITS = {"ft": FOOT_M, "m": 1.0}
_NUMBER_UNIT = re.compile(r"^\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*([a-zA-Z/]+)\s*$")

#: Accepted ranges (SI). Wider than any shipped model flies; the trim decides the envelope.
AIRSPEED_RANGE_M_S = (1.0, 1500.0)
ALTITUDE_RANGE_M = (0.0, 30_000.0)


def parse_quantity(text: str, units: dict[str, float], what: str) -> float:
    """``"100kt"`` -> 51.44 (SI), refusing unknown units with the allowed list."""
    match = _NUMBER_UNIT.match(str(text))
    if match is None or match.group(2).lower() not in units:
        raise ConditionError(
            f"{what}: cannot read {text!r}; write a number with a unit, one of {sorted(units)} "
            f"(e.g. 100{next(iter(units))})"
        )
    return float(match.group(1)) * units[match.group(2).lower()]


def parse_airspeed(text: str) -> float:
    """Airspeed text (``100kt``, ``51.4m/s``, ``185km/h``) -> m/s."""
    return parse_quantity(text, _SPEED_UNITS, "airspeed")


def parse_altitude(text: str) -> float:
    """Altitude text (``4000ft``, ``1219m``) -> m above mean sea level."""
    return parse_quantity(text, _LENGTH_UNITS, "altitude")


@dataclass(frozen=True)
class FlightCondition:
    """Straight and level flight at ``airspeed_m_s`` of ``airspeed_kind`` and ``altitude_m`` above MSL."""

    airspeed_m_s: float
    airspeed_kind: str
    altitude_m: float

    def __post_init__(self) -> None:
        if self.airspeed_kind not in AIRSPEED_KINDS:
            raise ConditionError(f"airspeed kind {self.airspeed_kind!r} is not one of {list(AIRSPEED_KINDS)}")
        for name, value, (lo, hi), unit in (
            ("airspeed", self.airspeed_m_s, AIRSPEED_RANGE_M_S, "m/s"),
            ("altitude", self.altitude_m, ALTITUDE_RANGE_M, "m"),
        ):
            if not (math.isfinite(value) and lo <= value <= hi):
                raise ConditionError(f"{name} {value!r} {unit} is outside [{lo:g}, {hi:g}] {unit}")

    @property
    def airspeed_kts(self) -> float:
        return self.airspeed_m_s / KNOT_M_S

    @property
    def altitude_ft(self) -> float:
        return self.altitude_m / FOOT_M

    def describe(self) -> str:
        """``100 KCAS (51.44 m/s) at 4000 ft (1219.2 m)``."""
        return (
            f"{self.airspeed_kts:.4g} K{KIND_LABEL[self.airspeed_kind]} ({self.airspeed_m_s:.4g} m/s) "
            f"at {self.altitude_ft:.5g} ft ({self.altitude_m:.5g} m)"
        )

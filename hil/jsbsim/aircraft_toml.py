"""The aircraft file (``design/aircraft/*.toml`` layout) written from a :class:`Linearization`.

What comes from where:

* ``[model]``: the reduced ``F, G`` of :mod:`hil.jsbsim.linearize`,
  ``H`` picks ``v`` and ``theta``.
* ``[[inputs]]``: trim from the JSBSim trim; ``min``/``max`` are the FCS
  command ranges (``elevator`` -1..1 of the summed pitch command, ``throttle``
  0..1); ``rate_limit_per_s`` the command's own rate, one full range per
  JSBSim step where the FCS has no rate limit (both shipped models here).
* ``[[outputs]]``: airspeed of the stated kind (m/s; ``per_model_unit`` is
  ``Vt0 * d kind / d Vt``), pitch (rad). The plausibility envelope is this
  project's rule: airspeed ``[0.75, 1.3] x trim``, pitch ``trim +- 0.35 rad``.
* ``[actuators.*]``: the measured actuator descriptions and wire ranges, for
  the actuator work of issue 19, written as a *commented* TOML block (the
  aircraft file's reader refuses unknown tables; key names to be aligned at
  merge); ``[simulator.actuators]`` carries the lag-only fits the linear
  simulator reads today.
* ``[simulator] fdm = "jsbsim"`` and ``[simulator.jsbsim]``: the vehicle that flies the file.
* ``[jsbsim]``: model, version, condition, airspeed kind, trim residuals,
  modes and validation figures: the provenance, commented TOML too.
* ``[[design.channels]]``: the starter choices passed in.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from design.aircraft_file import Aircraft, parse_aircraft
from hil.jsbsim.choices import StarterChoice, pick
from hil.jsbsim.linearize import INPUT_NAMES, STATE_NAMES, STATE_UNITS
from hil.jsbsim.pipeline import Linearization

#: Plausibility envelope of the outputs (project's rule, see module doc).
AIRSPEED_ENVELOPE = (0.75, 1.3)
PITCH_ENVELOPE_RAD = 0.35


def _num(x: float) -> str:
    return repr(float(x)) if np.isfinite(x) else "nan"


def _matrix(rows: np.ndarray) -> str:
    body = ",\n".join("  [" + ", ".join(f"{float(v): .9g}" for v in row) + "]" for row in rows)
    return "[\n" + body + ",\n]"


def _value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float, np.floating)):
        return _num(float(value)) if isinstance(value, (float, np.floating)) else str(value)
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, Mapping):
        return "{ " + ", ".join(f"{k} = {_value(v)}" for k, v in value.items()) + " }"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_value(v) for v in value) + "]"
    raise TypeError(f"cannot write {value!r} to TOML")


def _table(header: str, items: Mapping[str, Any]) -> str:
    return header + "\n" + "".join(f"{k} = {_value(v)}\n" for k, v in items.items())


def write_aircraft_toml(
    lin: Linearization,
    *,
    name: str,
    command: str,
    channels: Sequence[Mapping[str, Any]],
    rule: str,
) -> str:
    """The aircraft file text, with ``command`` in its header and ``rule`` stating how ``channels`` were picked."""
    t = lin.trim
    kind = t.condition.airspeed_kind
    where = "shipped with the jsbsim package" if lin.source.shipped else str(lin.source.folder)
    header = [
        f"# Made by: {command}",
        f"# JSBSim {lin.jsbsim_version} model {lin.source.name!r} ({where}),",
        f"# trimmed straight and level at {t.condition.describe()} by JSBSim's FGTrim (full),",
        "# linearized by JSBSim's FGLinearization and reduced to x = [v, alpha, q, theta] (v = (Vt - Vt0)/Vt0),",
        "# u = [elevator, throttle] (hil/jsbsim/linearize.py). Actuators measured on the nonlinear model",
        "# (hil/jsbsim/actuators.py); validated against it before writing (see [jsbsim.validation]).",
        f"# Starter design choices: {rule}",
    ]
    if lin.stripped:
        header.append(
            "# Directives stripped before loading (no socket, no output file): "
            + "; ".join(d.describe() for d in lin.stripped)
        )
    parts = ["\n".join(header), _top(lin, name), _model(lin), _inputs(lin), _outputs(lin, kind), _DESIGN]
    parts += [_channel(ch) for ch in channels]
    parts += [_actuators(lin), _simulator(lin), _provenance(lin)]
    return "\n\n".join(parts) + "\n"


def _top(lin: Linearization, name: str) -> str:
    t = lin.trim
    desc = (
        f"JSBSim {lin.source.name} at {t.condition.describe()}, x = [v V0, alpha, q, theta], "
        f"u = [elevator norm, throttle norm], y = [airspeed ({t.condition.airspeed_kind}), pitch]"
    )
    return _table("format_version = 1", {"name": name, "description": desc})


def _model(lin: Linearization) -> str:
    H = np.zeros((2, 4))
    H[0, 0] = H[1, 3] = 1.0
    return (
        "[model]\n"
        f"F = {_matrix(lin.model.F)}\n"
        f"G = {_matrix(lin.model.G)}\n"
        f"H = {_matrix(H)}\n"
        f"state_names = {_value(list(STATE_NAMES))}\n"
        f"state_units = {_value(list(STATE_UNITS))}   # V0 = Vt0 = {lin.model.true_airspeed_m_s:.6g} m/s true airspeed"
    )


def _command_rate(lin: Linearization, span: float) -> float:
    """The FCS has no command rate limit: one full range per JSBSim step."""
    return span / lin.dt_s


def _inputs(lin: Linearization) -> str:
    t, s = lin.trim, lin.surface
    elevator = {
        "name": INPUT_NAMES[0],
        "unit": "norm",
        "model_unit": "norm",
        "per_model_unit": 1.0,
        "trim": t.elevator_norm,
        "min": -1.0,
        "max": 1.0,
        "rate_limit_per_s": _command_rate(lin, 2.0),
        "sign": (
            f"positive trailing edge down (nose down, G[2][0] < 0); fcs/elevator-cmd-norm + fcs/pitch-trim-cmd-norm "
            f"(trim holds the pitch trim at {t.pitch_trim_norm:.6g}); surface {s.at_minus_one_rad:.4g} rad at -1, "
            f"{s.at_plus_one_rad:.4g} rad at +1"
        ),
    }
    throttle = {
        "name": INPUT_NAMES[1],
        "unit": "norm",
        "model_unit": "norm",
        "per_model_unit": 1.0,
        "trim": t.throttle_norm,
        "min": 0.0,
        "max": 1.0,
        "rate_limit_per_s": _command_rate(lin, 1.0),
        "sign": f"positive more thrust; 0 idle, 1 full; every engine ({t.engines}) alike",
    }
    return _table("[[inputs]]", elevator) + "\n" + _table("[[inputs]]", throttle)


def _outputs(lin: Linearization, kind: str) -> str:
    t = lin.trim
    speed = t.airspeed_m_s(kind)
    lo, hi = AIRSPEED_ENVELOPE
    airspeed = {
        "name": "airspeed",
        "unit": "m/s",
        "model_unit": "V0",
        "per_model_unit": lin.model.airspeed_per_v[kind],
        "trim": speed,
        "min": lo * speed,
        "max": hi * speed,
        "sign": (
            f"{kind} airspeed (indicated = JSBSim's calibrated); per_model_unit = Vt0 d({kind})/d(true) "
            "at the trim altitude"
        ),
    }
    pitch = {
        "name": "pitch",
        "unit": "rad",
        "model_unit": "rad",
        "per_model_unit": 1.0,
        "trim": t.theta_rad,
        "min": t.theta_rad - PITCH_ENVELOPE_RAD,
        "max": t.theta_rad + PITCH_ENVELOPE_RAD,
        "sign": "positive nose up",
    }
    return _table("[[outputs]]", airspeed) + "\n" + _table("[[outputs]]", pitch)


#: The starter choices are picked against the rigid-body model, the measured lags only checked in
#: the sampled loop (hil.jsbsim.choices); designing them with the lags in the model needs raised
#: degrees (``autopilot design --raise-degrees``) and other choices, which linearize does not pick yet.
_DESIGN = (
    "# Designed on the rigid-body model: the starter choices are not picked for the measured lags\n"
    "# in the model (autopilot design --raise-degrees shows that design's margins).\n"
    + '[design]\nactuators = "ignore"'
)


def _channel(choice: Mapping[str, Any]) -> str:
    return _table("[[design.channels]]", choice)


def _actuator_items(fit: Any, wire: tuple[float, float]) -> dict[str, Any]:
    return {
        "kind": fit.kind,
        "time_constant_s": fit.time_constant_s,
        "delay_s": fit.delay_s,
        "lag_only_time_constant_s": fit.lag_only_time_constant_s,
        "rms_fit_pct": fit.rms_fit_pct,
        "wire_min": wire[0],
        "wire_max": wire[1],
        "measured": fit.measured,
    }


def _actuators(lin: Linearization) -> str:
    engine = _actuator_items(lin.engine, (0.0, 1.0))
    engine["thrust_per_throttle_n"] = lin.engine.gain
    return (
        "# Actuator dynamics measured on the nonlinear model (first-order lag + transport delay),\n"
        "# and the wire range each command maps to (HIL_ACTUATOR_CONTROLS). Written as commented\n"
        "# TOML: the aircraft file's own actuator description is being designed (issue 19) and the\n"
        "# file's reader refuses tables it does not know; remove the leading '# ' once it has them.\n"
        + commented(_table("[actuators.elevator]", _actuator_items(lin.elevator, (-1.0, 1.0))))
        + "#\n"
        + commented(_table("[actuators.throttle]", engine))
    )


def commented(text: str) -> str:
    """``text`` with every line behind ``# `` (a commented TOML block, read back by :func:`uncommented`)."""
    return "".join(f"# {line}\n" if line else "#\n" for line in text.splitlines())


def uncommented(text: str, first_header: str) -> str:
    """The commented TOML block of ``text`` from the line ``# <first_header>`` to the next line not commented."""
    lines = text.splitlines()
    start = lines.index(f"# {first_header}")
    block = []
    for line in lines[start:]:
        if not line.startswith("#"):
            break
        block.append(line[2:])
    return "\n".join(block) + "\n"


def _simulator(lin: Linearization) -> str:
    elevator_tau = lin.elevator.lag_only_time_constant_s if lin.elevator.has_dynamics else lin.dt_s
    throttle_tau = lin.engine.lag_only_time_constant_s if lin.engine.has_dynamics else lin.dt_s
    c = lin.trim.condition
    flown = {
        "model": lin.source.name if lin.source.shipped else str(lin.source.folder),
        "airspeed_m_s": c.airspeed_m_s,
        "airspeed_kind": c.airspeed_kind,
        "altitude_m": c.altitude_m,
    }
    return (
        "# The vehicle that flies this file: the JSBSim model itself, trimmed at the same condition\n"
        '# (hil/sim/flight_model.py; fdm = "linear" flies [model] instead).\n'
        + _table("[simulator]", {"fdm": "jsbsim", "altitude_m": c.altitude_m, "course_deg": 90.0})
        + "\n"
        + _table("[simulator.jsbsim]", flown)
        + "\n# Lag-only fits of [actuators.*] (one JSBSim step where the model's response is direct)\n"
        + _table(
            "[simulator.actuators]",
            {"elevator_time_constant_s": elevator_tau, "throttle_time_constant_s": throttle_tau},
        )
    )


def _provenance(lin: Linearization) -> str:
    t = lin.trim
    c = t.condition
    top = {
        "model": lin.source.name,
        "jsbsim_version": lin.jsbsim_version,
        "shipped": lin.source.shipped,
        "airspeed_kind": c.airspeed_kind,
        "airspeed_m_s": c.airspeed_m_s,
        "altitude_m": c.altitude_m,
        "dt_s": lin.dt_s,
        "linearization": "FGLinearization",
        "stripped_directives": [d.describe() for d in lin.stripped],
    }
    trim = {
        "true_airspeed_m_s": t.true_airspeed_m_s,
        "calibrated_airspeed_m_s": t.calibrated_airspeed_m_s,
        "equivalent_airspeed_m_s": t.equivalent_airspeed_m_s,
        "mach": t.mach,
        "alpha_rad": t.alpha_rad,
        "theta_rad": t.theta_rad,
        "elevator_norm": t.elevator_norm,
        "pitch_trim_norm": t.pitch_trim_norm,
        "throttle_norm": t.throttle_norm,
        "mass_kg": t.mass_kg,
        "residual_udot_vdot_wdot_m_s2": list(t.residual_linear_m_s2),
        "residual_pdot_qdot_rdot_rad_s2": list(t.residual_angular_rad_s2),
    }
    modes = {
        m.name.replace(" ", "_"): {"frequency_rad_s": m.natural_frequency_rad_s, "damping": m.damping_ratio}
        for m in lin.model.modes()
    }
    text = _table("[jsbsim]", top) + "\n" + _table("[jsbsim.trim]", trim) + "\n" + _table("[jsbsim.modes]", modes)
    for c_ in lin.comparisons:
        text += "\n" + _table(
            "[[jsbsim.validation]]", {"experiment": c_.experiment.name, "rms_error_pct_of_peak": c_.error_pct}
        )
    return (
        "# Provenance: how this file was made (commented TOML: the file's reader has no table for it).\n"
        + commented(text)
    )


def make_aircraft_file(
    lin: Linearization, *, name: str, command: str, rate_hz: float = 50.0
) -> tuple[str, StarterChoice]:
    """The aircraft file text, starter choices picked by :func:`hil.jsbsim.choices.pick`, read back by the design."""

    def build(chosen: list[dict[str, Any]]) -> Aircraft:
        text = write_aircraft_toml(lin, name=name, command=command, channels=chosen, rule="(being picked)")
        return parse_aircraft(text, source=f"<aircraft file of {lin.source.name}>")

    choice = pick(build, (lin.elevator, lin.engine), rate_hz=rate_hz)
    text = write_aircraft_toml(lin, name=name, command=command, channels=choice.channels, rule=choice.rule)
    parse_aircraft(text, source=f"<aircraft file of {lin.source.name}>")
    return text, choice

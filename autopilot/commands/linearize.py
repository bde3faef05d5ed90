"""``autopilot linearize``: trim and linearize a JSBSim model, validate it, write an aircraft file.

``autopilot linearize --jsbsim MODEL --airspeed 100kt --altitude 4000ft
[--airspeed-kind true|indicated|equivalent] [--out FILE.toml]``. MODEL is a
model shipped with the ``jsbsim`` package (``c172p``) or a path to a model
folder. The model is loaded with its input/output directives stripped (no
socket, no output file); see :mod:`hil.jsbsim`. Needs the optional ``jsbsim``
package (``pip install -e '.[jsbsim]'``).
"""

from __future__ import annotations

import argparse
import shlex
import sys
import time
from pathlib import Path
from typing import Any

HELP = "Trim and linearize a JSBSim model at a flight condition, validate it, and write an aircraft file."


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--jsbsim",
        dest="model",
        metavar="MODEL",
        required=True,
        help="JSBSim model: a name shipped with the jsbsim package (e.g. c172p) or a path to a model folder",
    )
    parser.add_argument(
        "--airspeed", required=True, metavar="SPEED", help="trim airspeed with its unit: 100kt, 51.4m/s, 185km/h"
    )
    parser.add_argument(
        "--altitude",
        required=True,
        metavar="ALT",
        help="trim altitude above mean sea level with its unit: 4000ft, 1219m",
    )
    parser.add_argument(
        "--airspeed-kind",
        dest="kind",
        choices=("true", "indicated", "equivalent"),
        default="indicated",
        help="what --airspeed is, and what the file's airspeed output is (default indicated = calibrated)",
    )
    parser.add_argument("--out", type=Path, metavar="FILE.toml", help="write the aircraft file here")
    parser.add_argument("--force", action="store_true", help="replace an existing --out file")
    parser.add_argument("--name", help="the aircraft file's name (default: the model's)")
    parser.add_argument(
        "--rate-hz", type=float, default=50.0, help="loop rate the starter design choices are checked at (default 50)"
    )
    parser.add_argument(
        "--refuse-directives",
        action="store_true",
        help="refuse a model that declares input/output directives instead of stripping them",
    )


def run(args: argparse.Namespace) -> int:
    from hil.jsbsim.aircraft_toml import make_aircraft_file
    from hil.jsbsim.condition import FlightCondition, parse_airspeed, parse_altitude
    from hil.jsbsim.errors import JSBSimError
    from hil.jsbsim.pipeline import linearize_model

    start, cpu_start = time.perf_counter(), time.process_time()
    condition = FlightCondition(parse_airspeed(args.airspeed), args.kind, parse_altitude(args.altitude))
    if args.out is not None and args.out.exists() and not args.force:
        raise JSBSimError(f"{args.out} exists; use --force to replace it")
    lin = linearize_model(args.model, condition, strip_directives=not args.refuse_directives)
    command = "autopilot linearize " + " ".join(shlex.quote(a) for a in _command_args(args))
    text, choice = make_aircraft_file(
        lin, name=args.name or _safe_name(lin.source.name), command=command, rate_hz=args.rate_hz
    )
    total_s, cpu_s = time.perf_counter() - start, time.process_time() - cpu_start
    sys.stdout.write(format_report(lin, choice, total_s, cpu_s))
    if args.out is not None:
        args.out.write_text(text, encoding="utf-8")
        sys.stdout.write(f"aircraft file written to {args.out}\n")
    else:
        sys.stdout.write("aircraft file not written (use --out FILE.toml)\n")
    return 0


def _command_args(args: argparse.Namespace) -> list[str]:
    out = [
        "--jsbsim",
        args.model,
        "--airspeed",
        args.airspeed,
        "--altitude",
        args.altitude,
        "--airspeed-kind",
        args.kind,
    ]
    if args.out is not None:
        out += ["--out", str(args.out)]
    if args.name:
        out += ["--name", args.name]
    if args.rate_hz != 50.0:
        out += ["--rate-hz", f"{args.rate_hz:g}"]
    return out


def _safe_name(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in name)


def format_report(lin: Any, choice: Any, total_s: float, cpu_s: float) -> str:
    """The readable report: trim, residuals, modes, actuators, validation, timing, design choice."""
    t = lin.trim
    lines = [f"JSBSim {lin.jsbsim_version} model {lin.source.name!r} ({lin.source.xml})"]
    add = lines.append
    if lin.stripped:
        add("  stripped before loading (no socket, no output file): " + "; ".join(d.describe() for d in lin.stripped))
    add(f"Trim (FGTrim full), straight and level at {t.condition.describe()}")
    add(
        f"  true {t.true_airspeed_m_s:.3f} m/s, calibrated {t.calibrated_airspeed_m_s:.3f} m/s, "
        f"equivalent {t.equivalent_airspeed_m_s:.3f} m/s, Mach {t.mach:.3f}"
    )
    add(
        f"  alpha {t.alpha_rad:.5f} rad, theta {t.theta_rad:.5f} rad, elevator {t.elevator_norm:.4f} norm "
        f"(pitch trim {t.pitch_trim_norm:.4f}), throttle {t.throttle_norm:.4f} ({t.engines} engine(s))"
    )
    add(
        "  residual accelerations: udot {:.2e}, vdot {:.2e}, wdot {:.2e} m/s^2; "
        "pdot {:.2e}, qdot {:.2e}, rdot {:.2e} rad/s^2".format(*t.residual_linear_m_s2, *t.residual_angular_rad_s2)
    )
    add("Linear model (FGLinearization, reduced to x = [v (V0), alpha, q, theta], u = [elevator, throttle])")
    for m in lin.model.modes():
        add(
            f"  {m.name}: {m.natural_frequency_rad_s:.4f} rad/s, damping {m.damping_ratio:.4f}, "
            f"period {m.period_s:.3g} s"
        )
    for fit in (lin.elevator, lin.engine):
        if fit.has_dynamics:
            add(
                f"  actuator {fit.name}: first-order lag {fit.time_constant_s:.3f} s + delay {fit.delay_s:.3f} s "
                f"(lag alone {fit.lag_only_time_constant_s:.3f} s), fit RMS {fit.rms_fit_pct:.2f} % ({fit.measured})"
            )
        else:
            add(f"  actuator {fit.name}: direct, no lag ({fit.measured})")
    add("Validation: linear (with actuators) vs nonlinear from the same trim, RMS error in % of the peak response")
    for c in lin.comparisons:
        add(f"  {c.experiment.name}: " + ", ".join(f"{k} {v:.2f} %" for k, v in c.error_pct.items()))
    add(
        f"Starter design choices: {choice.rule}; "
        f"loop with actuators spectral radius {choice.loop_radius_with_actuators:.6f}"
    )
    stages = ", ".join(f"{k} {v:.2f} s" for k, v in lin.seconds.items())
    add(f"Time: {total_s:.2f} s in all, {cpu_s:.2f} s of CPU ({stages}, wall clock)")
    return "\n".join(lines) + "\n"

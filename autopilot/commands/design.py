"""``autopilot design``: design the airspeed/pitch controller from an aircraft file, verify it, and write a controller file."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

HELP = "Design the airspeed/pitch controller from an aircraft file, verify it, and write a controller file."


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "file",
        nargs="?",
        metavar="FILE",
        help="aircraft/design TOML file (default: the paper's aircraft, design/aircraft/paper.toml)",
    )
    parser.add_argument("--rate-hz", type=float, default=50.0, help="loop rate the controller is discretized for, 10..400 Hz (default 50)")
    parser.add_argument("--prewarp-rad-s", type=float, default=None, help="Tustin pre-warping frequency in rad/s (default: none)")
    parser.add_argument("--out", metavar="PATH", help="write the controller file (JSON) here")
    parser.add_argument("--force", action="store_true", help="replace an existing --out file")
    parser.add_argument("--json", action="store_true", help="print the report as JSON instead of text")
    parser.add_argument("--actuators", choices=["in-model", "ignore"], default=None,
                        help="design with the actuators' lags/servos in the model or not (default: the file's "
                             "[design] actuators, itself in-model)")
    parser.add_argument("--raise-degrees", action="store_true",
                        help="when N(s) would be improper, add fast poles to d_j "
                             "(a decade above the fastest actuator pole)")
    parser.add_argument("--strict", action="store_true",
                        help="refuse (exit 2) when a reference step saturates an actuator "
                             "or the verdict is 'do not fly'")
    parser.add_argument("--loop-delay-ms", type=float, default=0.0,
                        help="the loop's own delay (telemetry to command, sensor delays), "
                             "subtracted from the delay margins")
    tolerances = (("cleanup-rtol", "1e-10"), ("cancel-rtol", "1e-8"), ("minreal-rtol", "1e-9"), ("pole-rtol", "1e-8"))
    for name, default in tolerances:
        parser.add_argument(f"--{name}", type=float, default=None, help=f"design tolerance (default {default})")


def _companion(aircraft: Any, design: Any, settings: dict[str, Any]) -> dict[str, Any] | None:
    """The other design: rigid-body (for a printed-values table) or with the actuators (when they were ignored)."""
    from design.errors import DesignError
    from design.pipeline import design_controller
    from design.report import companion_summary

    if design.actuator_mode == "in-model" and aircraft.reference:
        other = {"actuators": "ignore", "raise_degrees": False}
    elif design.actuator_mode == "ignore" and any(a.order for a in aircraft.actuators):
        other = {"actuators": "in-model", "raise_degrees": True}
    else:
        return None
    try:
        return companion_summary(design_controller(aircraft, **{**settings, **other}))
    except DesignError as exc:
        return companion_summary(None, f"{other['actuators']}: {exc}")


def run(args: argparse.Namespace) -> int:
    from design.aircraft_file import builtin_aircraft_path, read_aircraft_file
    from design.assessment import AssessmentOptions
    from design.controller_file import controller_document, write_controller_file
    from design.errors import DesignError
    from design.pipeline import design_controller
    from design.report import design_report

    aircraft = read_aircraft_file(args.file if args.file else builtin_aircraft_path("paper"))
    tolerances = {k: getattr(args, k) for k in ("cleanup_rtol", "cancel_rtol", "minreal_rtol", "pole_rtol")
                  if getattr(args, k) is not None}
    options = AssessmentOptions(loop_delay_s=args.loop_delay_ms / 1e3, strict=args.strict)
    settings = {"rate_hz": args.rate_hz, "prewarp_rad_s": args.prewarp_rad_s, "raise_degrees": args.raise_degrees,
                "assessment": options, **tolerances}
    design = design_controller(aircraft, actuators=args.actuators, **settings)
    if args.strict and design.assessment.verdict == "do not fly":
        raise DesignError("strict: the verdict is 'do not fly': " + "; ".join(design.assessment.reasons))
    report = design_report(design, companion=_companion(aircraft, design, settings))
    document = controller_document(design)
    report["controller_file"] = {"sha256": document["sha256"], "path": None}
    if args.out:
        if Path(args.out).exists() and not args.force:
            raise DesignError(f"{args.out}: exists; pass --force to replace it, or choose another --out")
        path = write_controller_file(args.out, document, overwrite=args.force)
        report["controller_file"]["path"] = str(path)
    if args.json:
        json.dump(report, sys.stdout, indent=2, allow_nan=False)
        sys.stdout.write("\n")
    else:
        sys.stdout.write(format_report(report))
    return 0


def _poly(p: list[float], var: str = "s") -> str:
    """``[1, 0.76, 0.27]`` -> ``s^2 + 0.76 s + 0.27``."""
    n = len(p) - 1
    terms = []
    for k, c in enumerate(p):
        power = n - k
        if c == 0.0 and len(p) > 1:
            continue
        mag = abs(c)
        coef = "" if (abs(mag - 1.0) < 1e-12 and power > 0) else f"{mag:.6g}"
        sym = "" if power == 0 else (var if power == 1 else f"{var}^{power}")
        body = (coef + (" " if coef and sym else "") + sym) or "1"
        sign = "-" if c < 0 else "+"
        terms.append((sign, body))
    if not terms:
        return "0"
    first_sign, first = terms[0]
    text = ("-" if first_sign == "-" else "") + first
    for sign, body in terms[1:]:
        text += f" {sign} {body}"
    return text


def _roots(roots: list[list[float]]) -> str:
    parts = []
    for re_part, im_part in roots:
        if abs(im_part) < 1e-12:
            parts.append(f"{re_part:.6g}")
        elif im_part > 0:
            parts.append(f"{re_part:.6g}±{im_part:.6g}j")
    return "[" + ", ".join(parts) + "]"


def _ratio(num: list[float], den: list[float]) -> str:
    return f"({_poly(num)}) / ({_poly(den)})"


def _sci(x: float | None) -> str:
    return "n/a" if x is None else f"{x:.2e}"


def format_report(report: dict[str, Any]) -> str:
    """The readable text report."""
    lines: list[str] = []
    add = lines.append
    ac = report["aircraft"]
    add(f"Design for aircraft {ac['name']!r} ({ac['source']})")
    add(f"  {ac['description']}")
    add(f"  controller inputs (r - y, model units): {', '.join(report['inputs'])}; outputs (deviation from trim): {', '.join(report['outputs'])}")
    add("")
    _plant_lines(add, report)
    for i, ch in enumerate(report["channels"]):
        _channel_lines(add, i, ch, report["outputs"])
    _closed_loop_lines(add, report)
    _reference_table(lines, report["reference"], "Printed (paper) vs computed (this design)")
    _companion_lines(lines, report.get("companion"))
    _actuator_lines(lines, report)
    _assessment_lines(lines, report["assessment"], report["dt_s"])
    return "\n".join(lines) + "\n"




def _plant_lines(add: Any, report: dict[str, Any]) -> None:
    """G(s) (23) and the decoupler N(s) (24)."""
    tr = report["transfer"]
    add("Plant G(s) = G0(s)/Delta(s)  (23)")
    add(f"  Delta   = {_poly(tr['delta'])}   roots {_roots(tr['delta_roots'])}")
    add(f"  det G0  = {_poly(tr['det_G0'])}   roots {_roots(tr['det_G0_roots'])}")
    for i, row in enumerate(tr["G0"]):
        for j, entry in enumerate(row):
            add(f"  G0[{i + 1},{j + 1}] = {_poly(entry)}")
    add("")
    add("Decoupler N(s) = adj G0 diag(k_i n_i/d_i)  (24)")
    for i, row in enumerate(report["decoupler"]):
        for j, entry in enumerate(row):
            add(f"  N[{i + 1},{j + 1}] = {_ratio(entry['num'], entry['den'])}")
    add("")


def _channel_lines(add: Any, i: int, ch: dict[str, Any], outputs: list[str]) -> None:
    """One channel: psi, m, t, p, a, b, c, u*, y*, J* and its step and impulse."""
    add(f"Channel {i + 1}: {ch['output']}  (k = {ch['k']:g}, n = {_poly(ch['n'])}, d = {_poly(ch['d'])}, q = {ch['q']:g})")
    add(f"  cancelled from psi and m (25): {_poly(ch['cancelled'])}   roots {_roots(ch['cancelled_roots'])}")
    add(f"  psi = {_poly(ch['psi'])}")
    add(f"  m   = {_poly(ch['m'])}")
    add(f"  t   = {_poly(ch['t'])}")
    add(f"  p   = {_poly(ch['p'])}   roots {_roots(ch['p_roots'])}   (6)")
    add(f"  a   = {_poly(ch['a'])}   (11)")
    add(f"  b   = {_poly(ch['b'])}   (7)")
    add(f"  c   = {_poly(ch['c'])}   (11)")
    add(f"  u*  = -{_ratio(ch['a'], ch['c'])} y*   (12)")
    add(f"  y*  = {_ratio(ch['c'], ch['p'])} e0   (21)")
    add(f"  J*  = {ch['J']:.8g} for e0 = 1   (20; from y*, u* directly: {ch['J_direct']:.8g})")
    res = ch["residuals"]
    add("  relative residuals: " + ", ".join(f"{k} {v:.1e}" for k, v in res.items()))
    add(f"  designed closed-loop poles, roots of t p: {_roots(ch['designed_poles'])}")
    s = ch["step"]
    peaks = ", ".join(f"{name} {p:.4g}" for name, p in zip(outputs, s["peak_actuator"]))
    peaks_eng = ", ".join(f"{name} {p:.4g}" for name, p in zip(outputs, ch["step_peak_actuator_eng_per_eng"]))
    settle = f"{s['settling_time_s']:.3g} s" if s["settled"] else f"not within {s['horizon_s']:.3g} s"
    add(f"  unit step on the {ch['output']} setpoint: final {s['final']:.6g}, overshoot {s['overshoot_pct']:.3g} %, "
        f"2% settling {settle}")
    add(f"    peak actuator use per model unit: {peaks}; per engineering unit: {peaks_eng}")
    imp = ch["impulse"]
    settle = f"{imp['settling_time_s']:.3g} s" if imp["settled"] else f"not within {imp['horizon_s']:.3g} s"
    ipeaks = ", ".join(f"{name} {p:.4g}" for name, p in zip(outputs, imp["peak_actuator"]))
    add(f"  unit impulse e0: peak {imp['peak']:.4g}, 2% settling {settle}; peak actuator use {ipeaks}")
    add("")


def _closed_loop_lines(add: Any, report: dict[str, Any]) -> None:
    """The closed loop, the controller and where its file went."""
    cl = report["closed_loop"]
    add("Closed loop (plant + N + regulator, continuous state space)")
    add(f"  poles: {_roots(cl['poles'])}")
    add(f"  hidden modes (not moved by the regulator): {_roots(cl['hidden_poles'])}")
    add(f"  plant poles: {_roots(cl['plant_poles'])}")
    add(f"  designed poles found to {_sci(cl['designed_match_error'])} (relative); hidden = cancelled plant poles to {_sci(cl['hidden_match_plant_error'])}")
    add(f"  stable: {cl['stable']}; sampled loop at {report['rate_hz']:g} Hz spectral radius {cl['discrete_spectral_radius']:.9f}")
    add(f"  coupling: a unit step on one setpoint moves another output by at most {cl['coupling_per_unit_step']:.2e}")
    add("")
    ctl = report["controller"]
    disc = report["discretization"]
    prewarp = "none" if disc["prewarp_rad_s"] is None else f"{disc['prewarp_rad_s']:g} rad/s"
    add(f"Controller K(s) = N(s) diag(a_i/c_i): minimal order {ctl['order']}, poles {_roots(ctl['poles'])}")
    add(f"  discretized by {disc['method']} (pre-warp {prewarp}) at {report['rate_hz']:g} Hz, dt = {report['dt_s']:.6g} s")
    cf = report["controller_file"]
    where = f"written to {cf['path']}" if cf["path"] else "not written (use --out PATH)"
    add(f"  controller file sha256 {cf['sha256']}, {where}")
    add(f"  the controller file holds {report['controller_file_holds']}")


def _reference_table(lines: list[str], reference: list[dict[str, Any]], title: str) -> None:
    add = lines.append
    if reference:
        add("")
        add(title)
        add(f"  {'quantity':36s} {'printed':>12s} {'computed':>14s} {'digits':>7s}  residual of the equation it should satisfy")
        for row in reference:
            digits = f"{row['agreeing_digits']}/{row['printed_digits']}" if row["printed_digits"] else ("ok" if row["agrees"] else "no")
            verdict = "" if row["agrees"] else f"DIFFERS: {row['equation']} residual {_sci(row['residual'])}"
            computed = f"{row['computed']:.6g}" if row["printed_digits"] else ""
            add(f"  {row['quantity']:36s} {row['printed']:>12s} {computed:>14s} {digits:>7s}  {verdict}")
        agree = sum(1 for r in reference if r["agrees"])
        add(f"  {agree} of {len(reference)} printed values agree to >= 3 significant digits (or all printed digits)")


def _companion_lines(lines: list[str], companion: dict[str, Any] | None) -> None:
    add = lines.append
    if not companion:
        return
    add("")
    if "error" in companion:
        add(f"Beside it, the other design could not be made: {companion['error']}")
        return
    add(f"Beside it (not in the controller file): {companion['holds']}")
    if any(companion["added_poles"]):
        add(f"  fast poles added to d_j (and t_j): {companion['added_poles']} rad/s")
    for i, (poles, res) in enumerate(zip(companion["designed_poles"], companion["residuals"], strict=True)):
        residuals = ", ".join(f"{k} {v:.1e}" for k, v in res.items())
        add(f"  channel {i + 1}: designed poles {_roots(poles)}; residuals {residuals}")
    add(f"  designed poles found to {_sci(companion['pole_match_error'])} (relative)")
    if companion["assessment"]:
        add(f"  verdict for it: {companion['assessment']['verdict'].upper()}")
    _reference_table(lines, companion["reference"], "Printed (paper) vs computed (the paper's rigid-body design)")


def _actuator_lines(lines: list[str], report: dict[str, Any]) -> None:
    add = lines.append
    add("")
    add(f"Actuators (design model: {report['design_model']['actuators']}, {report['design_model']['states']} states)")
    for a in report["actuators"]:
        if a["kind"] == "lag":
            dyn = f"first-order lag {a['time_constant_s']:g} s"
        elif a["kind"] == "servo":
            dyn = f"servo {a['natural_frequency_rad_s']:g} rad/s, zeta {a['damping']:g}"
        else:
            dyn = "no dynamics described"
        rate = "none" if a["rate_limit_per_s"] is None else f"{a['rate_limit_per_s']:g}/s"
        add(f"  {a['name']:10s} {dyn}; delay {a['delay_s'] * 1e3:g} ms; limits [{a['min']:g}, {a['max']:g}], "
            f"trim {a['trim']:g}, rate limit {rate}")


def _num(x: float | None, fmt: str = ".3g") -> str:
    return "inf" if x is None else format(x, fmt)


def _assessment_lines(lines: list[str], a: dict[str, Any] | None, dt_s: float) -> None:
    add = lines.append
    if not a:
        return
    add("")
    add(f"The loop as it flies (sampled, with the actuators): spectral radius {a['spectral_radius']:.6f} "
        f"({'stable' if a['stable'] else 'UNSTABLE'}); loop delay {a['loop_delay_s'] * 1e3:g} ms")
    add(f"  {'broken at':10s} {'channel':10s} {'GM dB':>8s} {'at rad/s':>9s} {'PM deg':>8s} {'at rad/s':>9s} "
        f"{'DM ms':>8s} {'ticks':>6s} {'left ms':>8s}")
    for m in a["margins"]:
        dm_ms = None if m["delay_margin_s"] is None else m["delay_margin_s"] * 1e3
        left_ms = None if m["delay_margin_left_s"] is None else m["delay_margin_left_s"] * 1e3
        add(f"  plant {m['where']:6s} {m['channel']:10s} {_num(m['gain_margin_db']):>8s} "
            f"{_num(m['phase_crossover_rad_s']):>9s} {_num(m['phase_margin_deg']):>8s} "
            f"{_num(m['gain_crossover_rad_s']):>9s} {_num(dm_ms):>8s} {_num(m['delay_margin_ticks']):>6s} "
            f"{_num(left_ms):>8s}")
    for d in a["disk"]:
        add(f"  disk margin at the plant {d['where']}: alpha {d['alpha']:.3g} "
            f"(gain x{d['gain_low']:.3g}..x{_num(d['gain_high'])}, "
            f"phase +-{d['phase_margin_deg']:.3g} deg, every channel at once)")
    for au in a["authority"]:
        add(f"  authority, {au['step_eng']:.4g} {au['unit']} step on {au['output']}: largest linear step "
            f"{au['largest_linear_step_eng']:.3g} {au['unit']}{'  SATURATES' if au['saturates'] else ''}")
        for dm in au["demands"]:
            rate = "none" if dm["rate_limit_per_s"] is None else f"{dm['rate_limit_per_s']:g}"
            add(f"    {dm['actuator']:10s} peak +{dm['peak_up']:.3g}/-{dm['peak_down']:.3g} {dm['unit']} (headroom "
                f"+{dm['headroom_up']:.3g}/-{dm['headroom_down']:.3g}), "
                f"peak rate {dm['peak_rate_per_s']:.3g}/s (limit {rate})")
    for h in a["hidden_modes"]:
        flags = ", ".join(f for f, on in (("SLOW", h["slow"]), ("LIGHTLY DAMPED", h["lightly_damped"])) if on)
        add(f"  hidden mode {_roots([h['pole']])}: zeta {h['damping']:.3g}, "
            f"time constant {_num(h['time_constant_s'])} s"
            + (f"  {flags}" if flags else ""))
    add("")
    add(f"Verdict: {a['verdict'].upper()}" + ("" if a["reasons"] else " (no reason found against it)"))
    for r in a["reasons"]:
        add(f"  - {r}")

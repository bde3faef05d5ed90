"""JSBSim's own linearization, reduced to the longitudinal model the project designs on.

Method: ``jsbsim.FGLinearization`` (JSBSim's ``FGStateSpace`` central
differences about the trimmed state), called from Python. It is JSBSim's
own and its derivatives are taken with the propulsion held in steady state,
so its throttle column is the steady-state thrust effect; that is checked
against the measured engine gain (:mod:`hil.jsbsim.actuators`) and the
validation. Why JSBSim's and not our own differences: it is the model's own
linearization, with the engine brought to steady state after each
perturbation (``FGPropulsion::GetSteadyState``, not reachable from Python).
Its cost is the price: it differentiates all 13 states (17 on a propeller
aircraft counting RPM) by a 4-point stencil, re-initialising the model for
every entry, about 2.8 s of CPU for c172p and 1 s for the 737 (2026-12-17,
jsbsim 1.3.3), most of ``autopilot linearize``'s time. Central differences of
only the 6 columns needed here would cost tens of milliseconds, but would
hold the engine RPM where ``FGLinearization`` settles it. Its full state is ``[Vt, Alpha, Theta, Q, Rpm_i..., Beta, Phi,
P, Psi, R, Latitude, Longitude, Alt]`` and its inputs ``[ThtlCmd, DaCmd, DeCmd,
DrCmd]``; the longitudinal reduction keeps the rows and columns of
``Vt, Alpha, Q, Theta`` and the inputs ``DeCmd, ThtlCmd``. Dropped: the engine
RPM states (their thrust coupling is zero in ``FGStateSpace``; the engine lag
is kept as a measured actuator instead), the lateral states (decoupled in
straight, wings-level flight) and the altitude (density) coupling.

The reduced model is written in the basis of the project's simulator and the
paper (``design/aircraft/paper.toml``)::

    x = [v, alpha, q, theta],  v = (Vt - Vt0) / Vt0   (true airspeed, in units of Vt0)
    u = [elevator, throttle],  elevator = fcs/elevator-cmd-norm + fcs/pitch-trim-cmd-norm
                               (positive trailing edge down, -1..1), throttle 0..1

so ``F = S A S^-1``, ``G = S B`` with ``S = diag(1/Vt0, 1, 1, 1)``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from hil.jsbsim.condition import FOOT_M, KNOT_M_S
from hil.jsbsim.errors import EnvelopeError, JSBSimError
from hil.jsbsim.models import import_jsbsim

STATE_NAMES = ("v", "alpha", "q", "theta")
STATE_UNITS = ("V0", "rad", "rad/s", "rad")
INPUT_NAMES = ("elevator", "throttle")
_JSBSIM_STATES = ("Vt", "Alpha", "Q", "Theta")
_JSBSIM_INPUTS = ("DeCmd", "ThtlCmd")
_IC_KTS = {"true": "ic/vt-kts", "indicated": "ic/vc-kts", "equivalent": "ic/ve-kts"}


@dataclass(frozen=True)
class Mode:
    """A complex pair (or real root) of ``F``: natural frequency and damping ratio."""

    name: str
    eigenvalue: complex
    natural_frequency_rad_s: float
    damping_ratio: float

    @property
    def period_s(self) -> float:
        damped = abs(self.eigenvalue.imag)
        return float("inf") if damped == 0.0 else 2.0 * np.pi / damped


@dataclass(frozen=True)
class LinearModel:
    """``x' = F x + G u`` in ``[v, alpha, q, theta]``, ``[elevator, throttle]`` (see module doc)."""

    F: np.ndarray
    G: np.ndarray
    true_airspeed_m_s: float
    airspeed_per_v: dict[str, float]  # m/s of each airspeed kind per unit of v (Vt0 d kind / d Vt)
    full_names: tuple[str, ...]

    def modes(self) -> list[Mode]:
        """Short period (fastest complex pair) and phugoid (slowest), or the roots as they come."""
        roots = np.linalg.eigvals(self.F)
        pairs = sorted((r for r in roots if r.imag > 0.0), key=abs)
        if len(pairs) == 2:
            return [_mode("short period", pairs[1]), _mode("phugoid", pairs[0])]
        return [_mode(f"root {i + 1}", r) for i, r in enumerate(sorted(roots, key=abs)) if r.imag >= 0.0]


def _mode(name: str, root: complex) -> Mode:
    wn = float(abs(root))
    return Mode(name, complex(root), wn, float(-root.real / wn) if wn > 0.0 else 1.0)


def linearize(fdm: Any, *, model: str) -> LinearModel:
    """Linearize the trimmed ``fdm`` with ``FGLinearization`` and reduce (``fdm`` is used up)."""
    jsbsim = import_jsbsim()
    vt0_fps = fdm["velocities/vt-fps"]
    altitude_ft = fdm["position/h-sl-ft"]
    lin = jsbsim.FGLinearization(fdm)
    x_names, u_names = tuple(lin.x_names), tuple(lin.u_names)
    missing = [n for n in _JSBSIM_STATES if n not in x_names] + [n for n in _JSBSIM_INPUTS if n not in u_names]
    if missing:
        raise JSBSimError(f"FGLinearization of {model!r} lacks {missing}; states {x_names}, inputs {u_names}")
    rows = [x_names.index(n) for n in _JSBSIM_STATES]
    cols = [u_names.index(n) for n in _JSBSIM_INPUTS]
    a = np.asarray(lin.system_matrix)[np.ix_(rows, rows)]
    b = np.asarray(lin.input_matrix)[np.ix_(rows, cols)]
    scale = np.diag([1.0 / vt0_fps, 1.0, 1.0, 1.0])
    F = scale @ a @ np.linalg.inv(scale)
    G = scale @ b
    if not np.all(np.isfinite(F)) or not np.all(np.isfinite(G)):
        raise JSBSimError(f"FGLinearization of {model!r} gave non-finite matrices")
    if F[1, 1] >= 0.0:
        raise EnvelopeError(
            f"JSBSim model {model!r} at this condition is past the stall: d(alpha')/d(alpha) = {F[1, 1]:.3g} 1/s "
            "is not negative (lift-curve slope not positive); outside its level-flight envelope"
        )
    vt0 = vt0_fps * FOOT_M
    per_v = {kind: vt0 * _kind_per_true(fdm, kind, vt0_fps, altitude_ft) for kind in _IC_KTS}
    for m in (F, G):
        m.setflags(write=False)
    return LinearModel(F=F, G=G, true_airspeed_m_s=vt0, airspeed_per_v=per_v, full_names=x_names)


def _kind_per_true(fdm: Any, kind: str, vt0_fps: float, altitude_ft: float, rel_step: float = 1e-3) -> float:
    """``d kind / d Vt`` at the trim altitude, by central difference of JSBSim's own IC conversion."""
    if kind == "true":
        return 1.0
    fdm["ic/h-sl-ft"] = altitude_ft
    values = []
    for sign in (1.0, -1.0):
        fdm["ic/vt-fps"] = vt0_fps * (1.0 + sign * rel_step)
        values.append(fdm[_IC_KTS[kind]] * KNOT_M_S)
    return (values[0] - values[1]) / (2.0 * rel_step * vt0_fps * FOOT_M)

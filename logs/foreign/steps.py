"""Steps in a real autopilot's targets, so ``analyze`` finds the steps and not the noise.

A real autopilot's targets move all the time (ArduPilot's TECS speed demand
drifts by 1e-4 m/s, its pitch demand follows the stick and the energy
controller, a .tlog samples them at a few hertz). ``analyze`` starts a
transition wherever the setpoint changes, so for an imported log the
setpoint is first reduced to its *plateaus*:

* a plateau is a run of samples spanning at least ``min_hold_s`` whose
  values stay within ``band`` (max - min); its value is their median;
* consecutive plateaus whose values differ by less than ``band`` are one
  plateau (the first one's value);
* between two plateaus the setpoint is the straight line from one's value
  to the next's, so each step (or ramp, or manoeuvre) is one transition from
  one plateau to the next; before the first plateau the setpoint is the
  first plateau's value, after the last the last's;
* a target with no plateau at all (or none) is left as it is.

Only ``analyze`` uses this; the run log keeps the targets as logged.
"""

from __future__ import annotations

import numpy as np

#: Plateau bands per setpoint field, in its unit (under our scenarios' 0.5 m/s and 0.02 rad steps),
#: and the shortest plateau.
BANDS = {"airspeed_m_s": 0.2, "pitch_rad": 0.005}
MIN_HOLD_S = 1.0


def plateaus(
    t_s: np.ndarray, r: np.ndarray, *, band: float, min_hold_s: float = MIN_HOLD_S
) -> list[tuple[int, int, float]]:
    """``(first, last, value)`` index ranges of the plateaus of ``r``, merged as the module docstring says."""
    found: list[tuple[int, int, float]] = []
    n, i = len(r), 0
    while i < n:
        if not np.isfinite(r[i]):
            i += 1
            continue
        j, lo, hi = i, r[i], r[i]
        while j + 1 < n and np.isfinite(r[j + 1]) and max(hi, r[j + 1]) - min(lo, r[j + 1]) <= band:
            j += 1
            lo, hi = min(lo, r[j]), max(hi, r[j])
        if t_s[j] - t_s[i] < min_hold_s:
            i += 1
            continue
        value = float(np.median(r[i : j + 1]))
        if found and abs(value - found[-1][2]) < band:
            found[-1] = (found[-1][0], j, found[-1][2])
        else:
            found.append((i, j, value))
        i = j + 1
    return found


def held_on_plateaus(t_s: np.ndarray, r: np.ndarray, *, band: float, min_hold_s: float = MIN_HOLD_S) -> np.ndarray:
    """``r`` reduced to its plateaus and the lines between them (module docstring)."""
    t_s, r = np.asarray(t_s, dtype=float), np.asarray(r, dtype=float)
    found = plateaus(t_s, r, band=band, min_hold_s=min_hold_s)
    if not found:
        return r.copy()
    out = np.empty_like(r)
    out[: found[0][0]] = found[0][2]
    for k, (i, j, value) in enumerate(found):
        out[i : j + 1] = value
        if k + 1 < len(found):
            i2, _, value2 = found[k + 1]
            gap = slice(j + 1, i2)
            out[gap] = np.interp(t_s[gap], [t_s[j], t_s[i2]], [value, value2])
    out[found[-1][1] + 1 :] = found[-1][2]
    return out

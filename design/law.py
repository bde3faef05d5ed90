"""The control law: the controller file's discrete controller, limited, windup-safe.

Pure math (no I/O, no clock): the bridge runs it every tick
(``autopilot.law`` re-exports it with the loop's error type) and the
prediction (:mod:`design.prediction`) runs the same code against the linear
plant with its actuators, so the predicted and the flown law are one.

Deviation form (docs/CONTRACTS.md, controller file semantics): the input is
``e_i = (setpoint_i - measured_i) / per_model_unit_i`` in model units, the
output ``u_j`` is actuator ``j``'s deviation from trim in model units, and per
tick

.. math::

    u^{\\mathrm{lin}}_k = C x_k + D e_k, \\qquad
    \\delta_k = \\mathrm{sat}(\\mathrm{trim} + s\\,u^{\\mathrm{lin}}_k)

where ``sat`` applies the rate limit (``|δ_k − δ_{k−1}| ≤ rate · dt``) and then
the position limits ``[min, max]`` of each actuator.

Anti-windup (``anti_windup = "conditioning"``): the Hanus conditioning
technique, i.e. back-calculation through the saturation with the gain
``D⁺`` that makes the state consistent with what was applied. The state
is updated with the *realizable* error

.. math::

    e^{r}_k = e_k + \\gamma\\, D^{+} (u^{\\mathrm{app}}_k - u^{\\mathrm{lin}}_k), \\qquad
    x_{k+1} = A x_k + B e^{r}_k

so that, with ``γ = 1`` and invertible ``D``, ``C x_k + D e^r_k`` equals the
applied command exactly: the controller's integrating and slow modes see the
command the actuator really made, and stop integrating while it is limited.
Unsaturated, ``e^r = e`` and the law is the linear design unchanged. While
saturated the state obeys ``x⁺ = (A − γ B D⁺ C) x + …``; that matrix must be
stable (for ``γ = 1`` its eigenvalues are the discrete controller's zeros), and
the law refuses a gain for which it is not. ``γ`` (``anti_windup_gain``,
default 1) is the method's one parameter: 0 is no anti-windup, 1 the full
conditioning. ``anti_windup = "none"`` integrates through the limits.

Bumpless engage: :meth:`ControlLaw.engage` sets ``x = C⁺ (u_now − D e)``
(the least-norm state whose output is the actuator's current deviation
``u_now``), so the first command equals the current actuator position.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from design.errors import DesignError


class LawStep(NamedTuple):
    """One tick of the law, engineering units, in output order (a tuple: it is built between a measurement and its
    command)."""

    command: tuple[float, ...]
    unlimited: tuple[float, ...]
    saturated: tuple[bool, ...]


class ControlLaw:
    """A discrete state-space controller with limits, anti-windup and bumpless engage.

    Parameters
    ----------
    A, B, C, D:
        Discrete realization from the controller file (``x[k+1] = A x + B e``,
        ``u = C x + D e``), model units.
    dt_s:
        Sample time the realization is for.
    input_per_model_unit:
        Engineering units per model unit of each controller input.
    output_trim, output_per_model_unit, output_min, output_max, output_rate_limit_per_s:
        Per actuator, engineering units (rate limit ``None`` = none).
    anti_windup, anti_windup_gain:
        ``"conditioning"`` with gain ``γ`` in ``[0, 1]``, or ``"none"``; see the module docstring.
    stability_margin:
        The saturated-mode matrix must have spectral radius ``<= 1 - stability_margin``
        (default 1e-9).
    """

    __slots__ = (
        "_AB",
        "_C",
        "_D",
        "_L",
        "_d_rows",
        "_hi",
        "_hi_now",
        "_in_scale",
        "_last",
        "_lo",
        "_lo_now",
        "_n",
        "_pending",
        "_pre",
        "_scale",
        "_step_max",
        "_trim",
        "_two",
        "_x",
        "dt_s",
        "n_inputs",
        "n_outputs",
    )

    def __init__(
        self,
        *,
        A: np.ndarray,
        B: np.ndarray,
        C: np.ndarray,
        D: np.ndarray,
        dt_s: float,
        input_per_model_unit: Sequence[float],
        output_trim: Sequence[float],
        output_per_model_unit: Sequence[float],
        output_min: Sequence[float],
        output_max: Sequence[float],
        output_rate_limit_per_s: Sequence[float | None],
        anti_windup: str = "conditioning",
        anti_windup_gain: float = 1.0,
        stability_margin: float = 1e-9,
    ) -> None:
        A, B, C, D = (np.array(M, dtype=float, ndmin=2) for M in (A, B, C, D))
        n = A.shape[0]
        m_in = B.shape[1]
        m_out = C.shape[0]
        if A.shape != (n, n) or B.shape[0] != n or C.shape[1] != n or D.shape != (m_out, m_in):
            raise DesignError(
                f"controller: inconsistent shapes A {A.shape}, B {B.shape}, C {C.shape}, D {D.shape}"
            )
        if len(input_per_model_unit) != m_in:
            raise DesignError(f"controller: {len(input_per_model_unit)} input scales for {m_in} inputs")
        per_output = (output_trim, output_per_model_unit, output_min, output_max, output_rate_limit_per_s)
        if any(len(v) != m_out for v in per_output):
            raise DesignError(f"controller: per-output settings do not all have {m_out} entries")
        if anti_windup == "conditioning":
            L = anti_windup_gain * B @ np.linalg.pinv(D)
        elif anti_windup == "none":
            L = np.zeros((n, m_out))
        else:
            raise DesignError(f"anti_windup: got {anti_windup!r}, allowed: 'conditioning' or 'none'")
        if anti_windup == "conditioning" and anti_windup_gain > 0.0 and n:
            radius = float(max(abs(np.linalg.eigvals(A - L @ C))))
            if radius > 1.0 - stability_margin:
                raise DesignError(
                    f"anti_windup_gain {anti_windup_gain}: the saturated controller A - gain*B*D^+*C has spectral "
                    f"radius {radius:.6g}, allowed: < 1; use a smaller gain or anti_windup = 'none'"
                )
        self._C, self._D, self._L = C, D, L
        self._AB = np.hstack([A, B])  # x+ = [A B] [x; e^r], after the command is out
        self._n = n
        self.dt_s = float(dt_s)
        self._in_scale = tuple(float(v) for v in input_per_model_unit)
        self._trim = tuple(float(v) for v in output_trim)
        self._scale = tuple(float(v) for v in output_per_model_unit)
        self._lo = tuple(float(v) for v in output_min)
        self._hi = tuple(float(v) for v in output_max)
        self._step_max = tuple(math.inf if r is None else float(r) * self.dt_s for r in output_rate_limit_per_s)
        self._d_rows = tuple(tuple(float(v) for v in row) for row in D)
        self._x = np.zeros(n)
        self._last = self._trim
        self._pending: tuple[tuple[float, ...], tuple[float, ...], tuple[float, ...], bool] | None = None
        self._prepare()
        self.n_inputs, self.n_outputs = m_in, m_out
        self._two = m_in == 2 and m_out == 2  # the airspeed/pitch law: output() and error_model() written out

    @property
    def state(self) -> np.ndarray:
        """The controller state ``x`` (a copy), model units."""
        return self._x.copy()

    @property
    def last_command(self) -> tuple[float, ...]:
        """The last applied command, engineering units (trim before the first tick)."""
        return self._last

    @property
    def trim(self) -> tuple[float, ...]:
        return self._trim

    def error_model(self, setpoint: Sequence[float], measured: Sequence[float]) -> tuple[float, ...]:
        """``(setpoint - measured) / per_model_unit`` per input, model units."""
        if self._two and len(setpoint) == len(measured) == 2:
            k0, k1 = self._in_scale
            return ((float(setpoint[0]) - float(measured[0])) / k0, (float(setpoint[1]) - float(measured[1])) / k1)
        return tuple((float(r) - float(y)) / k for r, y, k in zip(setpoint, measured, self._in_scale, strict=True))

    def engage(self, error_model: Sequence[float], actuator_now: Sequence[float]) -> None:
        """Bumpless engage: the next output for ``error_model`` equals ``actuator_now``."""
        now = self._clip(actuator_now)
        u_now = (np.array(now) - self._trim) / self._scale
        if self._x.size:
            self._x = np.linalg.pinv(self._C) @ (u_now - self._D @ np.asarray(error_model, dtype=float))
        self._last = now
        self._pending = None
        self._prepare()

    def hold(self, actuator_now: Sequence[float]) -> None:
        """Record where the actuators are while the law is not engaged (rate limits start there)."""
        self._last = self._clip(actuator_now)
        self._pending = None
        self._prepare()

    def output(self, error_model: Sequence[float]) -> LawStep:
        """This tick's command for ``error_model``; the state update waits for :meth:`update`.

        ``C x`` and the rate-limited bounds were computed after the previous
        tick (:meth:`_prepare`), so what is left between a measurement and its
        command is ``D e``, the trim and the limits, in plain floats.
        """
        if self._two and len(error_model) == 2:
            return self._output_two(float(error_model[0]), float(error_model[1]))
        e = tuple(float(v) for v in error_model)
        u_lin = tuple(p + sum(d * v for d, v in zip(row, e)) for p, row in zip(self._pre, self._d_rows))
        unlimited = tuple(t + k * u for t, k, u in zip(self._trim, self._scale, u_lin))
        command = tuple(min(max(v, lo), hi) for v, lo, hi in zip(unlimited, self._lo_now, self._hi_now))
        saturated = tuple(c != v for c, v in zip(command, unlimited))
        self._pending = (e, u_lin, command, any(saturated))
        self._last = command
        return LawStep(command=command, unlimited=unlimited, saturated=saturated)

    def _output_two(self, e0: float, e1: float) -> LawStep:
        """:meth:`output` for two inputs and two outputs, the same arithmetic in the same order, without loops."""
        (d00, d01), (d10, d11) = self._d_rows
        p0, p1 = self._pre
        u0 = p0 + (0 + d00 * e0 + d01 * e1)  # as sum(): from 0, left to right
        u1 = p1 + (0 + d10 * e0 + d11 * e1)
        t0, t1 = self._trim
        k0, k1 = self._scale
        v0 = t0 + k0 * u0
        v1 = t1 + k1 * u1
        lo0, lo1 = self._lo_now
        hi0, hi1 = self._hi_now
        c0 = min(max(v0, lo0), hi0)
        c1 = min(max(v1, lo1), hi1)
        saturated = (c0 != v0, c1 != v1)
        command = (c0, c1)
        self._pending = ((e0, e1), (u0, u1), command, saturated[0] or saturated[1])
        self._last = command
        return LawStep(command, (v0, v1), saturated)

    def update(self) -> None:
        """The state update for the last :meth:`output`: ``x+ = A x + B e^r`` (module docstring)."""
        if self._pending is None:
            raise RuntimeError("ControlLaw.update() without an output() before it")
        e, u_lin, command, saturated = self._pending
        self._pending = None
        x_next = self._AB @ np.concatenate((self._x, e))
        if saturated:
            applied = (np.array(command) - self._trim) / self._scale
            x_next = x_next + self._L @ (applied - np.array(u_lin))
        self._x = x_next
        self._prepare()

    def step(self, error_model: Sequence[float]) -> LawStep:
        """One tick: :meth:`output`, then :meth:`update`."""
        result = self.output(error_model)
        self.update()
        return result

    def _clip(self, values: Sequence[float]) -> tuple[float, ...]:
        return tuple(min(max(float(v), lo), hi) for v, lo, hi in zip(values, self._lo, self._hi, strict=True))

    def _prepare(self) -> None:
        """What the next output needs that no measurement changes: ``C x`` and the rate-limited bounds."""
        self._pre = tuple((self._C @ self._x).tolist()) if self._n else (0.0,) * len(self._trim)
        self._lo_now = tuple(max(lo, last - m) for lo, last, m in zip(self._lo, self._last, self._step_max))
        self._hi_now = tuple(min(hi, last + m) for hi, last, m in zip(self._hi, self._last, self._step_max))

"""Printed reference values against the computed design, digit by digit.

The aircraft file's ``[reference]`` table holds printed values as strings
(so the printed digits are known), grouped as printed rational functions
(validated when the file is read, :class:`design.aircraft_file.ReferenceTable`):

* ``[[reference.decoupler]]``: ``entry = [row, col]`` (1-based), ``gain``,
  monic ``numerator``, ``denominator_roots`` — an entry of ``N(s)`` (24);
* ``[[reference.control]]``: ``channel``, ``gain``, monic ``numerator`` and
  ``denominator`` of ``a_i / c_i`` (12);
* ``[[reference.output]]``: ``channel``, monic ``numerator`` and
  ``denominator`` of ``c_i / p_i`` (21).

A printed number agrees to ``k`` significant digits when it and the computed
value, both rounded to ``k`` significant digits, are equal; ``k`` is at most
the number of digits printed. A value *agrees* when ``k >= min(3, printed)``.
For a printed function with a value that does not agree, the row carries the
relative residual (:func:`design.polynomials.relative_residual`) of the
equation the printed function should satisfy, evaluated with the printed
coefficients: (24) cross-multiplied, ``num_N d_j = adj G0_ij k_j n_j den_N``;
(6) for a printed ``p_i``; (11) with the printed ``p_i, a_i, c_i`` — unless
(11) holds to printing precision (``PRINTING_RTOL``) while the printed
``p_i`` violates (6): then ``a_i, c_i`` inherit the error of ``p_i`` and the
row carries the residual of (6), saying so.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from decimal import Decimal
from typing import TYPE_CHECKING

import numpy as np

from design import polynomials

if TYPE_CHECKING:
    from design.pipeline import ControllerDesign

#: Relative residual a printed equation may have from rounding to about four or five printed digits.
PRINTING_RTOL = 1e-3
#: Significant digits a printed value must share with the computed one to "agree" (at most those printed).
AGREE_DIGITS = 3


@dataclass(frozen=True)
class ReferenceRow:
    """One printed value next to the computed one.

    ``residual`` is the residual the row is judged by (``None`` when the value
    agrees); ``residuals`` holds the relative residual of every equation
    evaluated with the printed function of the row, by equation number, e.g.
    ``{"(11)": 2e-5, "(6)": 0.04}``, whether or not the value agrees.
    """

    quantity: str
    printed: str
    computed: float
    printed_digits: int
    agreeing_digits: int
    agrees: bool
    equation: str
    residual: float | None
    residuals: dict[str, float] = field(default_factory=dict)


def significant_digits(text: str) -> int:
    """Significant digits written in a decimal string (``"0.6310"`` -> 4, ``"8e-5"`` -> 1, ``"0"`` -> 1)."""
    value = Decimal(text)
    digits = value.as_tuple().digits
    stripped = list(digits)
    while len(stripped) > 1 and stripped[0] == 0:
        stripped.pop(0)
    return max(1, len(stripped))


def agreeing_digits(printed: str, computed: float) -> int:
    """Largest ``k <= significant_digits(printed)`` with both values equal when rounded to ``k`` digits."""
    value = float(printed)
    top = significant_digits(printed)
    if value == 0.0:
        return top if abs(computed) < 0.5 * 10.0 ** (Decimal(printed).as_tuple().exponent) else 0
    for k in range(top, 0, -1):
        if f"{value:.{k - 1}e}" == f"{computed:.{k - 1}e}":
            return k
    return 0


def _rows(
    name: str,
    printed: Sequence[str],
    computed: np.ndarray,
    equation: str,
    residual: float,
    residuals: Mapping[str, float],
) -> list[ReferenceRow]:
    rows = []
    if len(printed) != len(computed):
        return [
            ReferenceRow(
                quantity=f"{name} (degree)",
                printed=str(len(printed) - 1),
                computed=float(len(computed) - 1),
                printed_digits=1,
                agreeing_digits=0,
                agrees=False,
                equation=equation,
                residual=residual,
                residuals=dict(residuals),
            )
        ]
    for k, (text, value) in enumerate(zip(printed, computed)):
        power = len(printed) - 1 - k
        digits = agreeing_digits(text, float(value))
        top = significant_digits(text)
        agrees = digits >= min(AGREE_DIGITS, top)
        rows.append(
            ReferenceRow(
                quantity=f"{name} s^{power}",
                printed=text,
                computed=float(value),
                printed_digits=top,
                agreeing_digits=digits,
                agrees=agrees,
                equation=equation,
                residual=None if agrees else residual,
                residuals=dict(residuals),
            )
        )
    return rows


def _floats(texts: Sequence[str]) -> np.ndarray:
    return np.array([float(t) for t in texts])


def compare_with_reference(design: ControllerDesign) -> tuple[ReferenceRow, ...]:
    """Rows for every printed value in ``design.aircraft.reference`` (empty when there is none)."""
    reference = design.aircraft.reference
    if not reference or design.actuator_mode == "in-model":
        return ()  # the printed values are of the paper's rigid-body design
    mul, add, mirror = polynomials.multiply, polynomials.add, polynomials.mirror
    rel = polynomials.relative_residual
    aircraft = design.aircraft
    rows: list[ReferenceRow] = []
    for table in reference.get("decoupler", []):
        i, j = (index - 1 for index in table["entry"])
        gain_text = table["gain"]
        num_texts = table["numerator"]
        den_roots = [float(r) for r in table.get("denominator_roots", [])]
        computed = design.decoupler[i][j]
        gain = computed.num[0]
        choice = (design.choices or aircraft.channels)[j]
        printed_num = float(gain_text) * _floats(num_texts)
        printed_den = polynomials.from_roots(den_roots)
        residual = rel(mul(printed_num, choice.d), mul(design.transfer.adj_G0[i][j], [choice.k], choice.n, printed_den))
        label = f"N[{i + 1},{j + 1}]"
        equation = "(24) N d_j = adj G0 k_j n_j"
        residuals = {"(24)": residual}
        rows += _rows(f"{label} gain", [gain_text], np.array([gain]), equation, residual, residuals)
        rows += _rows(f"{label} numerator", num_texts[1:], (computed.num / gain)[1:], equation, residual, residuals)
        den_ok = len(den_roots) == polynomials.degree(computed.den) and np.allclose(
            np.sort_complex(np.roots(computed.den)) if den_roots else [], np.sort_complex(np.array(den_roots, complex)), atol=1e-9
        )
        rows.append(
            ReferenceRow(
                quantity=f"{label} denominator roots",
                printed=str(table.get("denominator_roots")),
                computed=float(polynomials.degree(computed.den)),
                printed_digits=0,
                agreeing_digits=0,
                agrees=bool(den_ok),
                equation=equation,
                residual=None if den_ok else residual,
                residuals=dict(residuals),
            )
        )
    control = {}
    for table in reference.get("control", []):
        control[table["channel"] - 1] = (table["gain"], table["numerator"], table["denominator"])
    output = {}
    for table in reference.get("output", []):
        output[table["channel"] - 1] = (table["numerator"], table["denominator"])
    for i, channel in enumerate(design.channels):
        plant = channel.plant
        psi, m, t, q = plant.psi, plant.m, plant.t, plant.q
        p_printed = channel.p
        c_printed = channel.c
        a_printed = channel.a
        residual_6 = 0.0
        if i in output:
            p_printed = _floats(output[i][1]) * channel.p[0]
            c_printed = _floats(output[i][0]) * channel.c[0]
            residual_6 = rel(mul(mirror(p_printed), p_printed), add(mul(mirror(psi), psi), q * mul(mirror(m), m)))
        if i in control:
            gain_text, num_texts, den_texts = control[i]
            c_printed = _floats(den_texts)
            a_printed = float(gain_text) * _floats(num_texts)
        residual_11 = rel(mul(t, p_printed), add(mul(c_printed, psi), mul(a_printed, m)))
        residuals_6 = {"(6)": residual_6} if i in output else {}
        residuals_11 = {"(11)": residual_11, **residuals_6}
        eq11 = "(11) t p = c psi + a m, printed p, a, c"
        residual_ac = residual_11
        if residual_6 > PRINTING_RTOL and residual_11 <= PRINTING_RTOL:
            eq11 = (
                f"(11) holds for the printed p, a, c (residual {residual_11:.1e}); the printed p violates (6):"
            )
            residual_ac = residual_6
        if i in control:
            gain_text, num_texts, den_texts = control[i]
            lead_a = channel.a[0] / channel.c[0]
            rows += _rows(f"u*_{i + 1} gain (a/c)", [gain_text], np.array([lead_a]), eq11, residual_ac, residuals_11)
            rows += _rows(f"u*_{i + 1} numerator (a)", num_texts[1:], (channel.a / channel.a[0])[1:], eq11, residual_ac,
                          residuals_11)
            rows += _rows(f"u*_{i + 1} denominator (c)", den_texts[1:], (channel.c / channel.c[0])[1:], eq11,
                          residual_ac, residuals_11)
        if i in output:
            num_texts, den_texts = output[i]
            rows += _rows(f"y*_{i + 1} numerator (c)", num_texts[1:], (channel.c / channel.c[0])[1:], eq11, residual_ac,
                          residuals_11)
            rows += _rows(f"y*_{i + 1} denominator (p)", den_texts[1:], (channel.p / channel.p[0])[1:],
                          "(6) p(-s)p(s) = psi(-s)psi(s) + q m(-s)m(s), printed p", residual_6, residuals_6)
    return tuple(rows)

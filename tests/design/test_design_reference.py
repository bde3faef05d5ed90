"""The paper's printed values (design/aircraft/paper.toml [reference]) against the computed design.

Source of every printed value: Hu & Hu (1985), section 4, as restated in
shared/METHOD.md. Values that follow from the printed data must agree to at
least 3 significant digits (or all digits printed). Values that do not follow
must be shown to violate their own equation: the residual of that equation,
evaluated with the printed numbers, is well above printing precision (1e-3),
so the disagreement is the paper's, not the code's.
"""

from __future__ import annotations

import numpy as np
import pytest

from design.reference import agreeing_digits, compare_with_reference, significant_digits

# (quantity, printed, source) — printed values that follow from the printed data.
FOLLOWS = [
    ("N[1,2] numerator s^1", "4.2080", "paper N(s), entry (1,2)"),
    ("N[1,2] numerator s^0", "18.2556", "paper N(s), entry (1,2)"),
    ("N[2,1] gain s^0", "2.6009", "paper N(s), entry (2,1)"),
    ("N[2,1] numerator s^1", "1.4979", "paper N(s), entry (2,1)"),
    ("N[2,1] numerator s^0", "0.0146", "paper N(s), entry (2,1)"),
    ("u*_1 gain (a/c) s^0", "8.3184", "paper u*(s), channel 1"),
    ("u*_1 numerator (a) s^0", "0.0849", "paper u*(s), channel 1"),
    ("u*_1 denominator (c) s^0", "0.6310", "paper u*(s), channel 1"),
    ("y*_1 denominator (p) s^1", "0.7623", "paper y*(s), channel 1"),
    ("y*_1 denominator (p) s^0", "0.2736", "paper y*(s), channel 1"),
    ("y*_2 denominator (p) s^0", "27.3697", "paper y*(s), channel 2"),
]

# (quantity, equation named in the row, source) — printed values that do not follow.
DO_NOT_FOLLOW = [
    ("N[1,1] numerator s^0", "(24)", "paper N(s), entry (1,1): 18.0855"),
    ("N[2,2] numerator s^1", "(24)", "paper N(s), entry (2,2): 7224.1"),
    ("N[2,2] numerator s^0", "(24)", "paper N(s), entry (2,2): 17946.5"),
    ("y*_2 denominator (p) s^2", "(6)", "paper y*(s), channel 2: 8.0236"),
    ("y*_2 denominator (p) s^1", "(6)", "paper y*(s), channel 2: 29.6891"),
    ("u*_2 denominator (c) s^1", "(6)", "paper u*(s), channel 2: 9.5236 (inherits p_2)"),
]


@pytest.fixture(scope="module")
def rows(paper_design) -> dict:
    return {row.quantity: row for row in compare_with_reference(paper_design)}


@pytest.mark.parametrize(("quantity", "printed", "source"), FOLLOWS, ids=[f[0] for f in FOLLOWS])
def test_printed_values_that_follow_are_reproduced(rows, quantity, printed, source) -> None:
    row = rows[quantity]
    assert row.printed == printed, source
    assert row.agreeing_digits >= min(3, significant_digits(printed)), f"{source}: {row.computed} vs {printed}"
    assert row.agrees and row.residual is None


@pytest.mark.parametrize(("quantity", "equation", "source"), DO_NOT_FOLLOW, ids=[f[0] for f in DO_NOT_FOLLOW])
def test_printed_values_that_do_not_follow_violate_their_equation(rows, quantity, equation, source) -> None:
    row = rows[quantity]
    assert not row.agrees, source
    assert equation in row.equation
    assert row.residuals[equation] == row.residual  # judged by the equation the table names
    assert row.residual is not None and row.residual > 1e-3, f"{source}: residual {row.residual}"


def test_printed_channel_2_set_satisfies_11_but_its_p_violates_6(rows) -> None:
    """The printed p_2, a_2, c_2 are consistent with (11) to printing precision; the error is in (6)."""
    row = rows["u*_2 gain (a/c) s^0"]
    assert "(11) holds for the printed p, a, c" in row.equation
    held = row.residuals["(11)"]
    assert held < 1e-3 < row.residual
    assert row.residual == row.residuals["(6)"]  # the row is judged by (6), the equation the printed p violates


def test_every_printed_value_is_in_the_table(rows) -> None:
    assert len([r for r in rows.values() if r.printed_digits]) == 27
    assert all(np.isfinite(r.computed) for r in rows.values())


# (printed, computed, expected agreeing digits, reason)
DIGITS_TABLE = [
    ("0.6310", 0.631041, 4, "rounds to 0.6310"),
    ("0.2736", 0.27369, 3, "4 digits round to 0.2737"),
    ("8e-5", 8.19e-05, 1, "one digit printed"),
    ("17946.5", 11147.5, 0, "first digit differs"),
    ("0", 4e-16, 1, "printed zero, computed round-off"),
]


@pytest.mark.parametrize(("printed", "computed", "expected", "reason"), DIGITS_TABLE, ids=[d[3] for d in DIGITS_TABLE])
def test_agreeing_digits(printed, computed, expected, reason) -> None:
    assert agreeing_digits(printed, computed) == expected, reason

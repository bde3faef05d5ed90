"""G(s) = G0(s)/Δ(s) (23), adj G0, det G0, decoupler (24) and channels (25)."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from design import polynomials
from design.decoupling import decoupled_channels, decoupler, evaluate
from design.errors import DesignError
from design.transfer import transfer_matrix
from design.verification import match_poles

#: Test points in the complex plane, away from the plants' poles.
POINTS = [0.3 + 0.7j, -0.05 + 2.0j, 1.5 - 0.2j, 4.0 + 9.0j]


def _G(F, G, H, s):
    return H @ np.linalg.solve(s * np.eye(F.shape[0]) - F, G)


def test_G0_over_delta_equals_the_state_space_transfer_matrix(aircraft_by_name) -> None:
    """Reference: H (sI - F)^-1 G by a linear solve at test points; rtol 1e-10."""
    for name, ac in aircraft_by_name.items():
        tr = transfer_matrix(ac.F, ac.G, ac.H)
        assert tr.delta[0] == 1.0
        for s in POINTS:
            ours = evaluate(tr.G0, s) / np.polyval(tr.delta, s)
            assert_allclose(ours, _G(ac.F, ac.G, ac.H, s), rtol=1e-10, atol=1e-12, err_msg=f"{name} at {s}")
            adj, det = evaluate(tr.adj_G0, s), np.polyval(tr.det_G0, s)
            assert_allclose(adj @ evaluate(tr.G0, s), det * np.eye(2), rtol=1e-10, atol=1e-12 * abs(det))


def test_paper_example_has_a_transmission_zero_and_delta_in_det_G0(aircraft_by_name) -> None:
    """deg det G0 = deg Δ + 1; the extra root is the transmission zero of (F, G, H) (generalized eigenvalue)."""
    import scipy.linalg

    ac = aircraft_by_name["paper"]
    tr = transfer_matrix(ac.F, ac.G, ac.H)
    assert polynomials.degree(tr.det_G0) == polynomials.degree(tr.delta) + 1
    quotient, remainder = polynomials.divide(tr.det_G0, tr.delta)
    assert np.max(np.abs(remainder)) < 1e-9 * np.max(np.abs(tr.det_G0))
    n = ac.F.shape[0]
    pencil_a = np.block([[ac.F, ac.G], [-ac.H, np.zeros((2, 2))]])
    pencil_b = np.block([[np.eye(n), np.zeros((n, 2))], [np.zeros((2, n + 2))]])
    zeros = scipy.linalg.eigvals(pencil_a, pencil_b)
    zeros = zeros[np.isfinite(zeros)]
    assert_allclose(np.roots(quotient), zeros.real, rtol=1e-9)


def test_non_minimal_plant_hides_its_extra_mode(aircraft_by_name) -> None:
    """A fifth state that no input reaches (pole at -7) leaves Δ and the design unchanged."""
    ac = aircraft_by_name["paper"]
    F = np.zeros((5, 5))
    F[:4, :4] = ac.F
    F[4, 4] = -7.0
    F[0, 4] = 0.3  # observable through v, but uncontrollable
    G = np.vstack([ac.G, np.zeros((1, 2))])
    H = np.hstack([ac.H, np.zeros((2, 1))])
    minimal = transfer_matrix(ac.F, ac.G, ac.H)
    extended = transfer_matrix(F, G, H)
    assert_allclose(extended.hidden_roots, [-7.0], rtol=1e-9)
    assert_allclose(extended.delta, minimal.delta, rtol=1e-9, atol=1e-12)
    assert_allclose(extended.det_G0, minimal.det_G0, rtol=1e-8, atol=1e-12)


def test_singular_plant_is_refused(aircraft_by_name) -> None:
    ac = aircraft_by_name["paper"]
    G = np.column_stack([ac.G[:, 0], 2.0 * ac.G[:, 0]])  # both inputs act alike
    with pytest.raises(DesignError, match="singular"):
        transfer_matrix(ac.F, G, ac.H)


def test_decoupler_makes_G_N_diagonal_with_the_channels_of_25(paper_design) -> None:
    d = paper_design
    ac = d.aircraft
    for s in POINTS:
        GN = _G(ac.F, ac.G, ac.H, s) @ evaluate(d.decoupler, s)
        off = abs(GN[0, 1]) + abs(GN[1, 0])
        assert off < 1e-10 * (abs(GN[0, 0]) + abs(GN[1, 1]))
        for i, ch in enumerate(d.channels):
            expected = np.polyval(ch.plant.m, s) / np.polyval(ch.plant.psi, s)
            assert GN[i, i] == pytest.approx(expected, rel=1e-9)


def test_paper_channels_cancel_delta_so_psi_is_d(paper_design) -> None:
    """Source: METHOD.md note — Δ cancels from each channel, psi_i = d_i."""
    for choice, ch in zip(paper_design.aircraft.channels, paper_design.channels):
        assert_allclose(ch.plant.psi, choice.d, rtol=1e-12, atol=1e-15)
        assert_allclose(ch.plant.cancelled, paper_design.transfer.delta, rtol=1e-9)


def _choice(ac, index, **changes):
    from dataclasses import replace

    channels = list(ac.channels)
    channels[index] = replace(channels[index], **changes)
    return channels


@pytest.mark.parametrize(
    ("index", "changes", "needle"),
    [
        (0, {"d": np.array([1.0, 0.5])}, "deg psi > deg m"),
        (1, {"t": np.array([1.0, 2.0])}, "deg t = deg psi - 1 = 2"),
    ],
    ids=["psi not above m", "wrong deg t"],
)
def test_assumption_ii_is_checked(aircraft_by_name, index, changes, needle) -> None:
    ac = aircraft_by_name["paper"]
    tr = transfer_matrix(ac.F, ac.G, ac.H)
    with pytest.raises(DesignError, match=needle):
        decoupled_channels(tr, _choice(ac, index, **changes))


def test_improper_decoupler_is_refused(aircraft_by_name) -> None:
    ac = aircraft_by_name["navion"]
    tr = transfer_matrix(ac.F, ac.G, ac.H)
    with pytest.raises(DesignError, match=r"N\[1,2\] \(24\) is improper"):
        decoupler(tr, _choice(ac, 1, d=polynomials.from_roots([0.0, -2.0])))


def test_t_sharing_a_root_with_psi_is_allowed_and_reported_as_a_cancellation(aircraft_by_name) -> None:
    """The paper allows it (issue 19): psi and m stay coprime, so (11) is solvable; the root cancels.

    t_2 = (s+1)(s+3) shares -1 with d_2 = s(s+1)(s+2). Source of the expectations: (11) with
    t = f t^, psi = f psi^ gives a = f a^ (design.channel), so K = N diag(a/c) cancels f against d and
    the closed loop has the roots of t^ p (not f) plus the hidden plant modes; checked at the default
    pole_rtol (1e-8), nothing loosened.
    """
    from dataclasses import replace

    from design.pipeline import design_controller

    ac = aircraft_by_name["paper"]
    t2 = polynomials.from_roots([-1.0, -3.0])
    design = design_controller(replace(ac, channels=tuple(_choice(ac, 1, t=t2))))
    channel = design.channels[1]
    assert_allclose(channel.plant.t_shared, [1.0, 1.0], rtol=1e-9)
    assert abs(np.polyval(channel.a, -1.0)) <= 1e-12 * np.max(np.abs(channel.a))
    assert max(channel.residual_6, channel.residual_7, channel.residual_11) < 1e-13
    wanted = np.concatenate([np.roots(polynomials.multiply([1.0, 3.0], channel.p)), np.roots(design.channels[0].p),
                             np.roots(design.channels[0].plant.t), np.linalg.eigvals(ac.F)])
    left, error = match_poles(design.verification.poles, wanted)
    assert len(left) == 0 and error < 1e-8
    assert np.min(np.abs(design.verification.poles + 1.0)) > 1e-3  # -1 is a cancellation, not a pole of the loop

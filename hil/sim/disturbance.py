"""The paper's impulse disturbance ``e0`` as an additive output disturbance, (3).

``y(s) = G(s) u(s) + T(s) e0`` with ``T = diag(t_i / psi_i)``: an impulse of
size ``e0_i`` (model units times seconds) on channel ``i`` adds
``w_i(t) = L^-1[t_i / psi_i](t) e0_i`` to that output. Each strictly proper
filter is realised in controllable canonical form ``(A_i, B_i, C_i)``; the
impulse sets ``x_i += B_i e0_i`` and ``w_i = C_i x_i``; the free response is
stepped exactly with ``exp(A_i dt)``. Several impulses superpose.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from scipy.linalg import block_diag, expm

from hil.sim.settings import ImpulseFilter


def controllable_form(num: Sequence[float], den: Sequence[float]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(A, b, c)`` of the strictly proper part of ``num/den`` in controllable canonical form.

    The realization ``scipy.signal.tf2ss`` gives (first row of ``A`` is
    ``-den[1:]/den[0]``, ``b = e1``, ``c = num[1:] - num[0] den[1:]`` after
    normalising ``den`` monic and padding ``num`` to its length), written out
    so that the simulator does not import ``scipy.signal`` (seconds of start-up).
    The direct term is dropped: an impulse through it has no state to act on.
    """
    den = np.trim_zeros(np.atleast_1d(np.asarray(den, dtype=float)), "f")
    num = np.trim_zeros(np.atleast_1d(np.asarray(num, dtype=float)), "f")
    if den.size == 0 or num.size > den.size:
        raise ValueError(f"improper or empty transfer function: num {num.tolist()}, den {den.tolist()}")
    num, den = num / den[0], den / den[0]
    order = den.size - 1
    num = np.concatenate([np.zeros(den.size - num.size), num])
    a = np.vstack([-den[1:][np.newaxis, :], np.eye(order - 1, order)]) if order else np.zeros((0, 0))
    b = np.eye(order, 1)
    c = (num[1:] - num[0] * den[1:])[np.newaxis, :]
    return a, b, c


class ImpulseDisturbance:
    """Block-diagonal realisation of every channel's filter (model units).

    ``x[k+1] = phi x[k]`` between impulses, ``x += b e0`` at one, ``w = c x``.
    The vehicle folds these matrices into its own step (:mod:`hil.sim.vehicle`).
    """

    __slots__ = ("b", "c", "channels", "phi")

    def __init__(self, filters: Mapping[str, ImpulseFilter], output_names: Sequence[str], *, dt_s: float) -> None:
        blocks_a, cols_b, rows_c = [], [], []
        self.channels = tuple(output_names)
        sizes = []
        for name in output_names:
            f = filters.get(name)
            if f is None:
                sizes.append(0)
                continue
            a, b, c = controllable_form(f.t, f.psi)
            blocks_a.append(a)
            cols_b.append(b[:, 0])
            rows_c.append(c[0])
            sizes.append(a.shape[0])
        n = sum(sizes)
        m = len(output_names)
        self.phi = expm(block_diag(*blocks_a) * dt_s) if n else np.zeros((0, 0))
        self.b = np.zeros((n, m))
        self.c = np.zeros((m, n))
        start, k = 0, 0
        for i, size in enumerate(sizes):
            if size:
                self.b[start:start + size, i] = cols_b[k]
                self.c[i, start:start + size] = rows_c[k]
                start += size
                k += 1

    def has_filter(self, index: int) -> bool:
        """True when output ``index`` has a disturbance filter."""
        return bool(np.any(self.b[:, index]))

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
from scipy.signal import tf2ss

from hil.sim.settings import ImpulseFilter


class ImpulseDisturbance:
    """Block-diagonal realisation of every channel's filter (model units).

    ``x[k+1] = phi x[k]`` between impulses, ``x += b e0`` at one, ``w = c x``.
    The vehicle folds these matrices into its own step (:mod:`hil.sim.vehicle`).
    """

    __slots__ = ("phi", "b", "c", "channels")

    def __init__(self, filters: Mapping[str, ImpulseFilter], output_names: Sequence[str], *, dt_s: float) -> None:
        blocks_a, cols_b, rows_c = [], [], []
        self.channels = tuple(output_names)
        sizes = []
        for name in output_names:
            f = filters.get(name)
            if f is None:
                sizes.append(0)
                continue
            a, b, c, _ = tf2ss(f.t, f.psi)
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

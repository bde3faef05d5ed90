"""Actuators as the aircraft has them, and the plant augmented with their linear dynamics.

One :class:`Actuator` per plant input (column of ``G``), in input order:

* ``kind = "lag"``: first order, ``δ(s) = u(s) / (τ s + 1)`` (``time_constant_s = τ``);
* ``kind = "servo"``: second order, ``δ(s) = ω² u(s) / (s² + 2 ζ ω s + ω²)``
  (``natural_frequency_rad_s = ω``, ``damping = ζ``);
* ``kind = "direct"``: no dynamics (``δ = u``);

plus a rate limit and position limits (engineering units, the aircraft file's
``[[inputs]]``) and a transport delay ``delay_s``. Every dynamic has unit DC
gain, so trims and model units are those of the input.

:func:`augment_plant` appends the lags and servos to the plant (1):

.. math::

    \\begin{bmatrix} x \\\\ \\xi \\end{bmatrix}' =
    \\begin{bmatrix} F & G C_a \\\\ 0 & A_a \\end{bmatrix}
    \\begin{bmatrix} x \\\\ \\xi \\end{bmatrix} +
    \\begin{bmatrix} 0 \\\\ B_a \\end{bmatrix} u, \\qquad
    y = [H \\; 0] \\begin{bmatrix} x \\\\ \\xi \\end{bmatrix}

where ``(A_a, B_a, C_a)`` is the block-diagonal realization of the actuators
(command ``u`` in, position ``δ`` out). The paper's method is then applied
unchanged to the augmented ``(F, G, H)``.

Transport delays are *not* put into the design model. A Padé approximant of
``e^{-sτ}`` has right-half-plane zeros; they would be zeros of ``det G0``,
and the decoupler ``N`` (24) inverts ``G``, so they would become unstable
hidden modes of the loop. Delays are handled exactly in the sampled loop
instead (:func:`design.loop.sampled_plant`): whole ticks as a shift register,
the fraction of a tick by splitting the zero-order hold.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from design.errors import DesignError

#: The actuator dynamics a description may have.
KINDS = ("lag", "servo", "direct")


@dataclass(frozen=True)
class Actuator:
    """One actuator: dynamics, limits (engineering units) and transport delay.

    ``time_constant_s`` is needed for ``kind = "lag"``,
    ``natural_frequency_rad_s`` and ``damping`` for ``"servo"``; the others
    must be None. ``rate_limit_per_s`` (None: none), ``min``, ``max`` and
    ``trim`` are in the input's engineering units; ``delay_s >= 0``.
    """

    name: str
    kind: str = "direct"
    time_constant_s: float | None = None
    natural_frequency_rad_s: float | None = None
    damping: float | None = None
    delay_s: float = 0.0
    rate_limit_per_s: float | None = None
    min: float = -math.inf
    max: float = math.inf
    trim: float = 0.0

    def __post_init__(self) -> None:
        where = f"actuator {self.name!r}"
        if self.kind not in KINDS:
            raise DesignError(f"{where}: kind {self.kind!r} is not one of {list(KINDS)}")
        needed = {"lag": ("time_constant_s",), "servo": ("natural_frequency_rad_s", "damping"), "direct": ()}[self.kind]
        for key in ("time_constant_s", "natural_frequency_rad_s", "damping"):
            value = getattr(self, key)
            if key in needed and value is None:
                raise DesignError(f"{where}: kind {self.kind!r} needs {key}")
            if key not in needed and value is not None:
                raise DesignError(
                    f"{where}: {key} = {value!r} does not apply to kind {self.kind!r} (needs {list(needed)})"
                )
            if key in needed and not (math.isfinite(value) and value > 0.0):
                raise DesignError(f"{where}: {key} must be a finite number > 0, got {value!r}")
        if not (math.isfinite(self.delay_s) and self.delay_s >= 0.0):
            raise DesignError(f"{where}: delay_s must be a finite number >= 0, got {self.delay_s!r}")
        if self.rate_limit_per_s is not None and not self.rate_limit_per_s > 0.0:
            raise DesignError(f"{where}: rate_limit_per_s must be > 0 or None, got {self.rate_limit_per_s!r}")
        if not self.min <= self.trim <= self.max:
            raise DesignError(f"{where}: trim {self.trim!r} outside [min, max] = [{self.min!r}, {self.max!r}]")

    @property
    def order(self) -> int:
        """Number of states of the dynamics (0, 1 or 2)."""
        return {"lag": 1, "servo": 2, "direct": 0}[self.kind]

    def poles(self) -> np.ndarray:
        """Poles of the dynamics, rad/s (empty for ``"direct"``)."""
        if self.kind == "lag":
            return np.array([-1.0 / self.time_constant_s], dtype=complex)
        if self.kind == "servo":
            w, z = self.natural_frequency_rad_s, self.damping
            return np.roots([1.0, 2.0 * z * w, w * w]).astype(complex)
        return np.zeros(0, dtype=complex)

    def realization(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(A, B, C)`` from command to position, unit DC gain (empty matrices for ``"direct"``)."""
        if self.kind == "lag":
            tau = self.time_constant_s
            return np.array([[-1.0 / tau]]), np.array([[1.0 / tau]]), np.array([[1.0]])
        if self.kind == "servo":
            w, z = self.natural_frequency_rad_s, self.damping
            return np.array([[0.0, 1.0], [-w * w, -2.0 * z * w]]), np.array([[0.0], [w * w]]), np.array([[1.0, 0.0]])
        return np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0))


def has_dynamics(actuators: Sequence[Actuator]) -> bool:
    """True when any actuator has a lag or servo (a transport delay alone is not in the design model)."""
    return any(a.order for a in actuators)


def actuator_poles(actuators: Sequence[Actuator]) -> np.ndarray:
    """All actuator poles, rad/s."""
    parts = [a.poles() for a in actuators]
    return np.concatenate(parts) if parts else np.zeros(0, dtype=complex)


def augment_plant(
    F: np.ndarray, G: np.ndarray, H: np.ndarray, actuators: Sequence[Actuator]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The plant with the actuators' lags and servos in front of it (module docstring).

    State ``[x; ξ]``, ``ξ`` the actuator states in input order. ``"direct"``
    actuators pass the command through (their column of ``G`` is kept).

    Raises DesignError if the number of actuators is not the number of inputs.
    """
    F, G, H = (np.asarray(M, dtype=float) for M in (F, G, H))
    n, m = G.shape
    if len(actuators) != m:
        raise DesignError(f"{len(actuators)} actuator descriptions for a plant with {m} inputs; need one per input")
    parts = [a.realization() for a in actuators]
    sizes = [A.shape[0] for A, _, _ in parts]
    na = sum(sizes)
    Fa = np.zeros((n + na, n + na))
    Ga = np.zeros((n + na, m))
    Fa[:n, :n] = F
    Fa[n:, n:] = scipy.linalg.block_diag(*[A for A, _, _ in parts]) if na else np.zeros((0, 0))
    row = n
    for j, ((_, B, C), size) in enumerate(zip(parts, sizes, strict=True)):
        if size == 0:
            Ga[:n, j] = G[:, j]
            continue
        Fa[:n, row:row + size] = np.outer(G[:, j], C[0])
        Ga[row:row + size, j] = B[:, 0]
        row += size
    Ha = np.hstack([H, np.zeros((H.shape[0], na))])
    return Fa, Ga, Ha


def augmented_state_names(state_names: Sequence[str], actuators: Sequence[Actuator]) -> tuple[str, ...]:
    """State names of :func:`augment_plant`: the plant's, then ``<input>_position`` (and ``_rate`` for a servo)."""
    extra = []
    for a in actuators:
        if a.order >= 1:
            extra.append(f"{a.name}_position")
        if a.order == 2:
            extra.append(f"{a.name}_rate")
    return (*state_names, *extra)

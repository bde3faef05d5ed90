"""Sensor imperfections of one measured output: transport delay, bias, white noise.

``measured[k] = true[k - d] + bias + noise_std * n[k]`` with ``d`` the delay
rounded to whole physics steps and ``n`` standard normal, drawn when the sensor
is read (one draw per telemetry sample) from the sensor's own seeded stream.
Engineering units of the output.
"""

from __future__ import annotations

import numpy as np

from hil.sim.settings import SensorSettings

_BLOCK = 1024


class Sensor:
    """Delay line plus bias and noise; ``push`` the true values of every physics step, ``read`` when sampled."""

    __slots__ = ("_bias", "_history", "_next", "_noise", "_rng", "_std")

    def __init__(self, settings: SensorSettings, *, dt_s: float, initial: float, rng: np.random.Generator) -> None:
        delay_steps = int(round(settings.delay_s / dt_s))
        self._history = np.full(delay_steps + 1, initial)
        self._bias = settings.bias
        self._std = settings.noise_std
        self._rng = rng
        self._noise = np.empty(0)
        self._next = 0

    def push(self, true_values: np.ndarray) -> None:
        """Record the true values of the newest physics steps, oldest first."""
        size = len(self._history)
        if len(true_values) >= size:
            self._history = np.array(true_values[-size:], dtype=float)
        else:
            self._history = np.concatenate([self._history[len(true_values):], true_values])

    def read(self) -> float:
        """The measurement now: delayed true value + bias + noise."""
        oldest = float(self._history[0])
        if self._std == 0.0:
            return oldest + self._bias
        if self._next >= len(self._noise):
            self._noise = self._rng.standard_normal(_BLOCK)
            self._next = 0
        value = oldest + self._bias + self._std * float(self._noise[self._next])
        self._next += 1
        return value

"""Errors raised while loading, trimming, linearizing or flying a JSBSim model.

Hierarchy::

    RuntimeError
    └── JSBSimError                a JSBSim model cannot be used as asked
        ├── JSBSimMissingError     the optional ``jsbsim`` package is not installed
        ├── ModelNotFoundError     no model of that name or path
        ├── SocketDirectiveError   the model would open a socket and stripping was refused
        ├── ConditionError         a flight condition that cannot be read or is out of range
        ├── TrimError              no straight-and-level trim at the condition
        │   └── EnvelopeError      the condition is outside the model's level-flight envelope
        └── ValidationError        the linear model does not match the nonlinear one
"""

from __future__ import annotations

#: What to tell a user who lacks the optional dependency.
INSTALL_HINT = "install the JSBSim extra: pip install -e '.[jsbsim]' (or pip install 'jsbsim>=1.3.3,<1.4')"


class JSBSimError(RuntimeError):
    """A JSBSim model cannot be used as asked.

    Not a :class:`hil.sim.errors.SimError`: the model tools (load, trim,
    linearize) do not depend on the simulated vehicle package, so the
    command line can use them without importing a vehicle.
    """


class JSBSimMissingError(JSBSimError):
    """The optional ``jsbsim`` package is not importable."""


class ModelNotFoundError(JSBSimError):
    """No JSBSim model of that name in the package data, nor at that path."""


class SocketDirectiveError(JSBSimError):
    """The model declares ``<input>``/``<output>`` directives and stripping them was refused."""


class ConditionError(JSBSimError, ValueError):
    """A flight condition (airspeed, kind, altitude) that cannot be read or is out of range."""


class TrimError(JSBSimError):
    """JSBSim's trim found no straight-and-level steady state (or not to tolerance)."""


class EnvelopeError(TrimError):
    """The condition is outside the level-flight envelope (thrust or lift cannot balance)."""


class ValidationError(JSBSimError):
    """The linear model's response differs from the nonlinear model's by more than allowed."""

"""The simulated fixed-wing vehicle: the configured aircraft's longitudinal model
behind a MAVLink 2 UDP socket (docs: the simulated vehicle).

Speaks MAVLink through :mod:`hil.mavlink`; nothing in :mod:`autopilot` but the
command line's front door imports this package (docs/architecture.md).

Public API::

    SimConfig                      frozen run configuration
    Simulator                      in-process simulator (context manager, run(stop))
    run_simulator_process(config)  context manager -> SimProcess (own process)
    run_simulator_thread(config)   context manager -> Simulator (daemon thread)
"""


from __future__ import annotations

import importlib
from typing import Any

#: Public name -> module that defines it. Imported on first use (PEP 562), so
#: ``import hil.sim.errors`` (the CLI does) does not load the simulator and scipy.
_EXPORTS = {
    "DEFAULT_RATES_HZ": "hil.sim.config",
    "SimConfig": "hil.sim.config",
    "SimError": "hil.sim.errors",
    "SimProcess": "hil.sim.process",
    "Simulator": "hil.sim.simulator",
    "run_simulator_process": "hil.sim.process",
    "run_simulator_thread": "hil.sim.process",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'hil.sim' has no attribute {name!r}")
    return getattr(importlib.import_module(module), name)

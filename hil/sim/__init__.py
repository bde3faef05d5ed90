"""The simulated fixed-wing vehicle: the configured aircraft's longitudinal model
behind a MAVLink 2 UDP socket (docs: the simulated vehicle).

Speaks MAVLink through :mod:`hil.mavlink`; nothing in :mod:`autopilot` imports
this package (docs/architecture.md).
"""

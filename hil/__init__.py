"""The MAVLink wire and the vehicles the bridge flies when no aircraft is present.

Two parts kept apart (docs/architecture.md):

* :mod:`hil.mavlink`: the wire (codec, frames, signing), shared with :mod:`autopilot`;
* :mod:`hil.sim`: the simulated fixed-wing vehicle, the configured aircraft's
  longitudinal model behind a MAVLink 2 UDP socket. :mod:`autopilot` never imports it.
"""

"""The bridge's outgoing frames: MAVLink 2 from its system and component, one sequence for everything it sends.

The vehicle protocol (:mod:`autopilot.vehicle_protocol`) and the actuator
output (:mod:`autopilot.outputs`) share one :class:`FrameEncoder`, so the
sequence numbers on the wire count every frame of the bridge in order.
"""

from __future__ import annotations

from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from hil.mavlink import codec


class FrameEncoder:
    """Packs messages as MAVLink 2 frames from ``system_id``/``component_id``, numbering them 0, 1, ... 255, 0, ...

    ``mav`` is the pymavlink encoder whose ``<name>_encode`` methods build the
    message objects :meth:`pack` takes.
    """

    __slots__ = ("component_id", "mav", "seq", "system_id")

    def __init__(self, system_id: int, component_id: int) -> None:
        self.mav = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self.system_id = system_id
        self.component_id = component_id
        self.seq = 0

    def pack(self, msg: Any) -> bytes:
        """``msg`` (a pymavlink message object) as a frame with the next sequence number."""
        data = codec.pack(msg, seq=self.seq, system_id=self.system_id, component_id=self.component_id)
        self.seq = (self.seq + 1) % 256
        return data

    def pack_fields(self, layout: codec.Layout, *fields: Any) -> bytes:
        """:meth:`pack` of the message whose fields (``<name>_encode`` order) are ``fields``, without the object."""
        payload = layout.payload_of(*fields)
        data = layout.frame(payload, seq=self.seq, system_id=self.system_id, component_id=self.component_id)
        self.seq = (self.seq + 1) % 256
        return data

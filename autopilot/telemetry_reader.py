"""Telemetry reading: each read from the link becomes the freshest samples, records and counts.

:class:`TelemetryReader` parses what the link delivers, keeps the freshest
airspeed and pitch (:class:`~autopilot.telemetry.Sample`, rejected ones too),
the roll for the wing leveller, the simulated time of the latest
``HIL_STATE_QUATERNION`` (on the :class:`~autopilot.telemetry.TickClock`),
and writes the ``/telemetry`` and ``/sim/true_state`` records. Any message
that is not a measurement (heartbeat, command, ack, status text) goes to the
vehicle protocol's ``on_message``.

The link says what a read is (``datagrams``): on a datagram link (UDP, or in
process) each read is one whole datagram, and an unfinished frame at its end
is counted ``truncated`` and dropped, so it cannot swallow the next
datagram; on a byte stream (serial, TCP) a frame may span reads.

Two paths read a datagram, held equal by one test
(``tests/autopilot/test_autopilot_bridge.py``, "read from their fields"):

* the field path: a datagram of whole valid MAVLink 2 frames that are all
  measurements (what a tick waits for) is unpacked by :func:`hil.mavlink.codec.unpack_datagram`
  and read from the values, without message objects;
* the message path: anything else goes through :func:`hil.mavlink.codec.decode_datagram`
  or, when that cannot, pymavlink's parser, one message object at a time.
"""

from __future__ import annotations

import operator
from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from autopilot.telemetry import (
    Sample,
    TickClock,
    pitch_roll_from_quaternion,
    plausibility,
)
from autopilot.tick_records import LEVEL_WARNING, BridgeCounters, Records
from hil.mavlink import codec

MEASUREMENTS = ("vfr_hud_attitude", "hil_state")
_MSG_VFR_HUD = mavlink.MAVLINK_MSG_ID_VFR_HUD
_MSG_ATTITUDE = mavlink.MAVLINK_MSG_ID_ATTITUDE
_MSG_HIL_STATE = mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION
#: The messages each ``measurement`` source reads (the streams to ask the vehicle for at the loop rate).
MEASURED_BY = {"vfr_hud_attitude": (_MSG_VFR_HUD, _MSG_ATTITUDE), "hil_state": (_MSG_HIL_STATE,)}


def _fields(cls: type, *names: str) -> operator.itemgetter:
    """Picks ``names`` from the wire-order values :func:`hil.mavlink.codec.unpack_datagram` gives for ``cls``."""
    layout = codec.layout_of(cls)
    return operator.itemgetter(*(layout.wire_index(name) for name in names))


_VFR_HUD_FIELDS = _fields(mavlink.MAVLink_vfr_hud_message, "airspeed", "groundspeed", "alt", "climb", "throttle")
_ATTITUDE_FIELDS = _fields(mavlink.MAVLink_attitude_message, "time_boot_ms", "roll", "pitch", "rollspeed", "pitchspeed")
_QUATERNION_AT = codec.layout_of(mavlink.MAVLink_hil_state_quaternion_message).wire_index("attitude_quaternion")
_HIL_STATE_FIELDS = _fields(
    mavlink.MAVLink_hil_state_quaternion_message, "time_usec", "true_airspeed", "ind_airspeed", "pitchspeed",
    "rollspeed", "alt",
)
_VFR_HUD_KEYS = ("airspeed_m_s", "groundspeed_m_s", "altitude_m", "climb_m_s", "throttle_pct")
_ATTITUDE_KEYS = ("pitch_rad", "pitch_rate_rad_s", "roll_rad")
_HIL_STATE_KEYS = ("airspeed_m_s", "pitch_rad", "pitch_rate_rad_s", "roll_rad", "altitude_m")


def _bad_data_kind(reason: str) -> str:
    """Rejection kind of a pymavlink ``BAD_DATA`` by its reason (the simulator's names, ``hil/mavlink/frames.py``)."""
    if reason.startswith("Bad prefix"):
        return "garbage"
    if "CRC" in reason:
        return "bad_crc"
    return "bad_frame"


class TelemetryReader:
    """The freshest measurements from the vehicle ``target_system`` (see the module docstring).

    Parameters
    ----------
    airspeed, pitch:
        The controller's input signals (``min``/``max``: the plausibility envelope).
    measurement:
        ``"vfr_hud_attitude"`` (airspeed from ``VFR_HUD``, pitch and roll from
        ``ATTITUDE``) or ``"hil_state"`` (all from ``HIL_STATE_QUATERNION``).
    target_system:
        The vehicle's system id; measurements from any other are counted in ``other_system``.
    datagrams:
        What the link delivers: ``True`` whole datagrams, ``False`` a byte stream.
    clock, records, counters:
        Shared with the rest of the bridge.
    on_message:
        ``on_message(msg, msg_id, arrival_mono_ns)`` for every other valid message.
    """

    def __init__(
        self, *, airspeed: Any, pitch: Any, measurement: str, target_system: int, datagrams: bool,
        clock: TickClock, records: Records, counters: BridgeCounters, on_message: Callable[[Any, int, int], None],
    ) -> None:
        if measurement not in MEASUREMENTS:
            raise ValueError(f"measurement: got {measurement!r}, allowed: {', '.join(MEASUREMENTS)}")
        self._airspeed_signal, self._pitch_signal = airspeed, pitch
        self._hud_attitude = measurement == "vfr_hud_attitude"
        self._target = target_system
        self._datagrams = datagrams
        self._clock, self._records, self._counters = clock, records, counters
        self._on_other = on_message
        self._parser = mavlink.MAVLink(None)
        self._parser.robust_parsing = True
        self._field_readers = {
            _MSG_VFR_HUD: self._read_vfr_hud, _MSG_ATTITUDE: self._read_attitude, _MSG_HIL_STATE: self._read_hil_state,
        }
        self._object_readers = {
            _MSG_VFR_HUD: self._object_vfr_hud, _MSG_ATTITUDE: self._object_attitude,
            _MSG_HIL_STATE: self._object_hil_state,
        }
        #: The freshest airspeed and pitch (rejected ones too), ``None`` until one came.
        self.airspeed: Sample | None = None
        self.pitch: Sample | None = None
        #: ``(roll_rad, rollspeed_rad_s)`` of the freshest attitude the measurement reads, ``None`` until one came.
        self.roll: tuple[float, float] | None = None
        #: Arrival of the latest ``HIL_STATE_QUATERNION`` (a lockstep tick's deadline), ``None`` until one came.
        self.frame_arrival_mono_ns: int | None = None

    def fresh_arrival(self, after_ns: int | None) -> int | None:
        """The arrival of the later of the freshest airspeed and pitch when both came after ``after_ns``
        (``None``: whenever both came at all), else ``None``."""
        airspeed, pitch = self.airspeed, self.pitch
        if airspeed is None or pitch is None:
            return None
        if after_ns is not None and min(airspeed.arrival_mono_ns, pitch.arrival_mono_ns) <= after_ns:
            return None
        return max(airspeed.arrival_mono_ns, pitch.arrival_mono_ns)

    def read(self, data: bytes, arrival_mono_ns: int) -> None:
        """Parse one read from the link (a datagram, or a stream read) that arrived at ``arrival_mono_ns``."""
        self._counters.chunks += 1
        if self._datagrams and self._read_datagram(data, arrival_mono_ns):
            return
        parser = self._parser
        messages = parser.parse_buffer(data)
        if self._datagrams and parser.buf_len() > 0:
            self._counters.bad_data += 1
            self._counters.reject("truncated")
            parser.buf, parser.buf_index, parser.expected_length = bytearray(), 0, mavlink.HEADER_LEN_V1 + 2
        if not messages:
            return
        for msg in messages:
            self._on_message(msg, arrival_mono_ns)

    def _read_datagram(self, data: bytes, arrival_mono_ns: int) -> bool:
        """The datagram read by the compiled codec when it is whole valid frames (``True``), else nothing done."""
        frames = codec.unpack_datagram(data)
        if frames is None:
            return False
        readers = self._field_readers
        if all(frame[0].msg_id in readers for frame in frames):
            target, counters = self._target, self._counters
            for layout, system_id, _, values, _, _ in frames:
                counters.messages += 1
                if system_id != target:
                    counters.other_system += 1
                else:
                    readers[layout.msg_id](values, arrival_mono_ns)
            return True
        messages = codec.decode_datagram(data, frames)
        if messages is None:
            return False
        for msg in messages:
            self._on_message(msg, arrival_mono_ns)
        return True

    def _on_message(self, msg: Any, arrival_mono_ns: int) -> None:
        msg_id = msg.get_msgId()
        counters = self._counters
        if msg_id < 0 or isinstance(msg, mavlink.MAVLink_unknown):
            counters.bad_data += 1
            unknown = isinstance(msg, mavlink.MAVLink_unknown)
            counters.reject("unknown_id" if unknown else _bad_data_kind(str(getattr(msg, "reason", ""))))
            return
        counters.messages += 1
        reader = self._object_readers.get(msg_id)
        if reader is None:
            self._on_other(msg, msg_id, arrival_mono_ns)
        elif msg.get_srcSystem() != self._target:
            counters.other_system += 1
        else:
            reader(msg, arrival_mono_ns)

    # ------------------------------------------------- one measurement message

    def _object_vfr_hud(self, msg: Any, arrival_mono_ns: int) -> None:
        self._vfr_hud(msg.airspeed, msg.groundspeed, msg.alt, msg.climb, msg.throttle, arrival_mono_ns)

    def _object_attitude(self, msg: Any, arrival_mono_ns: int) -> None:
        self._attitude(msg.time_boot_ms, msg.roll, msg.pitch, msg.rollspeed, msg.pitchspeed, arrival_mono_ns)

    def _object_hil_state(self, msg: Any, arrival_mono_ns: int) -> None:
        self._hil_state(
            msg.time_usec, tuple(msg.attitude_quaternion), msg.true_airspeed, msg.ind_airspeed, msg.pitchspeed,
            msg.rollspeed, msg.alt, arrival_mono_ns,
        )

    def _read_vfr_hud(self, values: tuple[Any, ...], arrival_mono_ns: int) -> None:
        self._vfr_hud(*_VFR_HUD_FIELDS(values), arrival_mono_ns)

    def _read_attitude(self, values: tuple[Any, ...], arrival_mono_ns: int) -> None:
        self._attitude(*_ATTITUDE_FIELDS(values), arrival_mono_ns)

    def _read_hil_state(self, values: tuple[Any, ...], arrival_mono_ns: int) -> None:
        time_usec, true_airspeed, ind_airspeed, pitchspeed, rollspeed, alt = _HIL_STATE_FIELDS(values)
        quaternion = values[_QUATERNION_AT:_QUATERNION_AT + 4]
        self._hil_state(time_usec, quaternion, true_airspeed, ind_airspeed, pitchspeed, rollspeed, alt, arrival_mono_ns)

    def _measure(self, which: str, value: float, vehicle_time_us: int | None, arrival_mono_ns: int) -> str | None:
        """Keep ``value`` as the freshest ``which`` (``"airspeed"`` or ``"pitch"``); why it is rejected, or ``None``."""
        signal = self._airspeed_signal if which == "airspeed" else self._pitch_signal
        reason = plausibility(value, signal.min, signal.max, which)
        if reason is not None:
            self._counters.reject(which)
            self._records.event(arrival_mono_ns, LEVEL_WARNING, "reject", f"rejected {reason}")
        sample = Sample(value, vehicle_time_us, arrival_mono_ns, self._clock.stamp(arrival_mono_ns), reason)
        if which == "airspeed":
            self.airspeed = sample
        else:
            self.pitch = sample
        return reason

    def _vfr_hud(
        self, airspeed: float, groundspeed: float, alt: float, climb: float, throttle: int, arrival_mono_ns: int
    ) -> None:
        reason = None
        airspeed = float(airspeed)
        if self._hud_attitude:
            reason = self._measure("airspeed", airspeed, None, arrival_mono_ns)
        self._records.telemetry(
            arrival_mono_ns, "VFR_HUD", None, reason, _VFR_HUD_KEYS,
            (airspeed, float(groundspeed), float(alt), float(climb), float(throttle)),
        )

    def _attitude(
        self, time_boot_ms: int, roll: float, pitch: float, rollspeed: float, pitchspeed: float, arrival_mono_ns: int
    ) -> None:
        vehicle_time_us = int(time_boot_ms) * 1000
        reason = None
        pitch, roll = float(pitch), float(roll)
        if self._hud_attitude:
            reason = self._measure("pitch", pitch, vehicle_time_us, arrival_mono_ns)
            self.roll = (roll, float(rollspeed))
        self._records.telemetry(
            arrival_mono_ns, "ATTITUDE", vehicle_time_us, reason, _ATTITUDE_KEYS, (pitch, float(pitchspeed), roll)
        )

    def _hil_state(
        self, time_usec: int, quaternion: tuple[float, ...], true_airspeed: int, ind_airspeed: int,
        pitchspeed: float, rollspeed: float, alt: int, arrival_mono_ns: int,
    ) -> None:
        self._counters.frames += 1
        self._clock.sim_time_us = vehicle_time_us = int(time_usec)
        self.frame_arrival_mono_ns = arrival_mono_ns
        pitch, roll = pitch_roll_from_quaternion(tuple(float(v) for v in quaternion))
        pitchspeed = float(pitchspeed)
        altitude_m = alt / 1000.0
        records = self._records
        records.true_state(arrival_mono_ns, vehicle_time_us, true_airspeed / 100.0, pitch, pitchspeed, altitude_m)
        if not self._hud_attitude:
            airspeed = ind_airspeed / 100.0
            reason_a = self._measure("airspeed", airspeed, vehicle_time_us, arrival_mono_ns)
            reason_p = self._measure("pitch", pitch, vehicle_time_us, arrival_mono_ns)
            self.roll = (roll, float(rollspeed))
            records.telemetry(
                arrival_mono_ns, "HIL_STATE_QUATERNION", vehicle_time_us, reason_a or reason_p, _HIL_STATE_KEYS,
                (airspeed, pitch, pitchspeed, roll, altitude_m),
            )

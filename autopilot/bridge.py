"""The loop's pure core: packets in, one tick's commands and records out.

:class:`Bridge` holds everything the autopilot decides and nothing it does:
no socket, no clock, no randomness, no thread. The real-time and lockstep
runners (:mod:`autopilot.runner`) read the link, stamp each packet with its
monotonic arrival time, hand it to :meth:`Bridge.on_packet`, take the tick's
snapshot instant and call :meth:`Bridge.tick`, then send the packets it
returns and hand its records to the recorder. Replay (``autopilot replay``)
builds the same ``Bridge`` from the controller, scenario and config attached
to a run log, feeds the logged ``/mavlink/in`` packets whose arrival is
``<= tick_mono_ns`` before each logged tick, calls ``tick`` with the logged
``tick_mono_ns`` and ``flight_time_s``, and gets bit-identical commands
(docs/CONTRACTS.md, "Replay rule").

The bridge composes parts with one job each, all sharing one
:class:`~autopilot.tick_records.Records`, one
:class:`~autopilot.tick_records.BridgeCounters` and one tick clock
(:class:`~autopilot.telemetry.TickClock`):

* ``telemetry`` (:class:`~autopilot.telemetry_reader.TelemetryReader`): reads from the link -> the freshest samples;
* ``protocol`` (:class:`~autopilot.vehicle_protocol.VehicleProtocol`): heartbeat, message intervals, acks,
  ``DO_CHANGE_SPEED``, disturbances;
* ``failsafe`` (:class:`~autopilot.health.Failsafe`): whether the law may fly, engage and failsafe;
* ``law`` (:class:`~autopilot.law.ControlLaw`) and ``setpoints`` (:class:`~autopilot.setpoints.Setpoints`);
* ``output`` (:class:`~autopilot.outputs.HilOutput` or :class:`~autopilot.outputs.RcOverrideOutput`):
  the actuator packet.

Per tick, in order: the protocol's packets, the disturbances due, the health
check, the law (or the failsafe's released command) and the actuator packet
last (:meth:`Bridge.tick_command`); then the law's state update and the
tick's records (:meth:`Bridge.finish_tick`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from autopilot.config import FlyConfig, parse_config_toml
from autopilot.encoder import FrameEncoder
from autopilot.errors import ConfigError
from autopilot.health import Failsafe
from autopilot.law import ControlLaw
from autopilot.link import delivers_datagrams
from autopilot.outputs import HilOutput, RcOverrideOutput
from autopilot.scenario import Scenario, parse_scenario_toml
from autopilot.setpoints import Setpoints
from autopilot.telemetry import TickClock
from autopilot.telemetry_reader import MEASURED_BY, TelemetryReader
from autopilot.tick_records import (
    LEVEL_DEBUG,
    LEVEL_ERROR,
    LEVEL_INFO,
    LEVEL_WARNING,
    BridgeCounters,
    Records,
    append_tick_records,
    built,
)
from autopilot.vehicle_protocol import VehicleProtocol

__all__ = ["LEVEL_DEBUG", "LEVEL_ERROR", "LEVEL_INFO", "LEVEL_WARNING", "Bridge", "BridgeCounters", "TickOutput"]

#: Names the bridge expects for the controller's inputs and outputs, in order.
INPUT_NAMES = ("airspeed", "pitch")
OUTPUT_NAMES = ("elevator", "throttle")
_NOT_SATURATED = (False, False)


@dataclass(frozen=True, slots=True)
class TickOutput:
    """What one tick decided.

    Attributes
    ----------
    tick:
        Tick index since the bridge was built, 0-based.
    tick_mono_ns, flight_time_s:
        As passed to :meth:`Bridge.tick`.
    packets:
        MAVLink 2 frames to send, in order (heartbeat, requests, acks,
        disturbance, then the actuator packet last).
    records:
        ``(topic, mono_ns, payload)`` for the recorder: the telemetry,
        true-state and event records since the previous tick, then this
        tick's ``/setpoint``, ``/command`` and ``/controller_state``.
    engaged:
        Whether the law flew this tick (``False`` before engage and in failsafe).
    command:
        ``(elevator_rad, throttle_norm)`` sent (trim when not engaged).
    setpoint:
        ``(airspeed_m_s, pitch_rad)``.
    measured:
        ``(airspeed_m_s, pitch_rad)`` the law used, ``None`` when not engaged.
    telemetry_arrival_mono_ns:
        Arrival of the freshest measurement the tick used (``None`` if none).
    unlimited, saturated:
        The law's output before the position/rate limits, and whether a limit
        was active, per actuator.
    messages:
        Human-readable events of this tick (engage, failsafe, ...), for a status line.
    """

    tick: int
    tick_mono_ns: int
    flight_time_s: float
    packets: tuple[bytes, ...]
    records: list[tuple[str, int, dict[str, Any]]]
    engaged: bool
    command: tuple[float, float]
    setpoint: tuple[float, float]
    measured: tuple[float, float] | None
    telemetry_arrival_mono_ns: int | None
    unlimited: tuple[float, float] = (math.nan, math.nan)
    saturated: tuple[bool, bool] = (False, False)
    messages: tuple[str, ...] = ()


def _check_controller(controller: Any, config: FlyConfig) -> None:
    if abs(float(controller.rate_hz) - config.timing.rate_hz) > 1e-9 * config.timing.rate_hz:
        raise ConfigError(
            f"rate_hz: got {config.timing.rate_hz!r}, but the controller file is discretized for "
            f"{controller.rate_hz!r} Hz; allowed: the controller's rate (redesign with --rate-hz)"
        )
    names_in = tuple(s.name for s in controller.inputs)
    names_out = tuple(s.name for s in controller.outputs)
    if names_in != INPUT_NAMES or names_out != OUTPUT_NAMES:
        raise ConfigError(
            f"controller: inputs {names_in} and outputs {names_out}, allowed: inputs {INPUT_NAMES} "
            f"and outputs {OUTPUT_NAMES} (the longitudinal airspeed/pitch loop)"
        )


def _law(controller: Any, config: FlyConfig) -> ControlLaw:
    inputs, outputs = tuple(controller.inputs), tuple(controller.outputs)
    return ControlLaw(
        A=np.asarray(controller.A, dtype=float),
        B=np.asarray(controller.B, dtype=float),
        C=np.asarray(controller.C, dtype=float),
        D=np.asarray(controller.D, dtype=float),
        dt_s=float(controller.dt_s),
        input_per_model_unit=[s.per_model_unit for s in inputs],
        output_trim=[s.trim for s in outputs],
        output_per_model_unit=[s.per_model_unit for s in outputs],
        output_min=[s.min for s in outputs],
        output_max=[s.max for s in outputs],
        output_rate_limit_per_s=[s.rate_limit_per_s for s in outputs],
        anti_windup=config.law.anti_windup,
        anti_windup_gain=config.law.anti_windup_gain,
    )


def _output(encoder: FrameEncoder, elevator: Any, config: FlyConfig) -> HilOutput | RcOverrideOutput:
    if config.output.kind == "hil":
        return HilOutput(encoder, elevator, lockstep=config.timing.lockstep)
    return RcOverrideOutput(
        encoder, elevator, rc=config.output.rc, wing_leveller=config.output.wing_leveller,
        target_system=config.link.target_system, target_component=config.link.target_component,
    )


class Bridge:
    """Deterministic per-tick core of the autopilot (see the module docstring).

    Parameters
    ----------
    controller:
        A :class:`design.controller_file.ControllerFile` (uses the discrete
        ``A, B, C, D``, ``dt_s``, ``rate_hz``, ``inputs``, ``outputs``).
    scenario:
        The setpoint scenario (:func:`autopilot.scenario.parse_scenario_toml`).
    config:
        The effective :class:`~autopilot.config.FlyConfig` (after the CLI merge).
    datagrams:
        What the link delivers (its ``delivers_datagrams``, :mod:`autopilot.link`):
        ``True`` (the default) whole datagrams, one per read (UDP, or in process);
        ``False`` a byte stream (serial, TCP).

    Replay constructs it with :meth:`from_texts` from the run log's attachments
    ``controller.json``, ``scenario.toml`` and ``config.toml``.
    """

    def __init__(self, controller: Any, scenario: Scenario, config: FlyConfig, *, datagrams: bool = True) -> None:
        _check_controller(controller, config)
        self.config = config
        self.scenario = scenario
        self.controller = controller
        airspeed, pitch = controller.inputs
        self.law = _law(controller, config)
        self._trim_command = tuple(float(s.trim) for s in controller.outputs)
        self.setpoints = Setpoints(scenario, controller.inputs)
        self.counters = BridgeCounters()
        self._records = records = Records()
        self.clock = clock = TickClock(lockstep=config.timing.lockstep)
        link = config.link
        encoder = FrameEncoder(link.source_system, link.source_component)
        self.protocol = VehicleProtocol(
            encoder=encoder, clock=clock, records=records, counters=self.counters, setpoints=self.setpoints,
            airspeed=airspeed, target_system=link.target_system, target_component=link.target_component,
            gcs_system=link.gcs_system, streams=MEASURED_BY[link.measurement], period_ns=config.timing.period_ns,
            heartbeat_interval_s=link.heartbeat_interval_s, disturbances=scenario.disturbances,
            send_disturbances=config.simulator.disturbances,
        )
        self.telemetry = TelemetryReader(
            airspeed=airspeed, pitch=pitch, measurement=link.measurement, target_system=link.target_system,
            datagrams=datagrams, clock=clock, records=records, counters=self.counters,
            on_message=self.protocol.on_message,
        )
        self.output = _output(encoder, controller.outputs[0], config)
        self.failsafe = Failsafe(
            period_ns=config.timing.period_ns, telemetry_timeout_ticks=config.link.telemetry_timeout_ticks,
            heartbeat_timeout_s=config.link.heartbeat_timeout_s, released=self.output.released, records=records,
            counters=self.counters,
        )
        self.datagrams = datagrams
        self._tick = 0
        self._unfinished: tuple[TickOutput, Any, tuple[Any, ...]] | None = None

    @classmethod
    def from_texts(
        cls, controller_json: str, scenario_toml: str, config_toml: str, *, source: str = "run log",
        datagrams: bool | None = None,
    ) -> Bridge:
        """Build from the texts of the controller, scenario and config files (replay's entry).

        ``datagrams`` ``None``: what the link of the config's ``connect`` delivers
        (:func:`autopilot.link.delivers_datagrams`), as in the run.
        """
        from design.controller_file import parse_controller_document

        controller = parse_controller_document(controller_json, source=f"{source}: controller.json")
        scenario = parse_scenario_toml(scenario_toml, source=f"{source}: scenario.toml")
        config = parse_config_toml(config_toml, source=f"{source}: config.toml", legacy=True)
        if datagrams is None:
            datagrams = delivers_datagrams(config.link.connect)
        return cls(controller, scenario, config, datagrams=datagrams)

    # ------------------------------------------------------------------ state

    @property
    def vehicle_seen(self) -> bool:
        """Whether a heartbeat from the vehicle's autopilot has arrived."""
        return self.protocol.vehicle_seen

    @property
    def frames(self) -> int:
        """``HIL_STATE_QUATERNION`` frames received (lockstep ticks on each)."""
        return self.counters.frames

    @property
    def sim_time_us(self) -> int | None:
        """``time_usec`` of the latest ``HIL_STATE_QUATERNION``, if any."""
        return self.clock.sim_time_us

    @property
    def frame_arrival_mono_ns(self) -> int | None:
        """Arrival of the latest ``HIL_STATE_QUATERNION`` (a lockstep tick's deadline)."""
        return self.telemetry.frame_arrival_mono_ns

    @property
    def engaged(self) -> bool:
        return self.failsafe.engaged

    # --------------------------------------------------------------- packets in

    def fresh_telemetry_arrival(self, after_ns: int | None) -> int | None:
        """The arrival of the later of the latest airspeed and pitch when both came after ``after_ns``, else ``None``.

        ``after_ns`` ``None``: whenever both have arrived at all.
        """
        return self.telemetry.fresh_arrival(after_ns)

    def on_packet(self, data: bytes, arrival_mono_ns: int) -> None:
        """Parse one read from the link (a datagram, or a stream read) and update the freshest telemetry
        (:meth:`autopilot.telemetry_reader.TelemetryReader.read`)."""
        self.telemetry.read(data, arrival_mono_ns)

    # ------------------------------------------------------------------- tick

    def prepare_tick(self, flight_time_s: float) -> None:
        """Work out what the tick at ``flight_time_s`` needs that no packet changes (the scenario's offsets).

        A runner calls it before waiting for the tick, to take it out of the
        time from the measurement to the command; the tick is the same without it.
        """
        self.setpoints.prepare(flight_time_s)

    def setpoint(self, flight_time_s: float) -> tuple[float, float]:
        """The setpoint ``(airspeed_m_s, pitch_rad)`` at ``flight_time_s``: base + scenario."""
        return self.setpoints.at(flight_time_s)

    def tick(self, tick_mono_ns: int, flight_time_s: float) -> TickOutput:
        """Run one tick at snapshot instant ``tick_mono_ns`` and flight time ``flight_time_s``.

        The same as :meth:`tick_command` followed by :meth:`finish_tick`.
        """
        out = self.tick_command(tick_mono_ns, flight_time_s)
        self.finish_tick(out)
        return out

    def tick_command(self, tick_mono_ns: int, flight_time_s: float) -> TickOutput:
        """The first half of a tick: everything up to the packets, the command last.

        The law's state update and this tick's ``/setpoint``, ``/command`` and
        ``/controller_state`` records wait for :meth:`finish_tick`, which
        must be called before the next tick: a runner sends the packets in
        between, so the time from the measurement to the command holds only
        what the command needs (the law's ``D e``, limits and the encoding).
        Until then ``records`` holds the telemetry and event records only, the telemetry payloads not yet built.
        """
        if self._unfinished is not None:
            raise RuntimeError("Bridge.tick_command() before finish_tick() of the previous tick")
        packets: list[bytes] = []
        protocol, telemetry, law = self.protocol, self.telemetry, self.law
        protocol.packets(tick_mono_ns, packets)
        protocol.disturbances(tick_mono_ns, flight_time_s, packets)
        setpoint = self.setpoints.at(flight_time_s)
        now_ns = self.clock.stamp(tick_mono_ns)
        airspeed, pitch = telemetry.airspeed, telemetry.pitch
        reason = self.failsafe.check(now_ns, protocol.heartbeat_stamp_ns, airspeed, pitch)
        if reason is None:
            measured = (airspeed.value, pitch.value)  # type: ignore[union-attr]  # healthy: both are there
            arrival = max(airspeed.arrival_mono_ns, pitch.arrival_mono_ns)  # type: ignore[union-attr]
            error = law.error_model(setpoint, measured)
            if self.failsafe.engage(tick_mono_ns, flight_time_s):
                law.engage(error, law.last_command)
            command, unlimited, saturated = law.output(error)
        else:
            measured = arrival = error = None
            self._fail_safe(reason, now_ns, tick_mono_ns, flight_time_s)
            command = unlimited = self._trim_command
            saturated = _NOT_SATURATED
        engaged = reason is None
        elevator, throttle = command
        sent = self.output.command(elevator, throttle, engaged, self.clock.sim_time_us, flight_time_s, telemetry.roll)
        packets.append(sent[0])
        records, messages = self._records.take()
        tick = self._tick
        self._tick += 1
        out = TickOutput(
            tick=tick, tick_mono_ns=tick_mono_ns, flight_time_s=flight_time_s, packets=tuple(packets), records=records,
            engaged=engaged, command=(elevator, throttle), setpoint=setpoint, measured=measured,
            telemetry_arrival_mono_ns=arrival, unlimited=(unlimited[0], unlimited[1]),
            saturated=(saturated[0], saturated[1]), messages=messages,
        )
        self._unfinished = (out, error, sent)
        return out

    def _fail_safe(self, reason: str, now_ns: int, tick_mono_ns: int, flight_time_s: float) -> None:
        """A tick the law may not fly: the failsafe's events, the streams asked for again when the vehicle is there
        but its measurements are not, and the law holding trim."""
        self.failsafe.disengage(reason, tick_mono_ns, flight_time_s)
        if self.failsafe.vehicle_fresh(now_ns, self.protocol.heartbeat_stamp_ns):
            self.protocol.ask_again()
        self.law.hold(self._trim_command)

    def finish_tick(self, out: TickOutput) -> None:
        """The second half of the tick :meth:`tick_command` returned: the law's state update, the tick's records."""
        if self._unfinished is None or self._unfinished[0] is not out:
            raise RuntimeError("Bridge.finish_tick() for a tick that is not the one in progress")
        _, error, sent = self._unfinished
        self._unfinished = None
        if out.engaged:
            self.law.update()
        append_tick_records(
            built(out.records), out, output=self.config.output.kind, elevator_norm=sent[1], elevator_pwm_us=sent[2],
            throttle_pwm_us=sent[3], error_model=error, law_state=self.law.state.tolist(),
        )

    def stop(self, mono_ns: int, reason: str) -> TickOutput:
        """The last packets of a run: trim (``hil``) or release (``rc-override``), and a ``stop`` event."""
        self.failsafe.stop(reason)
        elevator, throttle = self._trim_command
        packets = (self.output.stop(elevator, throttle, self.clock.sim_time_us),)
        self._records.event(mono_ns, LEVEL_INFO, "stop", f"stopped ({reason}); {self.output.stopped}")
        records, messages = self._records.take()
        return TickOutput(
            tick=self._tick,
            tick_mono_ns=mono_ns,
            flight_time_s=float("nan"),
            packets=packets,
            records=built(records),
            engaged=False,
            command=self._trim_command,
            setpoint=self.setpoint(0.0),
            measured=None,
            telemetry_arrival_mono_ns=None,
            messages=messages,
        )

    def take_records(self) -> list[tuple[str, int, dict[str, Any]]]:
        """Records accumulated by :meth:`on_packet` since the last tick (e.g. while waiting to start)."""
        records, _ = self._records.take()
        return built(records)

"""The simulated vehicle on a UDP socket: pacing, lockstep, peers, counters.

:class:`Simulator` binds one UDP socket (loopback unless the configuration
explicitly allows otherwise), answers whoever sends it valid MAVLink (a
*peer*, :mod:`hil.sim.port`) and runs in one
of two clocks:

* **Real time**: physics steps are due at absolute monotonic deadlines
  ``t0 + k / (physics_rate * speedup)``; the loop sleeps in ``select`` until
  the next telemetry or override-lapse step or the next datagram, catches the
  physics up to the wall clock, then applies what it received at that step.
  It wakes ``realtime_send_lead_s`` (learned, :mod:`hil.sim.pacing`) before a
  telemetry step, steps the physics to it and builds the frame, then polls
  the socket until the step's instant and sends: the frame leaves at its
  instant, not after a wake-up and the work. A command that arrives in that
  lead applies from the telemetry step on, not from the step before it.
  A stall longer than :data:`MAX_CATCH_UP_S` of wall time is not caught up:
  the deadlines are re-anchored and the slip is counted.
* **Lockstep**: the simulator is the clock. Once a peer is known it sends one
  frame per control period (due telemetry, pending STATUSTEXT, and always
  last ``HIL_STATE_QUATERNION`` with ``time_usec`` = the frame's simulated
  time), waits for one answer (``HIL_ACTUATOR_CONTROLS`` with the lockstep
  flag, or ``RC_CHANNELS_OVERRIDE``, from the controller's system id), then
  advances one control period. Without an answer within
  ``lockstep_timeout_s`` it says so on STATUSTEXT, counts it and sends the
  frame's ``HIL_STATE_QUATERNION`` again.

Nothing here prints; :meth:`Simulator.stats` reports the counters.
"""

from __future__ import annotations

import math
import select
import time
from collections import Counter
from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from design.aircraft_file import Aircraft, read_aircraft_file
from hil.mavlink.frames import REJECT_KINDS, Encoder, FrameParser
from hil.mavlink.signing import FrameSigner, SignatureChecker
from hil.sim.config import SimConfig
from hil.sim.errors import SimError
from hil.sim.flight_model import make_vehicle
from hil.sim.inputs import LOCKSTEP_FLAG, ControlInputs
from hil.sim.pacing import SendLead, SendTiming
from hil.sim.port import UdpPort
from hil.sim.services import COMPONENT_ID, SYSTEM_ID, Services, parameters
from hil.sim.settings import vehicle_settings
from hil.sim.telemetry import Schedule, TelemetryBuilder

#: Real time: a lag behind the wall clock longer than this is not caught up.
MAX_CATCH_UP_S = 0.25
#: Minimum simulated seconds between two STATUSTEXT reports of rejected input.
REJECT_REPORT_INTERVAL_S = 1.0
#: Longest run of physics steps done as one lifted matrix product.
MAX_CHUNK_STEPS = 50

Stop = Callable[[], bool]


def _load_aircraft(config: SimConfig) -> Aircraft:
    """The configured aircraft, read from its file when given as a path."""
    if isinstance(config.aircraft, Aircraft):
        return config.aircraft
    try:
        return read_aircraft_file(config.aircraft)
    except ValueError as exc:  # design.errors.AircraftFileError
        raise SimError(f"cannot load the aircraft: {exc}") from exc


def _wire(config: SimConfig, rejected: Counter[str]) -> tuple[SignatureChecker | None, FrameParser, Encoder]:
    """The vehicle's end of the wire: the signature check (when signing), the frame parser, the encoder."""
    signing = config.signing
    checker = None if signing is None else SignatureChecker(signing)
    signer = None if checker is None else FrameSigner(signing, floor=lambda: checker.highest_timestamp)
    encoder = Encoder(system_id=SYSTEM_ID, component_id=COMPONENT_ID, signer=signer)
    return checker, FrameParser(rejected, checker), encoder


class Simulator:
    """A simulated fixed-wing vehicle speaking MAVLink 2 over UDP.

    Use as a context manager (binds on enter, closes on exit), then call
    :meth:`run` until ``stop()`` returns True. ``clock`` is the monotonic
    clock in seconds (injected for pacing).
    """

    def __init__(self, config: SimConfig, *, clock: Callable[[], float] = time.monotonic) -> None:
        self.config = config
        self._clock = clock
        self.aircraft = aircraft = _load_aircraft(config)
        self.settings = vehicle_settings(aircraft)
        self.vehicle = make_vehicle(
            aircraft, self.settings, config, chunk_steps=min(config.steps_per_frame, MAX_CHUNK_STEPS)
        )
        self._step_us = 1e6 / config.physics_rate_hz
        self.rejected: Counter[str] = Counter(dict.fromkeys(REJECT_KINDS, 0))
        self._checker, self._parser, self._encoder = _wire(config, self.rejected)
        self._schedule = Schedule(config.telemetry_rates_hz(), physics_rate_hz=config.physics_rate_hz)
        home = (self.settings.latitude_deg, self.settings.longitude_deg, self.settings.altitude_m)
        self._builder = TelemetryBuilder(self._encoder.mav, elevator=aircraft.input("elevator"), home=home)
        self._inputs = ControlInputs(
            self.vehicle,
            controller_sysid=config.controller_sysid,
            override_timeout_s=config.override_timeout_s,
            rejected=self.rejected,
        )
        trim_airspeed = aircraft.output("airspeed").trim
        self._services = Services(
            self._encoder.mav,
            self._schedule,
            parameters(config, self.settings, trim_airspeed),
            lockstep=config.lockstep,
            apply_impulse=self._impulse,
        )
        self._notices: list[tuple[int, str]] = []
        self._refused_systems: set[int] = set()
        self._reported: dict[str, int] = dict.fromkeys(REJECT_KINDS, 0)
        self._last_report_us = -(10**12)
        self.counters: Counter[str] = Counter(
            datagrams_in=0, messages_in=0, messages_out=0, datagrams_out=0, send_errors=0,
            lockstep_frames=0, lockstep_timeouts=0, realtime_slips=0, impulses=0,
        )
        self._load_permille = 0
        self._port = UdpPort(
            config.listen_host,
            config.listen_port,
            flood_packets_per_s=config.flood_packets_per_s,
            flood_burst_packets=config.flood_burst_packets,
            counters=self.counters,
            rejected=self.rejected,
            clock=clock,
            fixed_peers=tuple(config.out_addresses()),
        )
        lead_s = config.realtime_send_lead_s
        self._send_lead = SendLead(lead_s) if lead_s > 0.0 and not config.lockstep else None
        self._send_timing = SendTiming()
        #: Real time: (t0, s0, steps per wall second), where step s is due at t0 + (s - s0) / rate.
        self._grid = (clock(), 0, config.physics_rate_hz * config.speedup)

    # -- socket ---------------------------------------------------------------------------

    def __enter__(self) -> Simulator:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def open(self) -> None:
        """Bind the UDP socket (``config.listen_host:listen_port``; port 0 = any free one)."""
        self._port.open()

    def close(self) -> None:
        """Close the socket (idempotent)."""
        self._port.close()

    @property
    def port(self) -> int:
        """The bound UDP port."""
        return self._port.port

    @property
    def connect_url(self) -> str:
        """pymavlink connection string a client uses to reach the simulator."""
        return f"udpout:{self.config.listen_host}:{self.port}"

    # -- running --------------------------------------------------------------------------

    def run(
        self,
        stop: Stop,
        *,
        housekeeping: Callable[[], None] | None = None,
        housekeeping_interval_s: float = 0.05,
    ) -> None:
        """Run until ``stop()`` is true (checked at least every ``housekeeping_interval_s``).

        ``housekeeping`` is called at about that interval of wall time.
        """
        self._port.bound()
        if self.config.lockstep:
            self._run_lockstep(stop, housekeeping, housekeeping_interval_s)
        else:
            self._run_realtime(stop, housekeeping, housekeeping_interval_s)

    def _run_realtime(self, stop: Stop, housekeeping: Callable[[], None] | None, interval_s: float) -> None:
        clock = self._clock
        steps_per_s = self.config.physics_rate_hz * self.config.speedup
        max_lag_steps = int(MAX_CATCH_UP_S * steps_per_s) + 1
        lead = self._send_lead
        t0, s0 = clock(), self.vehicle.steps
        self._grid = (t0, s0, steps_per_s)
        next_housekeeping = t0
        load_window_start, busy_s = t0, 0.0
        timed_out = False
        while not stop():
            woke = clock()
            target = s0 + int((woke - t0) * steps_per_s)
            if target - self.vehicle.steps > max_lag_steps:
                self.counters["realtime_slips"] += 1
                t0, s0 = woke, self.vehicle.steps
                self._grid = (t0, s0, steps_per_s)
                target = s0
            due = self._schedule.next_due_step() if lead is not None else None
            early = due is not None and due > target and self._instant(due) - woke <= lead.lead_s
            messages = self._advance_to(due if early else target)
            held_s = 0.0
            if messages:
                due_at = self._instant(self.vehicle.steps)
                ready = clock()
                if early and timed_out:
                    lead.observe(ready - (due_at - lead.lead_s))
                if ready < due_at:
                    self._hold_until(due_at)
                sending = clock()
                held_s = max(0.0, sending - ready)
                self._send(messages)
                self._send_timing.observe(sending - due_at)
            self._receive(lockstep=False)
            now = clock()
            if housekeeping is not None and now >= next_housekeeping:
                housekeeping()
                next_housekeeping = now + interval_s
            busy_s += clock() - woke - held_s
            if now - load_window_start >= 1.0:
                self._load_permille = int(1000.0 * busy_s / (now - load_window_start))
                load_window_start, busy_s = now, 0.0
            next_step = self._next_event_step()
            wait = interval_s
            if next_step is not None:
                wake_at = self._instant(next_step)
                if lead is not None and next_step == self._schedule.next_due_step():
                    wake_at -= lead.lead_s
                wait = min(wait, wake_at - clock())
            timed_out = True
            if wait > 0.0:
                readable, _, _ = select.select([self._port.sock], [], [], wait)
                timed_out = not readable

    def _instant(self, step: int) -> float:
        """Real time: the wall-clock instant physics step ``step`` is due at."""
        t0, s0, steps_per_s = self._grid
        return t0 + (step - s0) / steps_per_s

    def _hold_until(self, instant: float) -> None:
        """Real time: poll the socket without sleeping until ``instant`` (a frame waits, built, for its instant)."""
        clock = self._clock
        while clock() < instant:
            self._receive(lockstep=False)

    def _run_lockstep(self, stop: Stop, housekeeping: Callable[[], None] | None, interval_s: float) -> None:
        clock = self._clock
        next_housekeeping = clock()
        while not self._port.peers and not stop():
            select.select([self._port.sock], [], [], interval_s)
            self._receive(lockstep=True)
            if housekeeping is not None and clock() >= next_housekeeping:
                housekeeping()
                next_housekeeping = clock() + interval_s
        steps = self.config.steps_per_frame
        spin_s = self.config.lockstep_spin_s
        while not stop():
            self._emit_frame()
            answered = self._spin_for_answer(spin_s) if spin_s > 0.0 else False
            deadline = clock() + self.config.lockstep_timeout_s
            while not answered and not stop():
                now = clock()
                if housekeeping is not None and now >= next_housekeeping:
                    housekeeping()
                    next_housekeeping = now + interval_s
                if now >= deadline:
                    self._lockstep_timeout()
                    deadline = clock() + self.config.lockstep_timeout_s
                readable, _, _ = select.select([self._port.sock], [], [], min(interval_s, max(deadline - now, 0.0)))
                if readable:
                    answered = self._receive(lockstep=True)
            if not answered:
                return
            self._advance_to(self.vehicle.steps + steps, emit=False)

    def _spin_for_answer(self, spin_s: float) -> bool:
        """Poll the socket without sleeping for up to ``spin_s``; True when the lockstep answer came."""
        clock = self._clock
        until = clock() + spin_s
        while True:
            if self._receive(lockstep=True):
                return True
            if clock() >= until:
                return False

    def _lockstep_timeout(self) -> None:
        self.counters["lockstep_timeouts"] += 1
        t_s = self.vehicle.time_us / 1e6
        text = f"lockstep: no answer in {self.config.lockstep_timeout_s:g}s at t={t_s:.3f}s"
        self._notices.append((mavlink.MAV_SEVERITY_WARNING, text))
        state = self.vehicle.snapshot()
        messages = self._take_notices()
        messages.append(self._builder.build("HIL_STATE_QUATERNION", state, self._status_fields()))
        self._send(messages)

    # -- physics and telemetry ------------------------------------------------------------

    def _next_event_step(self, *, telemetry: bool = True) -> int | None:
        candidates = []
        due = self._schedule.next_due_step() if telemetry else None
        if due is not None:
            candidates.append(due)
        lapse_us = self._inputs.next_lapse_us()
        if lapse_us is not None:
            candidates.append(math.ceil(lapse_us / self._step_us - 1e-9))
        return min(candidates) if candidates else None

    def _advance_to(self, target: int, *, emit: bool = True) -> list[mavlink.MAVLink_message]:
        """Step the physics to ``target``; with ``emit``, send what falls due on the way.

        What falls due at ``target`` itself is returned, not sent: the
        real-time loop may have got there ahead of the wall clock.
        """
        vehicle = self.vehicle
        while True:
            messages = self._due_messages() if emit else []
            if vehicle.steps >= target:
                return messages
            if messages:  # a step passed on the way (the loop woke late): out at once, and counted late
                self._send(messages)
                self._send_timing.observe(self._clock() - self._instant(vehicle.steps))
            event = self._next_event_step(telemetry=emit)
            stop_at = target if event is None else min(target, max(event, vehicle.steps + 1))
            vehicle.step(stop_at - vehicle.steps)
            self._check_lapse()

    def _check_lapse(self) -> None:
        lapsed = self._inputs.check_lapse(self.vehicle.time_us)
        for name in lapsed:
            timeout = self.config.override_timeout_s
            self._notices.append((mavlink.MAV_SEVERITY_WARNING, f"RC override {name} lapsed ({timeout:g}s), to trim"))

    def _due_messages(self) -> list[mavlink.MAVLink_message]:
        """Real time: what is due at the current step (telemetry and pending notices)."""
        names = self._schedule.take_due(self.vehicle.steps)
        self._report_rejections()
        if not names and not self._notices:
            return []
        state = self.vehicle.snapshot()
        status = self._status_fields()
        messages = self._take_notices()
        messages += [self._builder.build(name, state, status) for name in names]
        return messages

    def _emit_frame(self) -> None:
        """Lockstep: due telemetry, notices, and HIL_STATE_QUATERNION last."""
        step = self.vehicle.steps
        names = self._schedule.take_due(step, exclude="HIL_STATE_QUATERNION")
        self._report_rejections()
        state = self.vehicle.snapshot()
        status = self._status_fields()
        messages = [self._builder.build(name, state, status) for name in names]
        messages += self._take_notices()
        messages.append(self._builder.build("HIL_STATE_QUATERNION", state, status))
        self._send(messages)
        self.counters["lockstep_frames"] += 1

    def _take_notices(self) -> list[mavlink.MAVLink_message]:
        out = [self._encoder.mav.statustext_encode(sev, text[:50].encode("ascii", "replace")) for sev, text in self._notices]
        self._notices.clear()
        return out

    def _report_rejections(self) -> None:
        now_us = self.vehicle.time_us
        if now_us - self._last_report_us < REJECT_REPORT_INTERVAL_S * 1e6:
            return
        changed = [k for k in REJECT_KINDS if self.rejected[k] != self._reported[k]]
        if not changed:
            return
        for kind in changed:
            self._notices.append((mavlink.MAV_SEVERITY_WARNING, f"rejected {kind}: {self.rejected[kind]} total"))
            self._reported[kind] = self.rejected[kind]
        self._last_report_us = now_us

    def _status_fields(self) -> dict[str, int]:
        r = self.rejected
        datagrams = max(self.counters["datagrams_in"], 1)
        return {
            "load_permille": 0 if self.config.lockstep else self._load_permille,
            "drop_rate_cpercent": int(10000 * r["flood"] / datagrams),
            "errors_comm": sum(r.values()),
            "errors_count1": r["bad_crc"],
            "errors_count2": r["garbage"] + r["truncated"] + r["bad_frame"],
            "errors_count3": r["unknown_id"],
            "errors_count4": r["wrong_sysid"] + r["non_finite"] + r["pwm_out_of_range"],
        }

    def _impulse(self, e0_airspeed: float, e0_pitch: float) -> str | None:
        outputs = [s.name for s in self.aircraft.outputs]
        e0 = [0.0] * len(outputs)
        e0[outputs.index("airspeed")] = e0_airspeed
        e0[outputs.index("pitch")] = e0_pitch
        try:
            self.vehicle.apply_impulse(e0)
        except SimError as exc:
            self._notices.append((mavlink.MAV_SEVERITY_WARNING, str(exc)))
            return str(exc)
        self.counters["impulses"] += 1
        return None

    # -- the wire -------------------------------------------------------------------------

    def _send(self, messages: list[mavlink.MAVLink_message]) -> None:
        if not messages or not self._port.peers:
            return
        packets = [self._encoder.pack(m) for m in messages]
        self.counters["messages_out"] += len(packets)
        if self.config.packs_frames:
            packets = [b"".join(packets)]
        self._port.send_to_peers(packets)

    def _receive(self, *, lockstep: bool) -> bool:
        """Drain the socket; True when a lockstep answer was accepted (draining stops there)."""
        now = self._clock()
        for data, address in self._port.datagrams(now):
            messages = self._parser.parse(data)
            if not messages:
                continue
            self._port.touch_peer(address, now)
            answered = False
            for msg in messages:
                self.counters["messages_in"] += 1
                answered = self._handle(msg) or answered
            if lockstep and answered:
                return True
        return False

    def _handle(self, msg: mavlink.MAVLink_message) -> bool:
        """Act on one message; True when it is a lockstep answer."""
        kind = msg.get_type()
        now_us = self.vehicle.time_us
        if kind == "HIL_ACTUATOR_CONTROLS":
            accepted = self._inputs.hil_actuator_controls(msg, now_us)
            return accepted and bool(msg.flags & LOCKSTEP_FLAG)
        if kind == "RC_CHANNELS_OVERRIDE":
            if msg.target_system != SYSTEM_ID:
                return False
            return self._inputs.rc_channels_override(msg, now_us)
        source = msg.get_srcSystem()
        reply = self._services.handle(msg, self.vehicle.steps, from_controller=source == self.config.controller_sysid)
        if reply is not None:
            if reply.refused:
                self._refuse(source)
            messages = list(reply.messages)
            if reply.send_once:
                state = self.vehicle.snapshot()
                status = self._status_fields()
                messages += [self._builder.build(name, state, status) for name in reply.send_once]
            self._send(messages)
        return False

    def _refuse(self, source: int) -> None:
        """Count a request from a system other than the controller's; say so once per system."""
        self.rejected["wrong_sysid"] += 1
        if source not in self._refused_systems:
            self._refused_systems.add(source)
            text = f"sys {source} refused: commands from {self.config.controller_sysid} only"
            self._notices.append((mavlink.MAV_SEVERITY_WARNING, text))

    # -- reporting ------------------------------------------------------------------------

    def stats(self) -> dict[str, Any]:
        """Counters and the current state (cheap; does not read the sensors)."""
        vehicle = self.vehicle
        airspeed, pitch = vehicle.true_airspeed_pitch()
        return {
            "time_s": vehicle.time_us / 1e6,
            "steps": vehicle.steps,
            "airspeed_m_s": airspeed,
            "pitch_rad": pitch,
            "elevator_rad": vehicle.elevator.position,
            "throttle_norm": vehicle.throttle.position,
            "elevator_command_rad": vehicle.elevator.command,
            "throttle_command_norm": vehicle.throttle.command,
            "clipped_commands": vehicle.elevator.clipped_commands + vehicle.throttle.clipped_commands,
            "accepted_commands": self._inputs.accepted,
            "override_lapses": self._inputs.lapses,
            "last_command_time_us": self._inputs.last_command_time_us,
            "rejected": {k: int(self.rejected[k]) for k in REJECT_KINDS},
            "rejected_total": int(sum(self.rejected.values())),
            "peers": len(self._port.peers),
            "telemetry_rates_hz": {name: self._schedule.rate_hz(name) for name in self.config.telemetry_rates_hz()},
            "signing": None if self._checker is None else self._checker.report(),
            "realtime_sends": None if self.config.lockstep else self._send_timing.report(self._send_lead),
            **{k: int(v) for k, v in self.counters.items()},
        }

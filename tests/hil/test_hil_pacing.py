"""Real time: the learned send lead (``hil.sim.pacing``) and frames sent at their instant.

The unit tests feed :class:`SendLead` and :class:`SendTiming` numbers and
check the rule of the module docstring. The simulator tests run it over real
UDP: in its own process (what ``stats()["realtime_sends"]`` says, and that a
command still reaches the vehicle), and in this process with a recording
proxy around its socket and a recording wrapper around the vehicle's
``snapshot`` (test doubles that only note the monotonic time of each
``sendto`` and each frame build) to check logic, not speed: no telemetry
frame leaves before its instant, the lead builds frames before it, and a
command read while a built frame waits for its instant applies from that
frame's step on.
"""

from __future__ import annotations

import socket
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import pytest
from pymavlink.dialects.v20 import common as mavlink

from hil.sim import SimConfig, SimError, Simulator, run_simulator_process
from hil.sim.pacing import GUARD_S, LATE_S, MIN_LEAD_S, UPDATE_EVERY, WINDOW, SendLead, SendTiming

QUIET = dict(turbulence="off", sensor_noise=False, actuator_lags=False)
#: Float rounding between the simulator's instant and the one rebuilt here from time_boot_ms.
EPS_S = 1e-6
BRIDGE_SYSID, BRIDGE_COMPID = 255, 191


# -- SendLead -------------------------------------------------------------------------------


def _feed(lead: SendLead, values: list[float]) -> None:
    for value in values:
        lead.observe(value)


def test_lead_starts_at_the_maximum_and_holds_until_an_update():
    lead = SendLead(0.001)
    assert lead.lead_s == 0.001
    _feed(lead, [300e-6] * (UPDATE_EVERY - 1))
    assert lead.lead_s == 0.001
    lead.observe(300e-6)
    assert lead.lead_s == pytest.approx(300e-6 + GUARD_S)


def test_lead_follows_the_995th_percentile_not_the_maximum():
    typical, outlier = 300e-6, 800e-6
    rare = WINDOW - int(0.995 * WINDOW) - 1  # this many outliers stay above the 99.5th percentile
    lead = SendLead(0.002)
    _feed(lead, [typical] * (WINDOW - rare) + [outlier] * rare)
    assert lead.lead_s == pytest.approx(typical + GUARD_S)
    _feed(lead, [outlier] * UPDATE_EVERY)  # now more than 0.5 % of the window
    assert lead.lead_s == pytest.approx(outlier + GUARD_S)


def test_lead_forgets_what_left_the_window():
    lead = SendLead(0.002)
    _feed(lead, [900e-6] * WINDOW)
    assert lead.lead_s == pytest.approx(900e-6 + GUARD_S)
    _feed(lead, [250e-6] * WINDOW)
    assert lead.lead_s == pytest.approx(250e-6 + GUARD_S)


@pytest.mark.parametrize(
    "maximum_s, needed_s, want_s",
    [
        (0.001, 1e-6, MIN_LEAD_S),  # a lead below one wake-up is not used
        (0.001, 5e-3, 0.001),  # never beyond the configured maximum
        (100e-6, 1e-6, 100e-6),  # a maximum below MIN_LEAD_S is still the most it wakes early
    ],
)
def test_lead_is_clamped(maximum_s, needed_s, want_s):
    lead = SendLead(maximum_s)
    _feed(lead, [needed_s] * UPDATE_EVERY)
    assert lead.lead_s == pytest.approx(want_s)


# -- SendTiming -----------------------------------------------------------------------------


def test_empty_report():
    report = SendTiming().report(None)
    assert report == {
        "frames": 0,
        "late_frames": 0,
        "lead_us": None,
        "lateness_p50_us": None,
        "lateness_p99_us": None,
        "lateness_max_us": None,
    }
    assert SendTiming().report(SendLead(0.0007))["lead_us"] == pytest.approx(700.0)


def test_late_is_strictly_beyond_the_threshold():
    timing = SendTiming()
    for lateness_s in (-20e-6, 0.0, LATE_S, LATE_S + 1e-6, 3e-3):
        timing.observe(lateness_s)
    report = timing.report(None)
    assert (report["frames"], report["late_frames"]) == (5, 2)
    assert report["lateness_max_us"] == pytest.approx(3000.0)


def _is_quantile(values: list[float], candidate: float, q: float) -> bool:
    """``candidate`` is an observed value with at least ``q`` of them at or below it and at most ``q`` below."""
    n = len(values)
    at_or_below = sum(v <= candidate for v in values) / n
    below = sum(v < candidate for v in values) / n
    return candidate in values and at_or_below >= q and below <= q


def test_quantiles_are_of_the_last_window_of_frames():
    timing = SendTiming()
    for _ in range(WINDOW):
        timing.observe(0.01)  # all late, then out of the window
    recent = [((k * 37) % 500) * 1e-6 for k in range(WINDOW)]  # 0..499 µs, shuffled
    for value in recent:
        timing.observe(value)
    report = timing.report(None)
    assert (report["frames"], report["late_frames"]) == (2 * WINDOW, WINDOW + sum(v > LATE_S for v in recent))
    recent_us = [round(v * 1e6, 1) for v in recent]
    assert _is_quantile(recent_us, report["lateness_p50_us"], 0.5)
    assert _is_quantile(recent_us, report["lateness_p99_us"], 0.99)
    assert report["lateness_max_us"] == max(recent_us)


# -- SimConfig.realtime_send_lead_s ---------------------------------------------------------


@pytest.mark.parametrize("value", [True, -1e-4, 0.0201, "0.001", None])
def test_send_lead_outside_its_range_is_refused(value):
    with pytest.raises(SimError, match=r"realtime_send_lead_s: got .*; allowed: seconds in 0\.\.0\.02 ") as caught:
        SimConfig(realtime_send_lead_s=value)
    assert (caught.value.key, caught.value.value, caught.value.allowed) == (
        "realtime_send_lead_s", value, "seconds in 0..0.02 (0 = off)")


@pytest.mark.parametrize("value", [0, 0.0, 0.0005, 0.02])
def test_send_lead_in_range_is_taken(value):
    assert SimConfig(realtime_send_lead_s=value).realtime_send_lead_s == value


# -- the simulator in its own process, over real UDP ----------------------------------------


@pytest.mark.parametrize("lead_s", [None, 0.0])
def test_stats_report_the_sends_and_the_lead(make_client, lead_s):
    config = SimConfig(**QUIET) if lead_s is None else SimConfig(realtime_send_lead_s=lead_s, **QUIET)
    with run_simulator_process(config) as sim:
        client = make_client(sim.connect_url)
        client.hello()
        assert client.recv("ATTITUDE", timeout_s=10.0) is not None
        received = client.collect(0.5)
        sends = sim.stats()["realtime_sends"]
    assert any(m.get_type() == "ATTITUDE" for m in received)
    assert sends["frames"] > 0
    assert 0 <= sends["late_frames"] <= sends["frames"]
    assert sends["lateness_p50_us"] <= sends["lateness_p99_us"] <= sends["lateness_max_us"]
    if lead_s is None:
        assert MIN_LEAD_S * 1e6 <= sends["lead_us"] <= SimConfig().realtime_send_lead_s * 1e6
    else:
        assert sends["lead_us"] is None


def _pwm(norm: float) -> int:
    """SERVO_OUTPUT_RAW's elevator PWM for a position ``norm`` (-1..1 over the aircraft file's range)."""
    return int(round(1500.0 + 500.0 * norm))


def _elevator_norm(signal, value: float) -> float:
    return 2.0 * (value - signal.min) / (signal.max - signal.min) - 1.0


def test_a_command_takes_effect_with_the_lead_on(make_client, paper_aircraft):
    elevator = paper_aircraft.input("elevator")
    norm = 0.3
    want_rad = elevator.min + (norm + 1.0) * 0.5 * (elevator.max - elevator.min)
    trim_pwm, want_pwm = _pwm(_elevator_norm(elevator, elevator.trim)), _pwm(norm)
    assert trim_pwm != want_pwm
    config = SimConfig(rates_hz={"SERVO_OUTPUT_RAW": 50.0}, **QUIET)
    assert config.realtime_send_lead_s > 0.0
    with run_simulator_process(config) as sim:
        client = make_client(sim.connect_url)
        client.hello()
        assert client.recv("SERVO_OUTPUT_RAW", timeout_s=10.0) is not None
        before = sim.stats()
        client.mav.hil_actuator_controls_send(0, [0.0, norm, 0.0, 0.7] + [0.0] * 12, 0, 0)
        servo = []
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline and not any(m.servo2_raw == want_pwm for m in servo):
            msg = client.recv("SERVO_OUTPUT_RAW", timeout_s=deadline - time.monotonic())
            if msg is not None:
                servo.append(msg)
        servo += [m for m in client.collect(0.2) if m.get_type() == "SERVO_OUTPUT_RAW"]
        after = sim.stats()
    assert before["elevator_command_rad"] == pytest.approx(elevator.trim)
    assert after["accepted_commands"] == 1
    assert after["elevator_command_rad"] == pytest.approx(want_rad)
    assert after["throttle_command_norm"] == pytest.approx(0.7)
    t_cmd_us = after["last_command_time_us"]
    old = [m.servo2_raw for m in servo if m.time_usec <= t_cmd_us]
    new = [m.servo2_raw for m in servo if m.time_usec > t_cmd_us]
    assert new and set(new) == {want_pwm}
    assert set(old) <= {trim_pwm}


# -- the simulator in this process, with recording doubles -----------------------------------


class _RecordingSocket:
    """The simulator's socket, noting the monotonic time of each ``sendto``; ``before_recv`` runs before each read."""

    def __init__(self, sock: socket.socket, before_recv: Callable[[], None] | None = None) -> None:
        self._sock = sock
        self._before_recv = before_recv
        self.sent: list[tuple[float, bytes]] = []

    def sendto(self, data: bytes, address: tuple[str, int]) -> int:
        self.sent.append((time.monotonic(), bytes(data)))
        return self._sock.sendto(data, address)

    def recvfrom(self, nbytes: int) -> tuple[bytes, tuple[str, int]]:
        if self._before_recv is not None:
            self._before_recv()
        return self._sock.recvfrom(nbytes)

    def __getattr__(self, name: str):
        return getattr(self._sock, name)


class _Clock:
    """``time.monotonic`` that remembers its last reading (the loop's start is the one before the first ``stop()``)."""

    def __init__(self) -> None:
        self.last = 0.0

    def __call__(self) -> float:
        self.last = time.monotonic()
        return self.last


@dataclass
class _Run:
    speedup: float
    loop_start: float = 0.0
    built: dict[int, float] = field(default_factory=dict)  # time_boot_ms -> monotonic time of the frame's build
    sent: list[tuple[float, bytes]] = field(default_factory=list)
    stats: dict = field(default_factory=dict)

    def instant(self, time_boot_ms: int) -> float:
        return self.loop_start + time_boot_ms / 1000.0 / self.speedup

    def sent_messages(self, kind: str) -> list[tuple[float, object]]:
        out = []
        for when, data in self.sent:
            for msg in mavlink.MAVLink(None).parse_buffer(data) or []:
                if msg.get_type() == kind:
                    out.append((when, msg))
        return out


def _fly_in_process(
    config: SimConfig, seconds: float, *, during_hold: Callable[[Simulator, _Run, socket.socket], None] | None = None
) -> _Run:
    """Run ``config`` here for ``seconds`` of wall time with one peer (a raw UDP socket that said hello)."""
    run = _Run(speedup=config.speedup)
    clock = _Clock()
    peer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        peer.bind(("127.0.0.1", 0))
        with Simulator(config, clock=clock) as sim:
            vehicle = sim.vehicle
            snapshot = vehicle.snapshot

            def recording_snapshot():
                run.built.setdefault(vehicle.time_us // 1000, time.monotonic())
                return snapshot()

            vehicle.snapshot = recording_snapshot

            def before_recv() -> None:
                ahead = run.loop_start and run.instant(vehicle.time_us // 1000) > time.monotonic()
                if during_hold is not None and ahead:
                    during_hold(sim, run, peer)

            proxy = _RecordingSocket(sim._port.sock, before_recv)
            sim._port.sock = proxy
            mav = mavlink.MAVLink(None, srcSystem=BRIDGE_SYSID, srcComponent=BRIDGE_COMPID)
            peer.sendto(mav.heartbeat_encode(18, 8, 0, 0, 0).pack(mav), ("127.0.0.1", sim.port))

            def stop() -> bool:
                if not run.loop_start:
                    run.loop_start = clock.last
                return time.monotonic() - run.loop_start >= seconds

            sim.run(stop)
            sim._port.sock = proxy._sock
            run.sent = proxy.sent
            run.stats = sim.stats()
    finally:
        peer.close()
    return run


@pytest.mark.parametrize("lead_s", [0.001, 0.0])
def test_no_frame_leaves_before_its_instant(lead_s):
    config = SimConfig(speedup=2.0, realtime_send_lead_s=lead_s, **QUIET)
    run = _fly_in_process(config, 1.2)
    attitude = run.sent_messages("ATTITUDE")
    assert len(attitude) >= 40, (len(attitude), run.stats["realtime_slips"])
    for sent_at, msg in attitude:
        assert sent_at >= run.instant(msg.time_boot_ms) - EPS_S, (msg.time_boot_ms, sent_at - run.loop_start)
    build_lead = [run.instant(msg.time_boot_ms) - run.built[msg.time_boot_ms] for _, msg in attitude]
    if lead_s > 0.0:
        # the lead's purpose: the physics is stepped and the frame built before its instant (a wake-up
        # stall on a shared machine may still make one late)
        early = sum(lead > 0.0 for lead in build_lead)
        assert early >= len(attitude) / 2, (early, len(attitude))
        assert max(build_lead) <= lead_s + EPS_S  # never more than the configured lead ahead
        assert run.stats["realtime_sends"]["lead_us"] is not None
    else:
        # without the lead the physics never runs ahead of the wall clock
        assert max(build_lead) <= EPS_S, max(build_lead)
        assert run.stats["realtime_sends"]["lead_us"] is None


def test_a_command_read_while_a_frame_waits_applies_from_that_frames_step():
    config = SimConfig(rates_hz={"SERVO_OUTPUT_RAW": 50.0}, **QUIET)
    mav = mavlink.MAVLink(None, srcSystem=BRIDGE_SYSID, srcComponent=BRIDGE_COMPID)
    command = mav.hil_actuator_controls_encode(0, [0.0, 0.3, 0.0, 0.7] + [0.0] * 12, 0, 0).pack(mav)
    injected: list[int] = []

    def send_command_once(sim: Simulator, run: _Run, peer: socket.socket) -> None:
        # wait until the loop has run a while, then once, while a built frame waits for its instant
        if injected or time.monotonic() - run.loop_start < 0.3:
            return
        injected.append(sim.vehicle.time_us)
        peer.sendto(command, ("127.0.0.1", sim.port))

    run = _fly_in_process(config, 0.8, during_hold=send_command_once)
    assert injected, "no frame ever waited for its instant (the lead never got the frame ready early)"
    t_cmd_us = injected[0]
    assert run.stats["accepted_commands"] == 1
    assert run.stats["last_command_time_us"] == t_cmd_us  # the held frame's step, not the step before
    servo = {msg.time_usec: msg.servo2_raw for _, msg in run.sent_messages("SERVO_OUTPUT_RAW")}
    assert t_cmd_us in servo  # the frame that was waiting
    old = {t: pwm for t, pwm in servo.items() if t <= t_cmd_us}
    new = {t: pwm for t, pwm in servo.items() if t > t_cmd_us}
    assert new and set(new.values()) == {_pwm(0.3)}
    assert len(set(old.values())) == 1 and servo[t_cmd_us] not in new.values()  # not retroactive


def test_frames_sent_while_catching_up_after_a_stall_are_counted_late():
    # One 100 ms stall of the loop (in its housekeeping): the telemetry instants it passed go out at once when
    # it catches up, and the send figures must count them, late, with the stall in their maximum.
    peer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    peer.bind(("127.0.0.1", 0))
    try:
        with Simulator(SimConfig(turbulence="off", sensor_noise=False, actuator_lags=False)) as sim:
            real = sim._port.sock
            attitude: set[int] = set()
            parser = mavlink.MAVLink(None)

            class _Counting:  # a recording double around the real socket
                def sendto(self, data, address):
                    for msg in parser.parse_buffer(data) or []:
                        if msg.get_type() == "ATTITUDE":
                            attitude.add(msg.time_boot_ms)
                    return real.sendto(data, address)

                def __getattr__(self, name):
                    return getattr(real, name)

            sim._port.sock = _Counting()
            mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=191)
            peer.sendto(mav.heartbeat_encode(18, 8, 0, 0, 0).pack(mav), ("127.0.0.1", sim.port))
            start = time.monotonic()
            stalled: list[bool] = []

            def housekeeping() -> None:
                if not stalled and time.monotonic() - start > 0.5:
                    stalled.append(True)
                    time.sleep(0.1)

            sim.run(lambda: time.monotonic() - start > 1.0, housekeeping=housekeeping)
            sim._port.sock = real
            sends = sim.stats()["realtime_sends"]
    finally:
        peer.close()
    assert stalled
    assert sends["frames"] >= len(attitude) > 0  # every ATTITUDE instant sent is a counted frame
    assert sends["late_frames"] >= 3  # ATTITUDE alone is at 50 Hz by default: the stall passed several instants
    assert sends["lateness_max_us"] >= 50_000

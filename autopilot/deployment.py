"""What a deployment checks before it flies, without commanding the vehicle.

:func:`check_files` validates a :class:`~autopilot.config.FlyConfig` and
everything it names: the controller file (its content hash, and the hash
pinned by ``controller_sha256`` when set), the scenario, the signing key,
the link's exposure, that the bridge accepts the combination, which
real-time settings the loop thread would get (:func:`realtime_check`) and
the kernel's preemption model.
:func:`measure_link` listens on an open link and measures what the vehicle
sends: its heartbeat and the rates of the telemetry the loop needs.

The only thing :func:`measure_link` sends is the bridge's own HEARTBEAT
(``MAV_TYPE_ONBOARD_CONTROLLER``, once a second): a vehicle that answers
whoever speaks first (the built-in simulator, a MAVLink router) has to learn
the address. It sends no command, no RC override, no actuator message and
no SET_MESSAGE_INTERVAL or stream request: the rates are measured as the
vehicle sends them. (At the start of a flight the bridge itself asks for
its measurements at the loop rate, which is why a rate below the loop rate
is a warning, and only a rate at which the bridge would fail safe fails.)
"""

from __future__ import annotations

import itertools
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from autopilot.bridge import Bridge
from autopilot.config import FlyConfig
from autopilot.errors import AutopilotError, ConfigError
from autopilot.exposure import link_exposure
from autopilot.link import check_url
from autopilot.realtime_os import LEVEL_WARNING, preemption_note, probe_realtime, realtime_request
from autopilot.scenario import default_scenario_path, read_scenario_file
from autopilot.signing import signing_config
from design.controller_file import read_controller_file
from design.errors import DesignError

OK, WARN, FAIL = "ok", "warn", "FAIL"


@dataclass(frozen=True)
class Check:
    """One line of a deployment check: ``status`` is :data:`OK`, :data:`WARN` or :data:`FAIL`."""

    status: str
    name: str
    detail: str


def verify_controller_pin(sha256: str, pinned: str | None, *, source: str) -> None:
    """Refuse a controller whose content hash is not the pinned one (``pinned=None``: no pin)."""
    if pinned is not None and sha256 != pinned.lower():
        raise ConfigError(
            f"controller {source}: sha256 {sha256}, but the config pins controller_sha256 = {pinned}; "
            "allowed: the reviewed controller file only (re-pin after reviewing a new design)"
        )


def needed_messages(config: FlyConfig) -> dict[str, float]:
    """Telemetry the loop flies on, with the rate it asks for (the loop rate), Hz."""
    if config.link.measurement == "hil_state":
        return {"HIL_STATE_QUATERNION": config.timing.rate_hz}
    return {"VFR_HUD": config.timing.rate_hz, "ATTITUDE": config.timing.rate_hz}


def _controller_check(config: FlyConfig) -> tuple[Any, Check]:
    """The controller file read and its pin checked: ``(controller file or None, the check)``."""
    if config.controller is None:
        return None, Check(FAIL, "controller", "none set: a deployment flies a reviewed controller file (controller = ...)")
    try:
        controller = read_controller_file(config.controller)
        verify_controller_pin(controller.sha256, config.controller_sha256, source=config.controller)
    except (DesignError, ConfigError) as exc:
        return None, Check(FAIL, "controller", str(exc))
    pin = "pinned" if config.controller_sha256 else "not pinned (set controller_sha256)"
    return controller, Check(
        OK if config.controller_sha256 else WARN,
        "controller",
        f"{config.controller}: sha256 {controller.sha256} matches its content, {pin}; "
        f"{controller.aircraft_name}, {controller.rate_hz:g} Hz",
    )


def check_files(config: FlyConfig, *, passphrase: str | None = None) -> tuple[list[Check], Any]:
    """Validate the config and the files it names; ``(checks, signing config or None)``.

    Nothing here opens a link. A check that cannot pass is :data:`FAIL`.
    """
    controller, check = _controller_check(config)
    checks: list[Check] = [check]
    scenario = None
    scenario_path = config.scenario or str(default_scenario_path())
    try:
        scenario = read_scenario_file(scenario_path)
        checks.append(Check(OK, "scenario", f"{scenario_path}: {scenario.name!r}, {scenario.duration_s:g} s"))
    except AutopilotError as exc:
        checks.append(Check(FAIL, "scenario", str(exc)))
    if controller is not None and scenario is not None:
        try:
            Bridge(controller, scenario, config)
            loop = f"{config.output.kind} output at {config.timing.rate_hz:g} Hz, measurement {config.link.measurement}"
            checks.append(Check(OK, "loop", loop))
        except AutopilotError as exc:
            checks.append(Check(FAIL, "loop", str(exc)))
    signing = None
    try:
        signing, warning = signing_config(
            key_file=config.link.signing_key, passphrase=passphrase, link_id=config.link.signing_link_id
        )
        if signing is None:
            checks.append(Check(WARN, "signing", "off: anyone who can reach the link can command through it"))
        else:
            where = config.link.signing_key or "passphrase"
            checks.append(Check(WARN if warning else OK, "signing", warning or f"key from {where}, link id {config.link.signing_link_id}"))
    except ConfigError as exc:
        checks.append(Check(FAIL, "signing", str(exc)))
    if config.link.connect is None:
        checks.append(Check(WARN, "link", "no connect set: `autopilot fly` would start the built-in simulator"))
    else:
        try:
            check_url(config.link.connect)
            exposure = link_exposure(config.link.connect, allow_remote=config.link.allow_remote)
            checks.append(Check(WARN if exposure else OK, "link", exposure or f"{config.link.connect} (loopback or serial)"))
        except AutopilotError as exc:
            checks.append(Check(FAIL, "link", str(exc)))
    checks.append(realtime_check(config))
    if not config.timing.lockstep:
        level, text = preemption_note()
        checks.append(Check(WARN if level >= LEVEL_WARNING else OK, "kernel preemption", text))
    return checks, signing


def realtime_check(config: FlyConfig) -> Check:
    """The real-time settings the loop thread would get, found by taking and releasing them here.

    :data:`FAIL` when ``sched_policy = "fifo"`` (or ``sched_fifo``) cannot be
    had or ``cpu_affinity`` names a CPU this process may not use;
    :data:`WARN` when ``auto`` would fly without SCHED_FIFO. This process's
    limits are what is probed: a service started by systemd has the unit's
    (``LimitRTPRIO``, ``LimitMEMLOCK``), so check as the service runs.
    """
    if config.timing.lockstep:
        return Check(OK, "realtime", "lockstep: the simulator is the clock, no real-time settings taken")
    try:
        state = probe_realtime(realtime_request(config))
    except AutopilotError as exc:
        return Check(FAIL, "realtime", f"{exc} (as this process runs)")
    warned = any(level >= LEVEL_WARNING for level, _ in state.notes)
    detail = "; ".join(text for _, text in state.messages())
    return Check(WARN if warned else OK, "realtime", f"{detail} (as this process runs)")


@dataclass
class LinkMeasurement:
    """What :func:`measure_link` saw from the vehicle system/component (times on the monotonic clock, s).

    ``counts`` are the vehicle's messages by type from its first message
    (``first_s``) to the end of listening (``end_s``); ``heartbeat_s`` the
    arrival of each of its heartbeats.
    """

    start_s: float
    end_s: float
    first_s: float | None
    heartbeat_s: list[float]
    counts: Counter[str]
    other_systems: set[int]
    sent: Counter[str]
    statustext: list[str]

    @property
    def listened_s(self) -> float:
        return self.end_s - self.start_s

    def rate_hz(self, name: str) -> float:
        """Messages per second of ``name`` since the vehicle's first message."""
        window = 0.0 if self.first_s is None else self.end_s - self.first_s
        return self.counts[name] / window if window > 0 else 0.0

    def longest_heartbeat_gap_s(self) -> float:
        """The longest time without a heartbeat, the last one to the end included (inf: none)."""
        if not self.heartbeat_s:
            return float("inf")
        times = self.heartbeat_s + [self.end_s]
        return max(b - a for a, b in itertools.pairwise(times))


def measure_link(
    link: Any,
    config: FlyConfig,
    *,
    listen_s: float,
    clock: Callable[[], float] = time.monotonic,
) -> LinkMeasurement:
    """Listen for ``listen_s`` seconds, counting the vehicle's messages; send only a HEARTBEAT each second."""
    encoder = mavlink.MAVLink(None, srcSystem=config.link.source_system, srcComponent=config.link.source_component)
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    counts: Counter[str] = Counter()
    sent: Counter[str] = Counter()
    others: set[int] = set()
    texts: list[str] = []
    heartbeats: list[float] = []
    start = clock()
    first: float | None = None
    next_hello = start
    end = start + listen_s
    while (now := clock()) < end:
        if now >= next_hello:
            link.send(
                bytes(
                    encoder.heartbeat_encode(
                        mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, mavlink.MAV_STATE_ACTIVE
                    ).pack(encoder)
                )
            )
            sent["HEARTBEAT"] += 1
            next_hello = now + 1.0
        if not link.wait_readable(min(0.05, max(0.0, end - now))):
            continue
        while data := link.read():
            arrival = clock()
            for msg in parser.parse_buffer(data) or ():
                if msg.get_msgId() < 0:
                    continue
                if msg.get_srcSystem() != config.link.target_system or msg.get_srcComponent() != config.link.target_component:
                    others.add(msg.get_srcSystem())
                    continue
                if first is None:
                    first = arrival
                kind = msg.get_type()
                if kind == "HEARTBEAT":
                    heartbeats.append(arrival)
                elif kind == "STATUSTEXT":
                    texts.append(str(msg.text))
                counts[kind] += 1
    return LinkMeasurement(start, clock(), first, heartbeats, counts, others, sent, texts)


def link_checks(measurement: LinkMeasurement, config: FlyConfig, *, signed: bool = False) -> list[Check]:
    """Judge a measurement: heartbeats never further apart than the bridge's timeout, each needed
    message at a rate the loop can fly on."""
    checks = []
    who = f"system {config.link.target_system} component {config.link.target_component}"
    if not measurement.heartbeat_s:
        others = f"; heard systems {sorted(measurement.other_systems)}" if measurement.other_systems else ""
        hint = "; with signing on, a vehicle holding another key neither answers nor is accepted" if signed else ""
        checks.append(Check(FAIL, "heartbeat", f"none from {who} in {measurement.listened_s:.1f} s{others}{hint}"))
        return checks
    gap = measurement.longest_heartbeat_gap_s()
    status = OK if gap <= config.link.heartbeat_timeout_s else FAIL
    checks.append(
        Check(
            status,
            "heartbeat",
            f"{who}: {len(measurement.heartbeat_s)} in {measurement.listened_s:.1f} s, longest gap {gap:.2f} s "
            f"(heartbeat_timeout_s {config.link.heartbeat_timeout_s:g})",
        )
    )
    if config.timing.lockstep:
        checks.append(Check(WARN, "telemetry", "lockstep: the simulator sends a frame only after each command; rates not measured"))
        return checks
    floor_hz = config.timing.rate_hz / config.link.telemetry_timeout_ticks
    for name, wanted_hz in needed_messages(config).items():
        rate = measurement.rate_hz(name)
        if rate < floor_hz:
            status, note = FAIL, f"below {floor_hz:g} Hz the loop fails safe (telemetry_timeout_ticks)"
        elif rate < 0.9 * wanted_hz:
            status, note = WARN, f"below the loop rate {wanted_hz:g} Hz (the bridge asks for it at start)"
        else:
            status, note = OK, f"loop rate {wanted_hz:g} Hz"
        checks.append(Check(status, f"telemetry {name}", f"{rate:.1f} Hz; {note}"))
    return checks


"""The loop's configuration: one frozen, validated ``FlyConfig``.

Every ``autopilot fly`` option lives here, so a TOML ``--config`` file, the
command line and a run log's ``config.toml`` attachment all describe the same
object. Values are checked when the dataclass is built (``__post_init__``);
a bad value raises :class:`~autopilot.errors.ConfigError` naming the key, the
value seen and what is allowed, before anything is sent to a vehicle.

Precedence (the CLI applies it): built-in defaults < ``--config`` file <
command-line flags. Files are read by the CLI; this module only parses text.

TOML layout (every key optional; the tables are the nested dataclasses)::

    connect = "udpin:127.0.0.1:14550"   # none: the built-in simulator
    controller = "controller.json"      # without it, designed on the fly from aircraft
    aircraft = "plane.toml"             # default: the paper's; also what the built-in simulator flies
    scenario = "scenario.toml"
    rate_hz = 50.0
    output = "hil"                      # or "rc-override"
    lockstep = false
    duration_s = 60.0
    log = "runs/flight.mcap"            # or log = "none"
    [rc.elevator]                       # RC_CHANNELS_OVERRIDE mapping, rc-override only
    channel = 2
    reversed = false
    [wing_leveller]                     # auxiliary, not part of the paper's design
    enabled = false

Deployment keys (README, "Security" and "Deploying on a companion computer")::

    controller_sha256 = "..."           # pin of the reviewed controller file
    signing_key = "/etc/hil-autopilot/signing.key"   # a path, never the key
    signing_link_id = 1
    allow_remote = false                # a listening connect beyond loopback
    gcs_system = 255                    # who besides the vehicle may send commands
    reconnect_max_s = 2.0               # longest wait between reopen attempts

Real-time keys (README, "The loop"; :mod:`autopilot.scheduler`)::

    sched_policy = "auto"               # SCHED_FIFO when permitted; "fifo" requires it, "other" never
    sched_priority = 50
    lock_memory = true                  # mlockall when permitted
    cpu_affinity = [3]                  # the CPUs the loop thread runs on (default: any)
    spin_adaptive = true                # learn the spin margin (spin_us until then)
    spin_max_us = 300.0                 # the learned margin's cap (and at most a fifth of the period)
    cpu_dma_latency_us = 0              # hold the machine's CPU idle wake-up latency (root; default: leave it)
    align_to_telemetry = true           # once, put the deadlines just after the telemetry's arrival phase
    tick_on_telemetry = true            # aligned: a tick runs as soon as its fresh telemetry is in
    warm_tick_path = true               # ticking on telemetry: rehearse the tick's code before each spin
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field, fields, replace
from typing import Any

from autopilot.errors import ConfigError
from autopilot.scheduler import CPU_DMA_LATENCY_MAX_US, SCHED_POLICIES

OUTPUTS = ("hil", "rc-override")
MEASUREMENTS = ("vfr_hud_attitude", "hil_state")
ANTI_WINDUP_METHODS = ("conditioning", "none")
SIM_TURBULENCE_LEVELS = ("off", "light", "moderate", "severe")
RATE_MIN_HZ, RATE_MAX_HZ = 10.0, 400.0
#: The highest RC channel RC_CHANNELS_OVERRIDE carries (MAVLink 2).
RC_CHANNEL_MAX = 18


def _fail(key: str, value: Any, allowed: str) -> ConfigError:
    return ConfigError(f"config {key}: got {value!r}, allowed: {allowed}")


def _check_number(key: str, value: Any, lo: float | None = None, hi: float | None = None, *, open_lo: bool = False) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise _fail(key, value, "a finite number")
    if lo is not None and (value < lo or (open_lo and value == lo)):
        raise _fail(key, value, f"{'>' if open_lo else '>='} {lo}" + (f" and <= {hi}" if hi is not None else ""))
    if hi is not None and value > hi:
        raise _fail(key, value, f"<= {hi}" + (f" and >= {lo}" if lo is not None else ""))


def _check_int(key: str, value: Any, lo: int, hi: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
        raise _fail(key, value, f"an integer from {lo} to {hi}")


def _check_bool(key: str, value: Any) -> None:
    if not isinstance(value, bool):
        raise _fail(key, value, "true or false")


def _check_choice(key: str, value: Any, choices: tuple[str, ...]) -> None:
    if value not in choices:
        raise _fail(key, value, " or ".join(repr(c) for c in choices))


def _check_optional_str(key: str, value: Any) -> None:
    if value is not None and (not isinstance(value, str) or not value):
        raise _fail(key, value, "a non-empty string")


@dataclass(frozen=True)
class RcChannel:
    """How one surface maps onto an RC channel for ``RC_CHANNELS_OVERRIDE``.

    The surface's normalised position ``norm`` in ``-1..1`` (see
    :func:`autopilot.outputs.normalised`) maps piecewise linearly:
    ``-1 -> pwm_min``, ``0 -> pwm_trim``, ``+1 -> pwm_max``; ``reversed``
    flips the sign of ``norm`` first. In ArduPlane's SITL plane a higher
    elevator PWM is nose up (trailing edge up), the opposite of this
    project's elevator sign, so it needs ``reversed = true``.
    """

    channel: int
    pwm_min: int = 1000
    pwm_trim: int = 1500
    pwm_max: int = 2000
    reversed: bool = False

    def validate(self, key: str) -> None:
        _check_int(f"{key}.channel", self.channel, 1, RC_CHANNEL_MAX)
        for name in ("pwm_min", "pwm_trim", "pwm_max"):
            _check_int(f"{key}.{name}", getattr(self, name), 800, 2200)
        if not self.pwm_min < self.pwm_trim < self.pwm_max:
            raise _fail(
                f"{key}.pwm_trim",
                (self.pwm_min, self.pwm_trim, self.pwm_max),
                "pwm_min < pwm_trim < pwm_max",
            )
        _check_bool(f"{key}.reversed", self.reversed)


@dataclass(frozen=True)
class RcMapping:
    """Channel mapping of the ``rc-override`` output (ArduPlane defaults)."""

    elevator: RcChannel = field(default_factory=lambda: RcChannel(channel=2))
    throttle: RcChannel = field(default_factory=lambda: RcChannel(channel=3, pwm_min=1000, pwm_trim=1500, pwm_max=2000))
    aileron: RcChannel = field(default_factory=lambda: RcChannel(channel=1))

    def validate(self, key: str) -> None:
        for name in ("elevator", "throttle", "aileron"):
            getattr(self, name).validate(f"{key}.{name}")


@dataclass(frozen=True)
class WingLeveller:
    """Auxiliary roll hold on the aileron channel, **not part of the paper's design**.

    ArduPlane in MANUAL mode holds nothing, so a longitudinal controller alone
    lets the wings drift. When enabled (``rc-override`` only), the aileron
    command is ``norm = -(kp_per_rad * roll_rad + kd_per_rad_s * rollspeed_rad_s)``
    limited to ``±limit_norm`` (roll positive right wing down; positive
    ``norm`` rolls right), sent on ``rc.aileron``.
    """

    enabled: bool = False
    kp_per_rad: float = 1.5
    kd_per_rad_s: float = 0.2
    limit_norm: float = 0.5

    def validate(self, key: str) -> None:
        _check_bool(f"{key}.enabled", self.enabled)
        _check_number(f"{key}.kp_per_rad", self.kp_per_rad, 0.0, 100.0)
        _check_number(f"{key}.kd_per_rad_s", self.kd_per_rad_s, 0.0, 100.0)
        _check_number(f"{key}.limit_norm", self.limit_norm, 0.0, 1.0, open_lo=True)


@dataclass(frozen=True)
class FlyConfig:
    """Everything ``autopilot fly`` can be told, validated at construction.

    Link and identity: ``connect`` is a pymavlink connection string
    (``udpin:HOST:PORT``, ``udpout:HOST:PORT``, ``tcp:HOST:PORT``,
    ``/dev/ttyUSB0:57600``); ``None`` starts the built-in simulator. The
    bridge speaks as ``source_system``/``source_component`` (255 and
    MAV_COMP_ID_ONBOARD_COMPUTER = 191 by default; ArduPilot accepts overrides
    only from its ``SYSID_MYGCS``) and listens only to ``target_system``.

    Loop: ``rate_hz`` (10..400) on absolute deadlines, or one tick per
    simulator frame when ``lockstep``. Failsafe when the freshest airspeed or
    pitch is older than ``telemetry_timeout_ticks`` periods, the vehicle
    heartbeat is older than ``heartbeat_timeout_s``, or the freshest
    measurement was rejected. ``anti_windup`` and ``anti_windup_gain``: see
    :class:`autopilot.law.ControlLaw`.

    Security and deployment (:mod:`autopilot.connection`,
    :mod:`autopilot.signing`): ``controller_sha256`` pins the reviewed
    controller file (a file with another hash is refused before flight, even
    if its own hash is consistent); ``signing_key`` is the path of a MAVLink 2
    signing key file (never the key itself: this config is attached to the
    run log), ``signing_link_id`` this end's link id; ``allow_remote``
    permits a listening socket beyond loopback; commands (COMMAND_LONG/INT)
    are taken only from the vehicle or ``gcs_system``; a failed link is
    reopened with backoff up to ``reconnect_max_s``.

    Real time (:func:`autopilot.scheduler.enter_realtime`, for the loop
    thread of a real-time flight only): ``sched_policy`` ``auto`` takes
    SCHED_FIFO at ``sched_priority`` when permitted and warns (an event)
    when not, ``fifo`` refuses to fly without it, ``other`` never takes it;
    ``sched_fifo = true`` (``--sched-fifo``) takes it for the whole process
    before the flight and implies ``fifo``. ``lock_memory``: ``mlockall``
    when permitted. ``cpu_affinity``: the loop thread's CPUs.
    ``cpu_dma_latency_us``: while flying, no CPU idles in a state slower to
    wake than this (machine-wide, costs power; off by default). The spin
    margin starts at ``spin_us`` and, with ``spin_adaptive``, follows the
    measured sleep overshoot (:class:`autopilot.scheduler.SpinMargin`), at
    most ``spin_max_us`` and a fifth of the period. ``align_to_telemetry``:
    once, after 1.5 s, delay the deadline grid to just after the telemetry's
    arrival phase (:class:`autopilot.scheduler.PhaseAligner`), so a sample
    waits ~0.1 ms plus its scatter for its tick instead of up to a period.
    ``tick_on_telemetry``: once aligned, the spin before each deadline
    covers the telemetry's arrival window and reads the link; the tick runs
    as soon as fresh airspeed and pitch are both in, at most that window
    before its deadline, else at the deadline. ``warm_tick_path``: while
    ticking on telemetry, before the quiet stretch of each wait, a rehearsal
    bridge that flies nothing runs the tick's code on the last datagrams
    (:meth:`autopilot.bridge.Bridge.rehearse`; nothing it makes is sent or
    logged), so that the processor's caches hold that code when the
    measurement arrives.
    """

    connect: str | None = None
    controller: str | None = None
    aircraft: str | None = None
    scenario: str | None = None
    log: str | None = None
    rate_hz: float = 50.0
    output: str = "hil"
    lockstep: bool = False
    duration_s: float | None = None
    source_system: int = 255
    source_component: int = 191
    target_system: int = 1
    target_component: int = 1
    heartbeat_wait_s: float = 10.0
    heartbeat_interval_s: float = 1.0
    heartbeat_timeout_s: float = 3.0
    telemetry_timeout_ticks: int = 4
    lockstep_timeout_s: float = 2.0
    measurement: str = "vfr_hud_attitude"
    anti_windup: str = "conditioning"
    anti_windup_gain: float = 1.0
    sim_disturbances: bool = False
    sim_turbulence: str = "off"
    sim_noise: bool = False
    sim_seed: int = 0
    rerun: str | None = None
    spin_us: float = 200.0
    sched_fifo: bool = False
    sched_priority: int = 50
    sched_policy: str = "auto"
    lock_memory: bool = True
    cpu_affinity: tuple[int, ...] | None = None
    spin_adaptive: bool = True
    spin_max_us: float = 300.0
    cpu_dma_latency_us: int | None = None
    align_to_telemetry: bool = True
    tick_on_telemetry: bool = True
    warm_tick_path: bool = True
    controller_sha256: str | None = None
    signing_key: str | None = None
    signing_link_id: int = 0
    allow_remote: bool = False
    gcs_system: int = 255
    reconnect_max_s: float = 2.0
    rc: RcMapping = field(default_factory=RcMapping)
    wing_leveller: WingLeveller = field(default_factory=WingLeveller)

    def __post_init__(self) -> None:
        for key in ("connect", "controller", "aircraft", "scenario", "log", "signing_key"):
            _check_optional_str(key, getattr(self, key))
        _check_number("rate_hz", self.rate_hz, RATE_MIN_HZ, RATE_MAX_HZ)
        _check_choice("output", self.output, OUTPUTS)
        _check_bool("lockstep", self.lockstep)
        if self.duration_s is not None:
            _check_number("duration_s", self.duration_s, 0.0, open_lo=True)
        for key in ("source_system", "target_system"):
            _check_int(key, getattr(self, key), 1, 255)
        for key in ("source_component", "target_component"):
            _check_int(key, getattr(self, key), 0, 255)
        if self.source_system == self.target_system and self.source_component == self.target_component:
            raise _fail("source_component", self.source_component, "a (system, component) different from the vehicle's")
        _check_number("heartbeat_wait_s", self.heartbeat_wait_s, 0.0, 600.0, open_lo=True)
        _check_number("heartbeat_interval_s", self.heartbeat_interval_s, 0.1, 10.0)
        _check_number("heartbeat_timeout_s", self.heartbeat_timeout_s, 0.1, 60.0)
        _check_int("telemetry_timeout_ticks", self.telemetry_timeout_ticks, 1, 1000)
        _check_number("lockstep_timeout_s", self.lockstep_timeout_s, 0.0, 600.0, open_lo=True)
        _check_choice("measurement", self.measurement, MEASUREMENTS)
        _check_choice("anti_windup", self.anti_windup, ANTI_WINDUP_METHODS)
        _check_number("anti_windup_gain", self.anti_windup_gain, 0.0, 1.0)
        _check_bool("sim_disturbances", self.sim_disturbances)
        _check_choice("sim_turbulence", self.sim_turbulence, SIM_TURBULENCE_LEVELS)
        _check_bool("sim_noise", self.sim_noise)
        _check_int("sim_seed", self.sim_seed, 0, 2**32 - 1)
        _check_optional_str("rerun", self.rerun)
        _check_number("spin_us", self.spin_us, 0.0, 5000.0)
        _check_bool("sched_fifo", self.sched_fifo)
        _check_int("sched_priority", self.sched_priority, 1, 99)
        _check_choice("sched_policy", self.sched_policy, SCHED_POLICIES)
        if self.sched_fifo and self.sched_policy == "other":
            raise _fail("sched_policy", self.sched_policy, "'auto' or 'fifo' with sched_fifo = true")
        _check_bool("lock_memory", self.lock_memory)
        if self.cpu_affinity is not None:
            cpus = self.cpu_affinity
            if (
                not isinstance(cpus, (list, tuple))
                or not cpus
                or any(isinstance(c, bool) or not isinstance(c, int) or c < 0 for c in cpus)
                or len(set(cpus)) != len(cpus)
            ):
                raise _fail("cpu_affinity", cpus, "a non-empty list of distinct CPU numbers >= 0")
            object.__setattr__(self, "cpu_affinity", tuple(cpus))
        _check_bool("spin_adaptive", self.spin_adaptive)
        _check_bool("align_to_telemetry", self.align_to_telemetry)
        _check_bool("tick_on_telemetry", self.tick_on_telemetry)
        _check_bool("warm_tick_path", self.warm_tick_path)
        _check_number("spin_max_us", self.spin_max_us, 0.0, 5000.0, open_lo=True)
        if self.cpu_dma_latency_us is not None:
            _check_int("cpu_dma_latency_us", self.cpu_dma_latency_us, 0, CPU_DMA_LATENCY_MAX_US)
        if self.controller_sha256 is not None and not (
            isinstance(self.controller_sha256, str)
            and len(self.controller_sha256) == 64
            and all(c in "0123456789abcdefABCDEF" for c in self.controller_sha256)
        ):
            raise _fail("controller_sha256", self.controller_sha256, "64 hex digits (the controller file's sha256)")
        _check_int("signing_link_id", self.signing_link_id, 0, 255)
        _check_bool("allow_remote", self.allow_remote)
        _check_int("gcs_system", self.gcs_system, 1, 255)
        _check_number("reconnect_max_s", self.reconnect_max_s, 0.1, 60.0)
        if not isinstance(self.rc, RcMapping):
            raise _fail("rc", self.rc, "an [rc] table")
        self.rc.validate("rc")
        if not isinstance(self.wing_leveller, WingLeveller):
            raise _fail("wing_leveller", self.wing_leveller, "a [wing_leveller] table")
        self.wing_leveller.validate("wing_leveller")
        if self.wing_leveller.enabled and self.output != "rc-override":
            raise _fail("wing_leveller.enabled", True, "only with output = 'rc-override'")
        if self.output == "rc-override":
            used = {"rc.elevator": self.rc.elevator.channel, "rc.throttle": self.rc.throttle.channel}
            if self.wing_leveller.enabled:
                used["rc.aileron"] = self.rc.aileron.channel
            if len(set(used.values())) != len(used):
                raise _fail("rc", used, "a different channel for each surface")

    @property
    def period_ns(self) -> int:
        """The tick period in integer nanoseconds (deadlines are integer multiples)."""
        return round(1e9 / self.rate_hz)

    def with_overrides(self, **overrides: Any) -> FlyConfig:
        """A copy with the given (non-``None``) values replaced, validated again."""
        given = {k: v for k, v in overrides.items() if v is not None}
        unknown = set(given) - {f.name for f in fields(self)}
        if unknown:
            raise ConfigError(f"config: unknown option(s) {sorted(unknown)}")
        return replace(self, **given)

    def to_toml(self) -> str:
        """The config as TOML text that :func:`parse_config_toml` reads back equal."""
        top: list[str] = []
        tables: list[str] = []
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name == "rc":
                for surface in ("elevator", "throttle", "aileron"):
                    tables.append(f"\n[rc.{surface}]")
                    tables += _toml_lines(getattr(value, surface))
            elif f.name == "wing_leveller":
                tables.append("\n[wing_leveller]")
                tables += _toml_lines(value)
            elif value is not None:
                top.append(f"{f.name} = {_toml_value(value)}")
        return "\n".join(top + tables) + "\n"


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, tuple):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, str):
        escaped = value.replace("\\", "\\\\").replace('"', '\\"')
        return f'"{escaped}"'
    raise TypeError(f"cannot write {value!r} as TOML")


def _toml_lines(obj: Any) -> list[str]:
    return [f"{f.name} = {_toml_value(getattr(obj, f.name))}" for f in fields(obj)]


def _sub(cls: type, data: Any, key: str, base: Any) -> Any:
    if not isinstance(data, Mapping):
        raise _fail(key, data, "a table")
    known = {f.name for f in fields(cls)}
    unknown = set(data) - known
    if unknown:
        raise ConfigError(f"config {key}: unknown key(s) {sorted(unknown)}; known: {sorted(known)}")
    return replace(base, **dict(data))


def config_from_mapping(data: Mapping[str, Any], *, base: FlyConfig | None = None, source: str = "config") -> FlyConfig:
    """Build a ``FlyConfig`` from a parsed TOML mapping, on top of ``base``.

    ``log = "none"`` in a file disables the run log. Unknown keys are refused.
    """
    base = FlyConfig() if base is None else base
    values: dict[str, Any] = {}
    known = {f.name for f in fields(FlyConfig)}
    unknown = set(data) - known
    if unknown:
        raise ConfigError(f"{source}: unknown key(s) {sorted(unknown)}; known: {sorted(known)}")
    for key, value in data.items():
        if key == "rc":
            if not isinstance(value, Mapping):
                raise _fail("rc", value, "a table with elevator, throttle, aileron subtables")
            extra = set(value) - {"elevator", "throttle", "aileron"}
            if extra:
                raise ConfigError(f"{source}: rc: unknown surface(s) {sorted(extra)}; known: aileron, elevator, throttle")
            values["rc"] = replace(
                base.rc,
                **{s: _sub(RcChannel, v, f"rc.{s}", getattr(base.rc, s)) for s, v in value.items()},
            )
        elif key == "wing_leveller":
            values["wing_leveller"] = _sub(WingLeveller, value, "wing_leveller", base.wing_leveller)
        else:
            values[key] = value
    try:
        return replace(base, **values)
    except TypeError as exc:
        raise ConfigError(f"{source}: {exc}") from exc


def parse_config_toml(text: str, *, base: FlyConfig | None = None, source: str = "<config>") -> FlyConfig:
    """Parse the TOML text of a ``--config`` file (or a run log's ``config.toml``)."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{source}: not valid TOML: {exc}") from exc
    return config_from_mapping(data, base=base, source=source)

"""The groups of :class:`FlyConfig`, each a frozen dataclass validated at construction, and the choice enums."""

from __future__ import annotations

from dataclasses import dataclass, field, fields, is_dataclass, replace
from enum import StrEnum
from typing import Any

from autopilot.config.checks import (
    check_bools,
    check_int,
    check_number,
    check_optional_str,
    check_table,
    fail,
    set_enum,
)
from autopilot.errors import ConfigError
from autopilot.realtime_os import CPU_DMA_LATENCY_MAX_US, SchedPolicy

RATE_MIN_HZ, RATE_MAX_HZ = 10.0, 400.0
#: The highest RC channel RC_CHANNELS_OVERRIDE carries (MAVLink 2).
RC_CHANNEL_MAX = 18


class Output(StrEnum):
    """The actuator path: ``HIL_ACTUATOR_CONTROLS`` to a simulator, or RC overrides to a flight controller."""

    HIL = "hil"
    RC_OVERRIDE = "rc-override"


class Measurement(StrEnum):
    """Where airspeed and pitch are read from: ``VFR_HUD`` + ``ATTITUDE``, or ``HIL_STATE_QUATERNION``."""

    VFR_HUD_ATTITUDE = "vfr_hud_attitude"
    HIL_STATE = "hil_state"


class AntiWindup(StrEnum):
    """The law's anti-windup (:class:`autopilot.law.ControlLaw`)."""

    CONDITIONING = "conditioning"
    NONE = "none"


class TimingMode(StrEnum):
    """How a real-time loop waits for its deadlines (:mod:`autopilot.timing.deadlines`).

    ``low-latency``: sleep most of the way, then spin on the clock through the
    spin margin (and, aligned to the telemetry, through its arrival window,
    ticking as soon as it is in): a core is busy for each spin.
    ``low-cpu``: no spin and no tick on the telemetry's arrival; the loop
    sleeps in ``select`` on the link up to each deadline (reading what
    arrives), for battery-powered companion computers.
    """

    LOW_LATENCY = "low-latency"
    LOW_CPU = "low-cpu"


class Turbulence(StrEnum):
    """The built-in simulator's turbulence level."""

    OFF = "off"
    LIGHT = "light"
    MODERATE = "moderate"
    SEVERE = "severe"


@dataclass(frozen=True)
class LinkConfig:
    """The ``[link]`` group: the vehicle's link, who speaks on it, how it is watched and secured.

    ``connect`` is a pymavlink connection string (``udpin:HOST:PORT``,
    ``udpout:HOST:PORT``, ``tcp:HOST:PORT``, ``/dev/ttyUSB0:57600``); ``None``
    starts the built-in simulator. The bridge speaks as
    ``source_system``/``source_component`` (255 and MAV_COMP_ID_ONBOARD_COMPUTER
    = 191 by default; ArduPilot accepts overrides only from its ``SYSID_MYGCS``),
    listens only to ``target_system``, and takes commands (COMMAND_LONG/INT)
    only from the vehicle or ``gcs_system``. ``measurement``: which messages
    carry airspeed and pitch. Failsafe when the freshest airspeed or pitch is
    older than ``telemetry_timeout_ticks`` periods or the vehicle heartbeat is
    older than ``heartbeat_timeout_s``. ``signing_key`` is the path of a
    MAVLink 2 signing key file (never the key itself: this config is attached
    to the run log), ``signing_link_id`` this end's link id; ``allow_remote``
    permits a listening socket beyond loopback; a failed link is reopened with
    backoff up to ``reconnect_max_s`` (:mod:`autopilot.connection`).
    """

    connect: str | None = None
    source_system: int = 255
    source_component: int = 191
    target_system: int = 1
    target_component: int = 1
    gcs_system: int = 255
    measurement: Measurement = Measurement.VFR_HUD_ATTITUDE
    heartbeat_wait_s: float = 10.0
    heartbeat_interval_s: float = 1.0
    heartbeat_timeout_s: float = 3.0
    telemetry_timeout_ticks: int = 4
    signing_key: str | None = None
    signing_link_id: int = 0
    allow_remote: bool = False
    reconnect_max_s: float = 2.0

    def __post_init__(self) -> None:
        check_optional_str("link.connect", self.connect)
        check_optional_str("link.signing_key", self.signing_key)
        for key in ("source_system", "target_system", "gcs_system"):
            check_int(f"link.{key}", getattr(self, key), 1, 255)
        for key in ("source_component", "target_component", "signing_link_id"):
            check_int(f"link.{key}", getattr(self, key), 0, 255)
        if self.source_system == self.target_system and self.source_component == self.target_component:
            raise fail(
                "link.source_component", self.source_component, "a (system, component) different from the vehicle's"
            )
        set_enum(self, "link", "measurement", Measurement)
        check_number("link.heartbeat_wait_s", self.heartbeat_wait_s, 0.0, 600.0, open_lo=True)
        check_number("link.heartbeat_interval_s", self.heartbeat_interval_s, 0.1, 10.0)
        check_number("link.heartbeat_timeout_s", self.heartbeat_timeout_s, 0.1, 60.0)
        check_int("link.telemetry_timeout_ticks", self.telemetry_timeout_ticks, 1, 1000)
        check_bools(self, "link", "allow_remote")
        check_number("link.reconnect_max_s", self.reconnect_max_s, 0.1, 60.0)


@dataclass(frozen=True)
class TimingConfig:
    """The ``[timing]`` group: the loop's rate and clock, and the real-time settings of its thread.

    ``rate_hz`` (10..400) on absolute deadlines, or one tick per simulator
    frame when ``lockstep`` (``lockstep_timeout_s``: how long a frame may be
    missing before a warning). ``mode``: :class:`TimingMode`.

    Real time (:func:`autopilot.realtime_os.enter_realtime`, for the loop
    thread of a real-time flight only): ``sched_policy`` ``auto`` takes
    SCHED_FIFO at ``sched_priority`` when permitted and warns (an event) when
    not, ``fifo`` (``--sched-fifo``) refuses to fly without it, ``other``
    never takes it. ``lock_memory``: ``mlockall`` when permitted.
    ``cpu_affinity``: the loop thread's CPUs. ``cpu_dma_latency_us``: while
    flying, no CPU idles in a state slower to wake than this (machine-wide,
    costs power; off by default).

    Low-latency mode only (the low-CPU mode never spins):
    the spin margin starts at ``spin_us`` and, with
    ``spin_adaptive``, follows the measured sleep overshoot
    (:class:`autopilot.timing.SpinMargin`), at most ``spin_max_us`` and a
    fifth of the period. ``align_to_telemetry``: once, after 1.5 s, delay the
    deadline grid to just after the telemetry's arrival phase
    (:class:`autopilot.timing.PhaseAligner`), so a sample waits ~0.1 ms
    plus its scatter for its tick instead of up to a period.
    ``tick_on_telemetry`` (low-latency mode only): once aligned, the spin before each deadline covers
    the telemetry's arrival window and reads the link; the tick runs as soon
    as fresh airspeed and pitch are both in, at most that window before its
    deadline, else at the deadline.
    """

    rate_hz: float = 50.0
    lockstep: bool = False
    lockstep_timeout_s: float = 2.0
    mode: TimingMode = TimingMode.LOW_LATENCY
    sched_policy: SchedPolicy = SchedPolicy.AUTO
    sched_priority: int = 50
    lock_memory: bool = True
    cpu_affinity: tuple[int, ...] | None = None
    cpu_dma_latency_us: int | None = None
    spin_us: float = 200.0
    spin_adaptive: bool = True
    spin_max_us: float = 300.0
    align_to_telemetry: bool = True
    tick_on_telemetry: bool = True

    def __post_init__(self) -> None:
        check_number("timing.rate_hz", self.rate_hz, RATE_MIN_HZ, RATE_MAX_HZ)
        check_number("timing.lockstep_timeout_s", self.lockstep_timeout_s, 0.0, 600.0, open_lo=True)
        set_enum(self, "timing", "sched_policy", SchedPolicy)
        check_int("timing.sched_priority", self.sched_priority, 1, 99)
        check_bools(
            self, "timing", "lockstep", "lock_memory", "spin_adaptive", "align_to_telemetry", "tick_on_telemetry"
        )
        if self.cpu_affinity is not None:
            cpus = self.cpu_affinity
            if (
                not isinstance(cpus, (list, tuple))
                or not cpus
                or any(isinstance(c, bool) or not isinstance(c, int) or c < 0 for c in cpus)
                or len(set(cpus)) != len(cpus)
            ):
                raise fail("timing.cpu_affinity", cpus, "a non-empty list of distinct CPU numbers >= 0")
            object.__setattr__(self, "cpu_affinity", tuple(cpus))
        if self.cpu_dma_latency_us is not None:
            check_int("timing.cpu_dma_latency_us", self.cpu_dma_latency_us, 0, CPU_DMA_LATENCY_MAX_US)
        check_number("timing.spin_us", self.spin_us, 0.0, 5000.0)
        check_number("timing.spin_max_us", self.spin_max_us, 0.0, 5000.0, open_lo=True)

    @property
    def period_ns(self) -> int:
        """The tick period in integer nanoseconds (deadlines are integer multiples)."""
        return round(1e9 / self.rate_hz)


@dataclass(frozen=True)
class LawConfig:
    """The ``[law]`` group: ``anti_windup`` and ``anti_windup_gain``, see :class:`autopilot.law.ControlLaw`."""

    anti_windup: AntiWindup = AntiWindup.CONDITIONING
    anti_windup_gain: float = 1.0

    def __post_init__(self) -> None:
        set_enum(self, "law", "anti_windup", AntiWindup)
        check_number("law.anti_windup_gain", self.anti_windup_gain, 0.0, 1.0)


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
        check_int(f"{key}.channel", self.channel, 1, RC_CHANNEL_MAX)
        for name in ("pwm_min", "pwm_trim", "pwm_max"):
            check_int(f"{key}.{name}", getattr(self, name), 800, 2200)
        if not self.pwm_min < self.pwm_trim < self.pwm_max:
            raise fail(
                f"{key}.pwm_trim",
                (self.pwm_min, self.pwm_trim, self.pwm_max),
                "pwm_min < pwm_trim < pwm_max",
            )
        check_bools(self, key, "reversed")


@dataclass(frozen=True)
class RcMapping:
    """Channel mapping of the ``rc-override`` output (ArduPlane defaults)."""

    elevator: RcChannel = field(default_factory=lambda: RcChannel(channel=2))
    throttle: RcChannel = field(default_factory=lambda: RcChannel(channel=3, pwm_min=1000, pwm_trim=1500, pwm_max=2000))
    aileron: RcChannel = field(default_factory=lambda: RcChannel(channel=1))

    def validate(self, key: str) -> None:
        for name in ("elevator", "throttle", "aileron"):
            check_table(f"{key}.{name}", getattr(self, name), RcChannel)
            getattr(self, name).validate(f"{key}.{name}")


@dataclass(frozen=True)
class WingLeveller:
    """Auxiliary roll hold on the aileron channel, **not part of the paper's design**.

    ArduPlane in MANUAL mode holds nothing, so a longitudinal controller alone
    lets the wings drift. When enabled (``rc-override`` only), the aileron
    command is ``norm = -(kp_per_rad * roll_rad + kd_per_rad_s * rollspeed_rad_s)``
    limited to ``±limit_norm`` (roll positive right wing down; positive
    ``norm`` rolls right), sent on ``output.rc.aileron``.
    """

    enabled: bool = False
    kp_per_rad: float = 1.5
    kd_per_rad_s: float = 0.2
    limit_norm: float = 0.5

    def validate(self, key: str) -> None:
        check_bools(self, key, "enabled")
        check_number(f"{key}.kp_per_rad", self.kp_per_rad, 0.0, 100.0)
        check_number(f"{key}.kd_per_rad_s", self.kd_per_rad_s, 0.0, 100.0)
        check_number(f"{key}.limit_norm", self.limit_norm, 0.0, 1.0, open_lo=True)


@dataclass(frozen=True)
class OutputConfig:
    """The ``[output]`` group: the actuator path ``kind``, its RC channels and the wing leveller."""

    kind: Output = Output.HIL
    rc: RcMapping = field(default_factory=RcMapping)
    wing_leveller: WingLeveller = field(default_factory=WingLeveller)

    def __post_init__(self) -> None:
        set_enum(self, "output", "kind", Output)
        check_table("output.rc", self.rc, RcMapping)
        self.rc.validate("output.rc")
        check_table("output.wing_leveller", self.wing_leveller, WingLeveller)
        self.wing_leveller.validate("output.wing_leveller")
        if self.wing_leveller.enabled and self.kind != Output.RC_OVERRIDE:
            raise fail("output.wing_leveller.enabled", True, "only with output.kind = 'rc-override'")
        if self.kind == Output.RC_OVERRIDE:
            used = {"output.rc.elevator": self.rc.elevator.channel, "output.rc.throttle": self.rc.throttle.channel}
            if self.wing_leveller.enabled:
                used["output.rc.aileron"] = self.rc.aileron.channel
            if len(set(used.values())) != len(used):
                raise fail("output.rc", used, "a different channel for each surface")


@dataclass(frozen=True)
class LoggingConfig:
    """The ``[logging]`` group: ``run_log`` (an .mcap path, a directory, or ``"none"``; default ``runs/``) and
    ``rerun`` (a live Rerun view: ``"spawn"``, ``"save PATH"``, ``"connect [URL]"`` or ``"off"``)."""

    run_log: str | None = None
    rerun: str | None = None

    def __post_init__(self) -> None:
        check_optional_str("logging.run_log", self.run_log)
        check_optional_str("logging.rerun", self.rerun)


@dataclass(frozen=True)
class SimulatorConfig:
    """The ``[simulator]`` group, for the built-in simulator only: the scenario's impulse ``disturbances``
    sent to it, its ``turbulence``, sensor ``noise`` and random ``seed``."""

    disturbances: bool = False
    turbulence: Turbulence = Turbulence.OFF
    noise: bool = False
    seed: int = 0

    def __post_init__(self) -> None:
        check_bools(self, "simulator", "disturbances", "noise")
        set_enum(self, "simulator", "turbulence", Turbulence)
        check_int("simulator.seed", self.seed, 0, 2**32 - 1)


#: The groups of a :class:`FlyConfig`: attribute (and TOML table) name -> dataclass.
GROUPS: dict[str, type] = {
    "link": LinkConfig,
    "timing": TimingConfig,
    "law": LawConfig,
    "output": OutputConfig,
    "logging": LoggingConfig,
    "simulator": SimulatorConfig,
}


@dataclass(frozen=True)
class FlyConfig:
    """Everything ``autopilot fly`` can be told, validated at construction.

    What to fly: ``controller`` (without it, designed on the fly from
    ``aircraft``), ``aircraft``, ``scenario``, ``duration_s`` (default: the
    scenario's) and ``controller_sha256``, the pin of the reviewed controller
    file (a file with another hash is refused before flight, even if its own
    hash is consistent). How: the groups :class:`LinkConfig`,
    :class:`TimingConfig`, :class:`LawConfig`, :class:`OutputConfig`,
    :class:`LoggingConfig` and :class:`SimulatorConfig`.
    """

    controller: str | None = None
    aircraft: str | None = None
    scenario: str | None = None
    controller_sha256: str | None = None
    duration_s: float | None = None
    link: LinkConfig = field(default_factory=LinkConfig)
    timing: TimingConfig = field(default_factory=TimingConfig)
    law: LawConfig = field(default_factory=LawConfig)
    output: OutputConfig = field(default_factory=OutputConfig)
    logging: LoggingConfig = field(default_factory=LoggingConfig)
    simulator: SimulatorConfig = field(default_factory=SimulatorConfig)

    def __post_init__(self) -> None:
        for key in ("controller", "aircraft", "scenario"):
            check_optional_str(key, getattr(self, key))
        if self.duration_s is not None:
            check_number("duration_s", self.duration_s, 0.0, open_lo=True)
        if self.controller_sha256 is not None and not (
            isinstance(self.controller_sha256, str)
            and len(self.controller_sha256) == 64
            and all(c in "0123456789abcdefABCDEF" for c in self.controller_sha256)
        ):
            raise fail("controller_sha256", self.controller_sha256, "64 hex digits (the controller file's sha256)")
        for name, cls in GROUPS.items():
            check_table(name, getattr(self, name), cls)

    def with_overrides(self, **changes: Any) -> FlyConfig:
        """A copy with the given values replaced, validated again; ``None`` values are ignored.

        A top-level key takes its value (``duration_s=3.0``); a group takes a
        mapping of its keys (``timing={"rate_hz": 100.0}``).
        """
        known = {f.name for f in fields(self)}
        unknown = set(changes) - known
        if unknown:
            raise ConfigError(f"config: unknown option(s) {sorted(unknown)}; known: {sorted(known)}")
        given: dict[str, Any] = {}
        for name, value in changes.items():
            if name in GROUPS and isinstance(value, dict):
                group = getattr(self, name)
                group_known = {f.name for f in fields(group)}
                bad = set(value) - group_known
                if bad:
                    raise ConfigError(f"config {name}: unknown option(s) {sorted(bad)}; known: {sorted(group_known)}")
                inner = {k: v for k, v in value.items() if v is not None}
                if inner:
                    given[name] = replace(group, **inner)
            elif value is not None:
                given[name] = value
        return replace(self, **given)

    def to_toml(self) -> str:
        """The config as TOML text that :func:`autopilot.config.parse_config_toml` reads back equal."""
        return "\n".join(_table(self, "")).rstrip("\n") + "\n"


def is_group(value: Any) -> bool:
    """Whether ``value`` is a table of a config (a group or one of its nested tables), not a scalar."""
    return is_dataclass(value) and not isinstance(value, type)


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, tuple):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, str):
        escaped = str(value).replace("\\", "\\\\").replace('"', '\\"')
        return f'"{escaped}"'
    raise TypeError(f"cannot write {value!r} as TOML")


def _table(obj: Any, path: str) -> list[str]:
    """``obj``'s scalar keys (``None`` left out), then each nested table under its dotted name."""
    lines: list[str] = []
    nested: list[str] = []
    for f in fields(obj):
        value = getattr(obj, f.name)
        if is_group(value):
            nested += _table(value, f"{path}.{f.name}" if path else f.name)
        elif value is not None:
            lines.append(f"{f.name} = {_toml_value(value)}")
    if lines:
        lines = ([f"[{path}]"] if path else []) + lines + [""]
    return lines + nested

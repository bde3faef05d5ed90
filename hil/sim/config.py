"""How the simulator runs: :class:`SimConfig`, frozen and validated when built.

The airframe itself (lags, sensor imperfections, turbulence intensities,
impulse filters) is in the aircraft file's ``[simulator]`` table
(:mod:`hil.sim.settings`); this object says which aircraft file, where to listen,
how fast to run and which imperfections are switched on.

The options' types and ranges are :class:`SimOptions`, checked by the same
mechanism as every file (:mod:`design.files`); a refusal is a
:class:`hil.sim.errors.SimFileError` (a ``SimError``) whose file is
``"SimConfig"`` and whose key is the option's name.
"""

from __future__ import annotations

import ipaddress
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import msgspec

from design.aircraft_file import Aircraft, builtin_aircraft_path
from design.files import Positive, Table, allowed, decode, integer, number
from hil.mavlink.signing import SigningConfig
from hil.sim.errors import SimFileError
from hil.sim.settings import TURBULENCE_LEVELS

#: Telemetry the simulator sends, with its default rate in Hz (0 = off).
DEFAULT_RATES_HZ: Mapping[str, float] = {
    "HEARTBEAT": 1.0,
    "SYS_STATUS": 2.0,
    "ATTITUDE": 50.0,
    "VFR_HUD": 50.0,
    "GLOBAL_POSITION_INT": 10.0,
    "HIL_STATE_QUATERNION": 50.0,
    "SERVO_OUTPUT_RAW": 10.0,
    "EXTENDED_SYS_STATE": 1.0,
    "GPS_RAW_INT": 5.0,
    "HOME_POSITION": 0.2,
}

#: Highest rate a telemetry message may be asked for, Hz.
MAX_RATE_HZ = 1000.0


#: The name a SimConfig refusal gives as its file (the options may come from a command line or a config file).
SOURCE = "SimConfig"

#: One rate of :data:`DEFAULT_RATES_HZ`.
Rate = allowed(number(ge=0.0, le=MAX_RATE_HZ), f"0..{MAX_RATE_HZ:g} Hz (0 = off)")
#: ``rates_hz``: a key per telemetry message, each optional.
RatesTable = msgspec.defstruct("RatesTable", [(name, Rate | None, None) for name in DEFAULT_RATES_HZ], bases=(Table,))


class SimOptions(Table):
    """The types and ranges of :class:`SimConfig`'s options (checked by :func:`design.files.decode`)."""

    listen_host: str
    listen_port: integer(0, 65535)
    allow_remote: bool
    lockstep: bool
    seed: integer(0, 2**63 - 1)
    turbulence: Literal[TURBULENCE_LEVELS]
    sensor_noise: bool
    actuator_lags: bool
    speedup: number(gt=0.0, le=1000.0)
    rates_hz: RatesTable
    controller_sysid: integer(1, 255)
    override_timeout_s: Positive
    physics_rate_hz: number(gt=0.0, le=20000.0)
    control_rate_hz: Positive
    lockstep_timeout_s: Positive
    pack_frames: allowed(bool | None, "true, false or None (packed in lockstep only)")
    lockstep_spin_s: allowed(number(ge=0.0, le=0.1), "seconds in 0..0.1 (0 = off)")
    realtime_send_lead_s: allowed(number(ge=0.0, le=0.02), "seconds in 0..0.02 (0 = off)")
    flood_packets_per_s: Positive
    flood_burst_packets: integer(1, 10**9)
    out: tuple[str, ...]


_OPTION_NAMES = tuple(f.name for f in msgspec.structs.fields(SimOptions))


def _default_aircraft() -> Path:
    return builtin_aircraft_path("paper")


@dataclass(frozen=True)
class SimConfig:
    """Configuration of one simulator run.

    Parameters
    ----------
    aircraft:
        Aircraft file path or an already read :class:`~design.aircraft_file.Aircraft`
        (default: the paper's aircraft shipped in ``design/aircraft/paper.toml``).
    listen_host, listen_port:
        UDP address to bind. Loopback only unless ``allow_remote`` is set;
        port 0 lets the operating system pick a free one.
    allow_remote:
        Permit a non-loopback ``listen_host`` (an explicit decision).
    lockstep:
        The simulator is the clock: one frame per control period, then wait for
        the controller's answer (see the README, "The simulated vehicle").
    seed:
        Seed of every random part (turbulence, sensor noise).
    turbulence:
        ``"off"``, ``"light"``, ``"moderate"`` or ``"severe"`` (intensities in
        the aircraft file).
    sensor_noise:
        Sensor noise and bias on (delays are part of ``sensor_noise`` too).
    actuator_lags:
        Servo lag, engine spool lag and actuator rate limits on. Position
        limits always apply.
    speedup:
        Real-time mode: simulated seconds per wall-clock second.
    rates_hz:
        Telemetry rates by message name, merged over :data:`DEFAULT_RATES_HZ`.
    controller_sysid:
        The only system id whose actuator commands are accepted (default 255).
    override_timeout_s:
        An RC override not refreshed within this many simulated seconds lapses
        (default 3 s, ArduPilot's ``RC_OVERRIDE_TIME``).
    physics_rate_hz:
        Physics steps per simulated second (default 500).
    control_rate_hz:
        Lockstep frames per simulated second (default 50); must divide the
        physics rate.
    lockstep_timeout_s:
        Wall-clock seconds to wait for a lockstep answer before saying so on
        STATUSTEXT and sending the frame again.
    pack_frames:
        Send each lockstep frame (or each real-time burst) as one UDP datagram
        holding several MAVLink messages instead of one datagram per message
        (as PX4 and ArduPilot batch what they send over UDP). ``None``, the
        default, packs in lockstep and not in real time.
    lockstep_spin_s:
        Lockstep: after sending a frame, poll the socket without sleeping for
        up to this many wall-clock seconds before waiting in ``select``
        (default 0.5 ms; 0 turns it off). A controller on the same host
        usually answers within it, which saves the sleep/wake-up pair
        (about 35 µs each way on a virtual machine) on every frame, for
        up to that much CPU per frame when the answer is slower.
    realtime_send_lead_s:
        Real time: wake at most this many wall-clock seconds before a
        telemetry instant to step the physics and build the frame, then poll
        the socket until the instant and send (default 1 ms; the lead actually
        used is learned from what the frames needed, :mod:`hil.sim.pacing`; 0
        sends when the wake-up and the work are done, 0.3-0.6 ms late on a
        virtual machine). Costs up to that much CPU per telemetry instant.
    flood_packets_per_s, flood_burst_packets:
        Token bucket on received datagrams (a datagram costs one token per
        started 280 bytes, one maximal MAVLink 2 frame); beyond it datagrams
        are dropped undecoded and counted as ``flood``.
    out:
        Addresses (``"udp:HOST:PORT"``) the simulator sends to from the start,
        before anyone has sent it anything, as SITL's ``--out`` does: for
        listening ground stations (MAVProxy ``--master=udpin:``, MAVSDK
        ``udpin://``). They stay peers for the whole run. Loopback only unless
        ``allow_remote`` is set.
    signing:
        MAVLink 2 signing key and link id (:mod:`hil.mavlink.signing`): every frame
        sent is signed, and only frames signed with the key, with growing
        timestamps, are accepted (default ``None``: signing off).
    """

    aircraft: str | Path | Aircraft = field(default_factory=_default_aircraft)
    listen_host: str = "127.0.0.1"
    listen_port: int = 0
    allow_remote: bool = False
    lockstep: bool = False
    seed: int = 0
    turbulence: str = "light"
    sensor_noise: bool = True
    actuator_lags: bool = True
    speedup: float = 1.0
    rates_hz: Mapping[str, float] = field(default_factory=dict)
    controller_sysid: int = 255
    override_timeout_s: float = 3.0
    physics_rate_hz: float = 500.0
    control_rate_hz: float = 50.0
    lockstep_timeout_s: float = 2.0
    pack_frames: bool | None = None
    lockstep_spin_s: float = 0.0005
    realtime_send_lead_s: float = 0.001
    flood_packets_per_s: float = 20000.0
    flood_burst_packets: int = 2000
    signing: SigningConfig | None = None
    out: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if not isinstance(self.aircraft, (str, Path, Aircraft)):
            raise SimFileError(SOURCE, "aircraft", self.aircraft, "a path or an Aircraft",
                               problem=f"got a {type(self.aircraft).__name__}")
        values = {name: getattr(self, name) for name in _OPTION_NAMES}
        if isinstance(self.rates_hz, Mapping):
            values["rates_hz"] = dict(self.rates_hz)
        decode(values, SimOptions, source=SOURCE, error=SimFileError)
        try:
            address = ipaddress.ip_address(self.listen_host)
        except ValueError as exc:
            raise SimFileError(SOURCE, "listen_host", self.listen_host, "an IPv4 address") from exc
        if not address.is_loopback and not self.allow_remote:
            raise SimFileError(
                SOURCE, "listen_host", self.listen_host,
                "a loopback address, or any with allow_remote=True (--allow-remote on the command line)",
                problem=f"{self.listen_host} is not a loopback address",
            )
        if self.control_rate_hz > self.physics_rate_hz:
            raise SimFileError(SOURCE, "control_rate_hz", self.control_rate_hz,
                               f"at most physics_rate_hz = {self.physics_rate_hz}")
        if self.signing is not None and not isinstance(self.signing, SigningConfig):
            raise SimFileError(SOURCE, "signing", self.signing, "a hil.mavlink.signing.SigningConfig or None",
                               problem=f"got a {type(self.signing).__name__}")
        ratio = self.physics_rate_hz / self.control_rate_hz
        if abs(ratio - round(ratio)) > 1e-9:
            raise SimFileError(
                SOURCE, "control_rate_hz", self.control_rate_hz, f"a divisor of physics_rate_hz {self.physics_rate_hz}",
                problem=f"{self.control_rate_hz} must divide physics_rate_hz {self.physics_rate_hz} "
                f"(ratio {ratio:g} is not an integer)",
            )
        object.__setattr__(self, "rates_hz", dict(self.rates_hz))
        object.__setattr__(self, "out", tuple(self.out))
        for url in self.out:
            parse_out(url, allow_remote=self.allow_remote)

    def out_addresses(self) -> list[tuple[str, int]]:
        """The ``out`` addresses as (host, port)."""
        return [parse_out(url, allow_remote=self.allow_remote) for url in self.out]

    def telemetry_rates_hz(self) -> dict[str, float]:
        """Every telemetry message with its configured rate in Hz."""
        return {**DEFAULT_RATES_HZ, **{k: float(v) for k, v in self.rates_hz.items()}}

    @property
    def packs_frames(self) -> bool:
        """Whether a frame or burst goes out as one datagram (``pack_frames``, or lockstep when it is ``None``)."""
        return self.lockstep if self.pack_frames is None else self.pack_frames

    @property
    def steps_per_frame(self) -> int:
        """Physics steps per lockstep control period."""
        return int(round(self.physics_rate_hz / self.control_rate_hz))


def parse_out(url: object, *, allow_remote: bool) -> tuple[str, int]:
    """``"udp:HOST:PORT"`` -> (HOST, PORT); :class:`~hil.sim.errors.SimFileError` naming what is allowed otherwise."""
    scheme, _, rest = str(url).partition(":")
    host, _, port = rest.rpartition(":")
    try:
        address = ipaddress.ip_address(host)
    except ValueError:
        address = None
    if scheme != "udp" or address is None or address.version != 4 or not port.isdigit() or not 1 <= int(port) <= 65535:
        raise SimFileError(SOURCE, "out", url,
                           "udp:HOST:PORT with an IPv4 HOST and PORT 1..65535, e.g. udp:127.0.0.1:14550")
    if not address.is_loopback and not allow_remote:
        raise SimFileError(SOURCE, "out", url, "a loopback address, or any with allow_remote=True (--allow-remote)",
                           problem=f"{url!r} is beyond loopback")
    return host, int(port)


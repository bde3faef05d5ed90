"""The loop's configuration: one frozen, validated ``FlyConfig`` made of six groups.

Every ``autopilot fly`` option lives here, so a TOML ``--config`` file, the
command line and a run log's ``config.toml`` attachment all describe the same
object. Each group is a frozen dataclass checked when it is built
(``__post_init__``); a bad value raises :class:`~autopilot.errors.ConfigError`
naming the key path (``timing.rate_hz``), the value seen and what is allowed,
before anything is sent to a vehicle. Choices are enums (:class:`Output`,
:class:`Measurement`, ...): a string given for one is converted, or refused.

Precedence (the CLI applies it): built-in defaults < ``--config`` file <
command-line flags. Files are read by the CLI; :mod:`autopilot.config.toml_text`
only parses and writes text.

TOML layout (every key optional; one table per group)::

    controller = "controller.json"      # without it, designed on the fly from aircraft
    aircraft = "plane.toml"             # default: the paper's; also what the built-in simulator flies
    scenario = "scenario.toml"
    controller_sha256 = "..."           # pin of the reviewed controller file
    duration_s = 60.0

    [link]                              # LinkConfig: the vehicle, who speaks, security
    connect = "udpin:127.0.0.1:14550"   # none: the built-in simulator
    signing_key = "/etc/hil-autopilot/signing.key"   # a path, never the key

    [timing]                            # TimingConfig: rate, lockstep, real time
    rate_hz = 50.0
    mode = "low-latency"                # or "low-cpu": no spin (battery-powered companion computers)
    sched_policy = "auto"               # SCHED_FIFO when permitted; "fifo" requires it, "other" never

    [law]                               # LawConfig
    anti_windup = "conditioning"

    [output]                            # OutputConfig
    kind = "hil"                        # or "rc-override"
    [output.rc.elevator]                # RC_CHANNELS_OVERRIDE mapping, rc-override only
    channel = 2
    [output.wing_leveller]              # auxiliary, not part of the paper's design
    enabled = false

    [logging]                           # LoggingConfig
    run_log = "runs/flight.mcap"        # or "none"

    [simulator]                         # SimulatorConfig: the built-in simulator only
    turbulence = "off"
"""

from autopilot.config.groups import (
    GROUPS,
    RATE_MAX_HZ,
    RATE_MIN_HZ,
    RC_CHANNEL_MAX,
    AntiWindup,
    FlyConfig,
    LawConfig,
    LinkConfig,
    LoggingConfig,
    Measurement,
    Output,
    OutputConfig,
    RcChannel,
    RcMapping,
    SimulatorConfig,
    TimingConfig,
    TimingMode,
    Turbulence,
    WingLeveller,
)
from autopilot.config.toml_text import MOVED_KEYS, REMOVED_KEYS, config_from_mapping, parse_config_toml

__all__ = [
    "GROUPS",
    "MOVED_KEYS",
    "RATE_MAX_HZ",
    "RATE_MIN_HZ",
    "RC_CHANNEL_MAX",
    "REMOVED_KEYS",
    "AntiWindup",
    "FlyConfig",
    "LawConfig",
    "LinkConfig",
    "LoggingConfig",
    "Measurement",
    "Output",
    "OutputConfig",
    "RcChannel",
    "RcMapping",
    "SimulatorConfig",
    "TimingConfig",
    "TimingMode",
    "Turbulence",
    "WingLeveller",
    "config_from_mapping",
    "parse_config_toml",
]

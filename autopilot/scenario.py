"""Scenario files: what the setpoints do over flight time, and when to disturb.

A scenario is TOML. Setpoint changes are listed per channel under tables
whose names carry the unit, each entry one of three shapes, all relative to
the base setpoint (the controller's trim unless ``[base]`` says otherwise)::

    name = "demo"
    duration_s = 60.0

    [base]                               # optional, engineering units
    airspeed_m_s = 201.0
    pitch_rad = 0.04

    [[airspeed_m_s]]
    kind = "step"                        # +delta from at_s on
    at_s = 2.0
    delta = 2.0

    [[pitch_rad]]
    kind = "ramp"                        # 0 -> delta linearly over duration_s
    at_s = 20.0
    duration_s = 2.0
    delta = 0.02

    [[pitch_rad]]
    kind = "doublet"                     # +amplitude for duration_s, then -amplitude for duration_s
    at_s = 30.0
    duration_s = 1.0
    amplitude = 0.01

    [[disturbance]]                      # the paper's impulse e0 (3), built-in simulator only
    at_s = 40.0
    e0 = [0.002, 0.01]                   # model units * s, per channel in the controller's input order

The setpoint at flight time ``t`` is the base plus the sum of every entry's
contribution at ``t``. Live ``MAV_CMD_DO_CHANGE_SPEED`` changes replace the
base airspeed (see :mod:`autopilot.bridge`).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import msgspec

from autopilot.errors import ConfigFileError
from design.files import (
    Finite,
    NonEmpty,
    NonNegative,
    Positive,
    Table,
    decode,
    parse_toml,
    read_text,
)

KINDS = ("step", "ramp", "doublet")
#: Scenario channel tables, in the controller's input order (airspeed, pitch).
CHANNEL_KEYS = ("airspeed_m_s", "pitch_rad")


@dataclass(frozen=True)
class Segment:
    """One timed setpoint change on one channel (engineering units)."""

    kind: str
    at_s: float
    size: float
    duration_s: float = 0.0

    def value(self, t_s: float) -> float:
        """This segment's contribution to the setpoint at flight time ``t_s``."""
        if t_s < self.at_s:
            return 0.0
        if self.kind == "step":
            return self.size
        if self.kind == "ramp":
            return self.size * min(1.0, (t_s - self.at_s) / self.duration_s)
        if t_s < self.at_s + self.duration_s:
            return self.size
        if t_s < self.at_s + 2.0 * self.duration_s:
            return -self.size
        return 0.0

    @property
    def end_s(self) -> float:
        return self.at_s + (2.0 * self.duration_s if self.kind == "doublet" else self.duration_s)


@dataclass(frozen=True)
class Disturbance:
    """The paper's impulse disturbance e0 (3), model units * s per channel."""

    at_s: float
    e0: tuple[float, ...]


@dataclass(frozen=True)
class Scenario:
    """A validated scenario: per-channel segments, disturbances, duration."""

    name: str
    duration_s: float
    base: tuple[float | None, ...]
    segments: tuple[tuple[Segment, ...], ...]
    disturbances: tuple[Disturbance, ...]
    text: str = ""

    def offsets(self, t_s: float) -> tuple[float, ...]:
        """Sum of the segments' contributions per channel at ``t_s``."""
        return tuple(sum(seg.value(t_s) for seg in segs) for segs in self.segments)

    def steps(self) -> list[tuple[int, Segment]]:
        """Every (channel index, segment), sorted by start time."""
        return sorted(
            ((i, seg) for i, segs in enumerate(self.segments) for seg in segs),
            key=lambda item: (item[1].at_s, item[0]),
        )


class StepTable(Table, tag_field="kind", tag="step"):
    """``kind = "step"``: ``+delta`` from ``at_s`` on."""

    at_s: NonNegative
    delta: Finite


class RampTable(Table, tag_field="kind", tag="ramp"):
    """``kind = "ramp"``: 0 -> ``delta`` linearly over ``duration_s``."""

    at_s: NonNegative
    duration_s: Positive
    delta: Finite


class DoubletTable(Table, tag_field="kind", tag="doublet"):
    """``kind = "doublet"``: ``+amplitude`` for ``duration_s``, then ``-amplitude`` for ``duration_s``."""

    at_s: NonNegative
    duration_s: Positive
    amplitude: Finite


SegmentTable = StepTable | RampTable | DoubletTable


class BaseTable(Table):
    """``[base]``: the base setpoints, engineering units (default: the controller's trim)."""

    airspeed_m_s: Finite | None = None
    pitch_rad: Finite | None = None


class DisturbanceTable(Table):
    """One ``[[disturbance]]``: the paper's impulse e0 (3), model units * s per channel."""

    at_s: NonNegative
    e0: list[Finite]


class ScenarioTable(Table):
    """The whole scenario file."""

    duration_s: Positive
    name: NonEmpty | None = None
    base: BaseTable = msgspec.field(default_factory=BaseTable)
    airspeed_m_s: list[SegmentTable] = msgspec.field(default_factory=list)
    pitch_rad: list[SegmentTable] = msgspec.field(default_factory=list)
    disturbance: list[DisturbanceTable] = msgspec.field(default_factory=list)


def _segment(table: SegmentTable) -> Segment:
    if isinstance(table, DoubletTable):
        return Segment(kind="doublet", at_s=table.at_s, size=table.amplitude, duration_s=table.duration_s)
    if isinstance(table, RampTable):
        return Segment(kind="ramp", at_s=table.at_s, size=table.delta, duration_s=table.duration_s)
    return Segment(kind="step", at_s=table.at_s, size=table.delta)


def parse_scenario_toml(text: str, *, source: str = "<scenario>", channels: int = 2) -> Scenario:
    """Parse and validate the TOML text of a scenario file."""
    data = parse_toml(text, source=source, error=ConfigFileError)
    table = decode(data, ScenarioTable, source=source, error=ConfigFileError)
    for i, entry in enumerate(table.disturbance):
        if len(entry.e0) != channels:
            raise ConfigFileError(source, f"disturbance[{i}].e0", entry.e0,
                                  f"an array of {channels} numbers (model units * s, one per channel)")
    return Scenario(
        name=Path(source).stem if table.name is None else table.name,
        duration_s=table.duration_s,
        base=tuple(getattr(table.base, key) for key in CHANNEL_KEYS),
        segments=tuple(tuple(_segment(seg) for seg in getattr(table, key)) for key in CHANNEL_KEYS),
        disturbances=tuple(
            sorted((Disturbance(at_s=d.at_s, e0=tuple(d.e0)) for d in table.disturbance), key=lambda d: d.at_s)
        ),
        text=text,
    )


def default_scenario_path() -> Path:
    """The shipped demo scenario: an airspeed step, a pitch step, the impulse disturbance."""
    return Path(__file__).parent / "scenarios" / "default.toml"


def read_scenario_file(path: str | Path) -> Scenario:
    """Read and validate a scenario file from disk."""
    return parse_scenario_toml(read_text(path, error=ConfigFileError, kind="scenario file"), source=str(path))

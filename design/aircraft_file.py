"""The aircraft file: shared contract 1 (read by ``design/`` and ``hil/``).

A TOML file holding the linear longitudinal model, signal names and units,
trim, actuator limits and envelope, the designer's per-channel choices and,
optionally, printed reference values and simulator settings. It is validated
once, here, when it is read: every rule broken gets one message naming the
key, the value seen and what is allowed.

Layout (see ``design/aircraft/paper.toml`` for a complete example)::

    format_version = 1
    name = "paper-1985"                      # short, filename-safe
    description = "..."

    [model]                                  # x' = F x + G u,  y = H x
    F = [[...], ...]                         # n x n
    G = [[...], ...]                         # n x m
    H = [[...], ...]                         # m x n   (square plant: m outputs, m inputs)
    state_names = ["v", "alpha", "q", "theta"]
    state_units = ["V0", "rad", "rad/s", "rad"]

    [[inputs]]                               # one per column of G, in order
    name = "elevator"                        # actuator
    unit = "rad"                             # engineering unit on the wire
    model_unit = "rad"                       # unit of the model variable
    per_model_unit = 1.0                     # engineering units per model unit
    trim = 0.0                               # engineering units
    min = -0.35                              # position limits, engineering units
    max = 0.35
    rate_limit_per_s = 1.0                   # engineering units per second
    sign = "positive trailing edge down"     # optional, documentation only

    [[outputs]]                              # one per row of H, in order
    name = "airspeed"
    unit = "m/s"
    model_unit = "V0"                        # model v is (V - V0) / V0
    per_model_unit = 201.0
    trim = 201.0
    min = 120.0                              # plausibility envelope, engineering units
    max = 300.0

    [[design.channels]]                      # one per output, in output order
    output = "airspeed"
    k = 0.1                                  # decoupler gain k_i (24)
    n = { coefficients = [1.0] }             # decoupler numerator n_i(s) (24)
    d = { roots = [-0.01, -0.005] }          # decoupler denominator d_i(s) (24)
    t = { roots = [-0.1] }                   # disturbance numerator t_i(s), Hurwitz (3)
    q = 50.0                                 # output weight q_i > 0 (2)

    [design]
    actuators = "in-model"                   # optional: "in-model" (default) or "ignore"

    [actuators.throttle]                     # optional, one per input (see design.actuators)
    kind = "lag"                             # "lag", "servo" or "direct"
    time_constant_s = 0.8                    # lag; a servo has natural_frequency_rad_s, damping
    delay_s = 0.0                            # transport delay (sampled loop only)

    [reference]                              # optional, read by design/ only
    [simulator]                              # optional, read by hil/ only

Rate and position limits of an actuator stay in its ``[[inputs]]`` table.
Migration: the older ``[simulator.actuators] <input>_time_constant_s = τ``
reads as ``[actuators.<input>] kind = "lag", time_constant_s = τ``; a file
that describes one actuator both ways is refused.

Engineering value = trim + per_model_unit * model value. Polynomials follow
:mod:`design.polynomials` (highest power first, or roots with a gain).
"""

from __future__ import annotations

import hashlib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, Literal

import msgspec
import numpy as np

from design import polynomials
from design.actuators import Actuator
from design.errors import MISSING, AircraftFileError, DesignError
from design.files import (
    Finite,
    NonEmpty,
    NonNegative,
    Positive,
    Table,
    allowed,
    decode,
    parse_toml,
    read_text,
)

FORMAT_VERSION = 1

# The tables of the file, as written. To add a key, add a field to the table
# that holds it; a key no table declares is refused (design.files).

#: A complex root pair ``[re, im]`` (both roots ``re ± j im`` are meant).
RootPair = allowed(Annotated[list[Finite], msgspec.Meta(min_length=2, max_length=2)], "a complex pair [re, im]")
Row = Annotated[list[Finite], msgspec.Meta(min_length=1)]
Matrix = allowed(Annotated[list[Row], msgspec.Meta(min_length=1)], "a matrix (a non-empty array of rows of numbers)")
Names = list[NonEmpty]
Printed = allowed(
    Annotated[str, msgspec.Meta(pattern=r"^[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?$")],
    "a decimal number written as a string (to keep its printed digits)",
)
PrintedList = Annotated[list[Printed], msgspec.Meta(min_length=1)]
FileName = allowed(
    Annotated[str, msgspec.Meta(pattern=r"^[A-Za-z0-9._-]+$")], "a filename-safe name (letters, digits, - _ .)"
)


class PolynomialTable(Table):
    """``{ coefficients = [...] }`` (highest power first) or ``{ roots = [...], gain = g }``."""

    coefficients: Row | None = None
    roots: list[Finite | RootPair] | None = None
    gain: Finite | None = None


class OutputTable(Table):
    """One ``[[outputs]]`` table: a measured output, ``min``/``max`` its plausibility envelope."""

    name: NonEmpty
    unit: NonEmpty
    trim: Finite
    min: Finite
    max: Finite
    model_unit: NonEmpty | None = None
    per_model_unit: Positive = 1.0
    sign: str = ""


class InputTable(OutputTable, kw_only=True):
    """One ``[[inputs]]`` table: an actuator, ``min``/``max`` its position limits."""

    rate_limit_per_s: Positive


class ModelTable(Table):
    """``[model]``: ``x' = F x + G u``, ``y = H x``."""

    F: Matrix
    G: Matrix
    H: Matrix
    state_names: Names
    state_units: Names


class ChannelTable(Table):
    """One ``[[design.channels]]`` table: the choices (24), (3), (2) of one channel."""

    output: NonEmpty
    k: Finite
    n: PolynomialTable
    d: PolynomialTable
    t: PolynomialTable
    q: allowed(Positive, "a finite number > 0 (the output weight; Q positive definite)")


class DesignTable(Table):
    """``[design]``: the designer's choices; ``actuators`` whether the design model has the actuators."""

    channels: list[ChannelTable]
    actuators: Literal["in-model", "ignore"] = "in-model"


class ActuatorTable(Table):
    """One ``[actuators.<input>]`` table: the dynamics of an input (:class:`design.actuators.Actuator`)."""

    kind: Literal["lag", "servo", "direct"] = "direct"
    time_constant_s: Positive | None = None
    natural_frequency_rad_s: Positive | None = None
    damping: Positive | None = None
    delay_s: NonNegative = 0.0


class DecouplerReference(Table):
    """``[[reference.decoupler]]``: a printed entry of ``N(s)`` (24)."""

    entry: allowed(Annotated[list[int], msgspec.Meta(min_length=2, max_length=2)], "[row, column], 1-based")
    gain: Printed
    numerator: PrintedList
    denominator_roots: list[Printed] = msgspec.field(default_factory=list)


class ControlReference(Table):
    """``[[reference.control]]``: a printed ``a_i / c_i`` (12)."""

    channel: int
    gain: Printed
    numerator: PrintedList
    denominator: PrintedList


class OutputReference(Table):
    """``[[reference.output]]``: a printed ``c_i / p_i`` (21)."""

    channel: int
    numerator: PrintedList
    denominator: PrintedList


class ReferenceTable(Table):
    """``[reference]``: printed values (read by :mod:`design.reference`)."""

    source: str = ""
    note: str = ""
    decoupler: list[DecouplerReference] = msgspec.field(default_factory=list)
    control: list[ControlReference] = msgspec.field(default_factory=list)
    output: list[OutputReference] = msgspec.field(default_factory=list)


class AircraftTable(Table):
    """The whole file. ``[simulator]`` is the simulator's table, checked by ``hil`` (``hil.settings``)."""

    format_version: int
    name: FileName
    model: ModelTable
    inputs: list[InputTable]
    outputs: list[OutputTable]
    design: DesignTable
    description: str = ""
    reference: ReferenceTable = msgspec.field(default_factory=ReferenceTable)
    simulator: dict[str, Any] = msgspec.field(default_factory=dict)
    actuators: dict[str, ActuatorTable] = msgspec.field(default_factory=dict)


@dataclass(frozen=True)
class Signal:
    """A plant input (actuator) or output (measurement).

    Engineering value = ``trim + per_model_unit * model_value``. For inputs,
    ``min``/``max`` are position limits and ``rate_limit_per_s`` the rate
    limit; for outputs, ``min``/``max`` are the plausibility envelope.
    """

    name: str
    unit: str
    model_unit: str
    per_model_unit: float
    trim: float
    min: float
    max: float
    rate_limit_per_s: float | None = None
    sign: str = ""


@dataclass(frozen=True)
class ChannelChoice:
    """The designer's choices for one decoupled channel (24), (3), (2)."""

    output: str
    k: float
    n: np.ndarray
    d: np.ndarray
    t: np.ndarray
    q: float


@dataclass(frozen=True)
class Aircraft:
    """A validated aircraft/design file."""

    name: str
    description: str
    F: np.ndarray
    G: np.ndarray
    H: np.ndarray
    state_names: tuple[str, ...]
    state_units: tuple[str, ...]
    inputs: tuple[Signal, ...]
    outputs: tuple[Signal, ...]
    channels: tuple[ChannelChoice, ...]
    reference: Mapping[str, Any] = field(default_factory=dict)
    simulator: Mapping[str, Any] = field(default_factory=dict)
    source: str = "<string>"
    text_sha256: str = ""
    actuators: tuple[Actuator, ...] = ()
    design_actuators: str = "in-model"

    def input(self, name: str) -> Signal:
        return _by_name(self.inputs, name, "inputs", self.source)

    def output(self, name: str) -> Signal:
        return _by_name(self.outputs, name, "outputs", self.source)


def _by_name(signals: tuple[Signal, ...], name: str, where: str, source: str) -> Signal:
    for signal in signals:
        if signal.name == name:
            return signal
    names = [s.name for s in signals]
    raise AircraftFileError(source, f"{where}[].name", name, f"one of {names}", problem=f"no signal named {name!r}")


def read_aircraft_file(path: str | Path) -> Aircraft:
    """Read and validate an aircraft file from disk."""
    return parse_aircraft(read_text(path, error=AircraftFileError, kind="aircraft file"), source=str(path))


def builtin_aircraft_path(name: str = "paper") -> Path:
    """Path of an aircraft file shipped in ``design/aircraft/``."""
    path = Path(__file__).parent / "aircraft" / f"{name}.toml"
    if not path.is_file():
        shipped = sorted(p.stem for p in path.parent.glob("*.toml"))
        raise AircraftFileError(str(path), "", name, f"a shipped aircraft, one of {shipped}",
                                problem=f"no built-in aircraft {name!r}; shipped: {shipped}")
    return path


def parse_aircraft(text: str, *, source: str = "<string>") -> Aircraft:
    """Parse and validate the TOML text of an aircraft file."""
    data = parse_toml(text, source=source, error=AircraftFileError)
    version = data.get("format_version")
    if version != FORMAT_VERSION:  # before the layout: another version may have another one
        raise AircraftFileError(source, "format_version", version if "format_version" in data else MISSING,
                                f"{FORMAT_VERSION} (the format this software reads)")
    table = decode(data, AircraftTable, source=source, error=AircraftFileError)
    rules = _Rules(source)
    fields = rules.aircraft(table)
    return Aircraft(
        **fields,
        actuators=_actuators(source, table, data, fields["inputs"]),
        design_actuators=table.design.actuators,
        reference=data.get("reference", {}),
        simulator=data.get("simulator", {}),
        source=source,
        text_sha256=hashlib.sha256(text.encode("utf-8")).hexdigest(),
    )


def polynomial(table: PolynomialTable, key: str, *, source: str,
               error: type[AircraftFileError] | Any = AircraftFileError) -> np.ndarray:
    """The read-only coefficients (highest power first) of a decoded :class:`PolynomialTable` at ``key``."""
    if (table.coefficients is None) == (table.roots is None):
        raise error(source, key, msgspec.structs.asdict(table),
                    "{ coefficients = [...] } or { roots = [...], gain = g }",
                    problem="needs exactly one of coefficients and roots")
    if table.coefficients is not None:
        if table.gain is not None:
            raise error(source, f"{key}.gain", table.gain, "a gain only with roots (coefficients carry their own)")
        poly = np.array(table.coefficients, dtype=float)
    else:
        roots: list[complex] = []
        for root in table.roots or ():
            if isinstance(root, list):
                roots += [complex(root[0], root[1]), complex(root[0], -root[1])]
            else:
                roots.append(complex(root))
        poly = polynomials.from_roots(roots, 1.0 if table.gain is None else table.gain)
    poly = polynomials.trim(poly)
    if not np.any(poly):
        raise error(source, key, msgspec.structs.asdict(table), "a non-zero polynomial",
                    problem="is the zero polynomial")
    poly.setflags(write=False)
    return poly


def matrix(rows: list[list[float]], key: str, shape: tuple[int | None, int | None], *, source: str,
           error: type[AircraftFileError] | Any = AircraftFileError) -> np.ndarray:
    """The read-only matrix of decoded ``rows`` at ``key``, of ``shape`` (``None``: any size there)."""
    widths = sorted({len(r) for r in rows})
    if len(widths) > 1:
        raise error(source, key, rows, "rows of equal length", problem=f"rows have different lengths {widths}")
    got = (len(rows), widths[0] if widths else 0)
    want = tuple(g if w is None else w for g, w in zip(got, shape, strict=True))
    if got != want:
        raise error(source, key, rows, f"a {want[0]}x{want[1]} matrix", problem=f"shape {got[0]}x{got[1]}")
    out = np.array(rows, dtype=float).reshape(got)
    out.setflags(write=False)
    return out


class _Rules:
    """The rules between keys, checked after decoding; each broken one raises the file error."""

    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, key: str, value: Any, allowed_text: str, problem: str | None = None) -> AircraftFileError:
        return AircraftFileError(self.source, key, value, allowed_text, problem=problem)

    def matrix(self, rows: list[list[float]], key: str, shape: tuple[int | None, int | None]) -> np.ndarray:
        return matrix(rows, key, shape, source=self.source)

    def names(self, names: list[str], key: str, count: int) -> tuple[str, ...]:
        if len(names) != count:
            raise self.fail(key, names, f"{count} names (one per state)")
        return tuple(names)

    def signals(self, tables: list[OutputTable], key: str, count: int, what: str) -> tuple[Signal, ...]:
        if len(tables) != count:
            raise self.fail(key, len(tables), f"{count} [[{key}]] tables (one per {what})",
                            problem=f"{len(tables)} [[{key}]] tables")
        out = []
        for i, table in enumerate(tables):
            where = f"{key}[{i}]"
            if not table.min < table.max:
                raise self.fail(f"{where}.min", table.min, f"below max = {table.max}")
            if not table.min <= table.trim <= table.max:
                raise self.fail(f"{where}.trim", table.trim, f"within [min, max] = [{table.min}, {table.max}]")
            out.append(Signal(
                name=table.name,
                unit=table.unit,
                model_unit=table.unit if table.model_unit is None else table.model_unit,
                per_model_unit=table.per_model_unit,
                trim=table.trim,
                min=table.min,
                max=table.max,
                rate_limit_per_s=getattr(table, "rate_limit_per_s", None),
                sign=table.sign,
            ))
        names = [s.name for s in out]
        if len(set(names)) != len(names):
            raise self.fail(key, names, "unique names", problem=f"names repeat: {names}")
        return tuple(out)

    def channels(self, tables: list[ChannelTable], outputs: tuple[Signal, ...]) -> tuple[ChannelChoice, ...]:
        key = "design.channels"
        if len(tables) != len(outputs):
            raise self.fail(key, len(tables), f"{len(outputs)} [[design.channels]] tables (one per output)",
                            problem=f"{len(tables)} [[design.channels]] tables")
        out = []
        for i, (table, signal) in enumerate(zip(tables, outputs, strict=True)):
            where = f"{key}[{i}]"
            if table.output != signal.name:
                raise self.fail(f"{where}.output", table.output, f"{signal.name!r} (output {i}, in output order)")
            if table.k == 0.0:
                raise self.fail(f"{where}.k", table.k, "a non-zero number")
            t = polynomial(table.t, f"{where}.t", source=self.source)
            if not polynomials.is_hurwitz(t):
                raise self.fail(f"{where}.t", t.tolist(), "a Hurwitz polynomial (every root with negative real part)",
                                problem=f"not Hurwitz: roots are {np.round(np.roots(t), 6).tolist()}")
            n = polynomial(table.n, f"{where}.n", source=self.source)
            d = polynomial(table.d, f"{where}.d", source=self.source)
            out.append(ChannelChoice(output=table.output, k=table.k, n=n, d=d, t=t, q=table.q))
        return tuple(out)

    def reference(self, table: ReferenceTable, size: int) -> None:
        indices = [(f"reference.decoupler[{i}].entry[{j}]", v) for i, e in enumerate(table.decoupler)
                   for j, v in enumerate(e.entry)]
        indices += [(f"reference.{kind}[{i}].channel", e.channel) for kind in ("control", "output")
                    for i, e in enumerate(getattr(table, kind))]
        for key, index in indices:
            if not 1 <= index <= size:
                raise self.fail(key, index, f"an integer from 1 to {size} (1-based, as printed)")

    def aircraft(self, table: AircraftTable) -> dict[str, Any]:
        model = table.model
        F = self.matrix(model.F, "model.F", (None, None))
        n = F.shape[0]
        if F.shape[1] != n:
            raise self.fail("model.F", model.F, "a square matrix", problem=f"shape {F.shape[0]}x{F.shape[1]}")
        G = self.matrix(model.G, "model.G", (n, None))
        m = G.shape[1]
        H = self.matrix(model.H, "model.H", (m, n))
        outputs = self.signals(table.outputs, "outputs", m, "row of model.H")
        self.reference(table.reference, m)
        return {
            "name": table.name,
            "description": table.description,
            "F": F,
            "G": G,
            "H": H,
            "state_names": self.names(model.state_names, "model.state_names", n),
            "state_units": self.names(model.state_units, "model.state_units", n),
            "inputs": self.signals(table.inputs, "inputs", m, "column of model.G"),
            "outputs": outputs,
            "channels": self.channels(table.design.channels, outputs),
        }


# --- Actuator descriptions (issue 19): [actuators.<input>], [design] actuators, legacy [simulator.actuators] ---

_LEGACY_SUFFIX = "_time_constant_s"


def _actuators(source: str, table: AircraftTable, data: Mapping[str, Any],
               inputs: tuple[Signal, ...]) -> tuple[Actuator, ...]:
    """One :class:`Actuator` per input (``"direct"`` where none is described), limits from ``[[inputs]]``."""
    names = [s.name for s in inputs]
    for name in table.actuators:
        if name not in names:
            raise AircraftFileError(source, f"actuators.{name}", name, f"an input name, one of {names}",
                                    problem=f"{name!r} is not an input of the aircraft")
    legacy = _legacy_lags(source, data, names)
    out = []
    for signal in inputs:
        where = f"actuators.{signal.name}"
        described = table.actuators.get(signal.name)
        if described is not None and signal.name in legacy:
            raise AircraftFileError(
                source, where, msgspec.structs.asdict(described),
                f"one description: [{where}] (the older simulator.actuators.{signal.name}{_LEGACY_SUFFIX} "
                f"reads as kind = \"lag\", time_constant_s = ...)",
                problem=f"the actuator is described twice: here and as "
                        f"simulator.actuators.{signal.name}{_LEGACY_SUFFIX}",
            )
        if described is None:
            described = (ActuatorTable(kind="lag", time_constant_s=legacy[signal.name]) if signal.name in legacy
                         else ActuatorTable())
        try:
            out.append(Actuator(
                name=signal.name, kind=described.kind, time_constant_s=described.time_constant_s,
                natural_frequency_rad_s=described.natural_frequency_rad_s, damping=described.damping,
                delay_s=described.delay_s, rate_limit_per_s=signal.rate_limit_per_s, min=signal.min,
                max=signal.max, trim=signal.trim,
            ))
        except DesignError as exc:
            raise AircraftFileError(source, where, msgspec.structs.asdict(described),
                                    "a lag (time_constant_s), a servo (natural_frequency_rad_s, damping) or direct",
                                    problem=str(exc)) from exc
    return tuple(out)


def _legacy_lags(source: str, data: Mapping[str, Any], names: list[str]) -> dict[str, float]:
    """``[simulator.actuators] <input>_time_constant_s`` (the older layout), by input name."""
    simulator = data.get("simulator", {})
    table = simulator.get("actuators", {}) if isinstance(simulator, Mapping) else {}
    if not isinstance(table, Mapping):
        raise AircraftFileError(source, "simulator.actuators", table, "a table")
    out = {}
    for key, value in table.items():
        name = key[: -len(_LEGACY_SUFFIX)] if key.endswith(_LEGACY_SUFFIX) else None
        if name not in names:
            raise AircraftFileError(source, f"simulator.actuators.{key}", value,
                                    f"one of {[n + _LEGACY_SUFFIX for n in names]}", problem="unknown key")
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0.0 < value < float("inf"):
            raise AircraftFileError(source, f"simulator.actuators.{key}", value, "a finite number > 0 (seconds)")
        out[name] = float(value)
    return out

"""The controller file: shared contract 2 (written by ``design/``, read by the loop, attached to run logs).

A JSON document (layout in ``docs/CONTRACTS.md``)::

    format          "hil-autopilot/controller"
    format_version  2 (files of version 1 still read: no actuators, no assessment)
    sha256          SHA-256 (hex) of the canonical JSON of the document without "sha256"
                    (sorted keys, separators "," and ":", ASCII, no NaN/Infinity)
    software_version, aircraft {name, source, text_sha256}
    inputs          the measured outputs, in order: name, unit, per_model_unit, trim, min, max
    outputs         the actuators, in order: ... and rate_limit_per_s
    rate_hz
    continuous      A, B, C, D of K(s) = N(s) diag(a_i/c_i) (minimal)
    discrete        A, B, C, D, dt_s, method "tustin", prewarp_rad_s (null: none)
    design          plant {F, G, H, state_names, state_units, delta, det_G0}, decoupler,
                    channels [{output, k, n, d, t, q, psi, m, p, a, b, c, J}], tolerances
    predicted       closed-loop poles (designed / hidden, [re, im]), stability, coupling,
                    step and impulse metrics per channel (of the design model)
    actuators       (v2) per actuator: name, kind, time_constant_s, natural_frequency_rad_s,
                    damping, delay_s (design.actuators.Actuator; limits are in "outputs")
    assessment      (v2) the loop as it flies (design.assessment): verdict, reasons, margins,
                    disk margins, authority, hidden modes; design.actuators says whether the
                    design model had the actuators ("in-model") or not ("ignore"), and
                    design.channels the choices used (with design.added_poles when raised)

Semantics: controller input ``e_i = (setpoint_i - measured_i) / per_model_unit_i``
(model units); output ``u_j`` is actuator ``j``'s deviation from trim in model
units; per tick ``u[k] = C x[k] + D e[k]``, ``x[k+1] = A x[k] + B e[k]``.
Polynomials are coefficient lists, highest power first (:mod:`design.polynomials`).
The plant model travels in the file so prediction and analysis need nothing else.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, Literal

import msgspec
import numpy as np

from design.actuators import Actuator
from design.aircraft_file import Signal, matrix
from design.assessment import VERDICTS
from design.discretize import RATE_RANGE_HZ
from design.errors import MISSING, ControllerFileError, DesignError
from design.files import (
    Finite,
    NonEmpty,
    Positive,
    Table,
    decode,
    parse_json,
    read_text,
)

if TYPE_CHECKING:
    from design.pipeline import ControllerDesign

FORMAT = "hil-autopilot/controller"
FORMAT_VERSION = 2
#: Versions this software reads (1: before actuators and the assessment).
READABLE_VERSIONS = (1, 2)
DISCRETIZATION_METHOD = "tustin"
#: Relative tolerance of the ``dt_s == 1 / rate_hz`` consistency check.
DT_CONSISTENCY_RTOL = 1e-9


# The document's layout (what the reader takes; the writer is controller_document).
Matrix = list[list[Finite]]
Coefficients = list[Finite]


class SignalEntry(Table):
    """An entry of ``inputs`` (a measured output)."""

    name: NonEmpty
    unit: str
    per_model_unit: Positive
    trim: Finite
    min: Finite
    max: Finite
    model_unit: str | None = None
    sign: str = ""


class ActuatorEntry(SignalEntry, kw_only=True):
    """An entry of ``outputs`` (an actuator)."""

    rate_limit_per_s: Positive


class Realization(Table):
    """``continuous``: ``A, B, C, D``."""

    A: Matrix
    B: Matrix
    C: Matrix
    D: Matrix


class DiscreteRealization(Realization, kw_only=True):
    """``discrete``: ``A, B, C, D`` for ``dt_s`` by ``method``."""

    dt_s: Positive
    method: Literal["tustin"]
    prewarp_rad_s: Positive | None


class PlantEntry(Table):
    """``design.plant``: the linear plant in model units."""

    F: Matrix
    G: Matrix
    H: Matrix
    state_names: list[str]
    state_units: list[str]
    delta: Coefficients
    det_G0: Coefficients


class DesignEntry(Table):
    """``design``: the designer's inputs and the intermediate results (kept as written)."""

    plant: PlantEntry
    decoupler: list[Any]
    channels: list[dict[str, Any]]
    tolerances: dict[str, Any]
    actuators: Literal["in-model", "ignore"] = "ignore"
    added_poles: list[list[float]] = msgspec.field(default_factory=list)


class ActuatorDescription(Table):
    """``actuators[]`` (v2): one actuator's dynamics (:class:`design.actuators.Actuator`); limits are in ``outputs``."""

    name: str
    kind: Literal["lag", "servo", "direct"]
    time_constant_s: Positive | None
    natural_frequency_rad_s: Positive | None
    damping: Positive | None
    delay_s: Annotated[float, msgspec.Meta(ge=0.0)]


class AircraftEntry(Table):
    """``aircraft``: which aircraft file the controller was designed from."""

    name: str
    source: str
    text_sha256: str


class ControllerDocument(Table):
    """The whole document."""

    format: str
    format_version: int
    sha256: str
    software_version: str
    aircraft: AircraftEntry
    inputs: Annotated[list[SignalEntry], msgspec.Meta(min_length=1)]
    outputs: Annotated[list[ActuatorEntry], msgspec.Meta(min_length=1)]
    rate_hz: Positive
    continuous: Realization
    discrete: DiscreteRealization
    design: DesignEntry
    predicted: dict[str, Any]
    actuators: list[ActuatorDescription] = msgspec.field(default_factory=list)
    assessment: dict[str, Any] | None = None


@dataclass(frozen=True)
class ControllerFile:
    """A validated controller file. Matrices are read-only ``numpy`` arrays.

    ``A, B, C, D`` are the discrete realization for ``dt_s`` and ``Ac, Bc,
    Cc, Dc`` the continuous one; ``inputs`` are the measured outputs
    (controller inputs), ``outputs`` the actuators (controller outputs, with
    rate limits); ``plant_F, plant_G, plant_H`` the linear plant in model units.
    """

    sha256: str
    format_version: int
    rate_hz: float
    dt_s: float
    prewarp_rad_s: float | None
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    Ac: np.ndarray
    Bc: np.ndarray
    Cc: np.ndarray
    Dc: np.ndarray
    inputs: tuple[Signal, ...]
    outputs: tuple[Signal, ...]
    plant_F: np.ndarray
    plant_G: np.ndarray
    plant_H: np.ndarray
    aircraft_name: str
    source: str
    document: dict[str, Any]
    actuators: tuple[Actuator, ...] = ()
    verdict: str | None = None

    @property
    def order(self) -> int:
        """Number of controller states."""
        return self.A.shape[0]


def canonical_json(document: Mapping[str, Any]) -> str:
    """The canonical text the hash is taken of: sorted keys, no spaces, ASCII, no NaN."""
    try:
        return json.dumps(document, sort_keys=True, separators=(",", ":"), ensure_ascii=True, allow_nan=False)
    except (TypeError, ValueError) as exc:
        raise ControllerFileError("<controller document>", "", problem=f"not plain JSON: {exc}") from exc


def content_hash(document: Mapping[str, Any]) -> str:
    """SHA-256 (hex) of :func:`canonical_json` of ``document`` without its ``sha256`` key."""
    body = {k: v for k, v in document.items() if k != "sha256"}
    return hashlib.sha256(canonical_json(body).encode("ascii")).hexdigest()


def _software_version() -> str:
    try:
        return metadata.version("hil-autopilot")
    except metadata.PackageNotFoundError:
        return "unknown (running from a source tree, not installed)"


def _matrix(a: np.ndarray) -> list[list[float]]:
    return [[float(x) for x in row] for row in np.atleast_2d(np.asarray(a, dtype=float))]


def _poly(p: np.ndarray) -> list[float]:
    return [float(x) for x in np.asarray(p, dtype=float)]


def _complex_list(values: np.ndarray) -> list[list[float]]:
    ordered = sorted((complex(v) for v in values), key=lambda z: (z.real, z.imag))
    return [[z.real, z.imag] for z in ordered]


def _signal(signal: Signal, *, actuator: bool) -> dict[str, Any]:
    out: dict[str, Any] = {
        "name": signal.name,
        "unit": signal.unit,
        "model_unit": signal.model_unit,
        "per_model_unit": signal.per_model_unit,
        "trim": signal.trim,
        "min": signal.min,
        "max": signal.max,
        "sign": signal.sign,
    }
    if actuator:
        out["rate_limit_per_s"] = signal.rate_limit_per_s
    return out


_ACTUATOR_FIELDS = ("kind", "time_constant_s", "natural_frequency_rad_s", "damping", "delay_s")


def _actuator(actuator: Actuator) -> dict[str, Any]:
    return {"name": actuator.name, **{k: getattr(actuator, k) for k in _ACTUATOR_FIELDS}}


def _metrics(metrics: Any) -> dict[str, Any]:
    return {
        "final": metrics.final,
        "peak": metrics.peak,
        "overshoot_pct": metrics.overshoot_pct,
        "settling_time_s": metrics.settling_time_s,
        "settled": bool(metrics.settled),
        "peak_actuator_model": list(metrics.peak_actuator),
        "horizon_s": metrics.horizon_s,
    }


def controller_document(design: ControllerDesign) -> dict[str, Any]:
    """The JSON-able controller file of a :class:`design.pipeline.ControllerDesign`, ``sha256`` included."""
    aircraft = design.aircraft
    transfer = design.transfer
    verification = design.verification
    channels = []
    for choice, channel in zip(design.choices or aircraft.channels, design.channels, strict=True):
        channels.append(
            {
                "output": choice.output,
                "k": choice.k,
                "n": _poly(choice.n),
                "d": _poly(choice.d),
                "t": _poly(choice.t),
                "q": choice.q,
                "psi": _poly(channel.plant.psi),
                "m": _poly(channel.plant.m),
                "cancelled": _poly(channel.plant.cancelled),
                "p": _poly(channel.p),
                "a": _poly(channel.a),
                "b": _poly(channel.b),
                "c": _poly(channel.c),
                "J": channel.J,
            }
        )
    body: dict[str, Any] = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "software_version": _software_version(),
        "aircraft": {"name": aircraft.name, "source": aircraft.source, "text_sha256": aircraft.text_sha256},
        "inputs": [_signal(s, actuator=False) for s in aircraft.outputs],
        "outputs": [_signal(s, actuator=True) for s in aircraft.inputs],
        "rate_hz": design.rate_hz,
        "continuous": {k: _matrix(getattr(design.continuous, k)) for k in "ABCD"},
        "discrete": {
            **{k: _matrix(getattr(design.discrete, k)) for k in "ABCD"},
            "dt_s": design.dt_s,
            "method": DISCRETIZATION_METHOD,
            "prewarp_rad_s": design.prewarp_rad_s,
        },
        "design": {
            "plant": {
                "F": _matrix(aircraft.F),
                "G": _matrix(aircraft.G),
                "H": _matrix(aircraft.H),
                "state_names": list(aircraft.state_names),
                "state_units": list(aircraft.state_units),
                "delta": _poly(transfer.delta),
                "det_G0": _poly(transfer.det_G0),
            },
            "decoupler": [[{"num": _poly(e.num), "den": _poly(e.den)} for e in row] for row in design.decoupler],
            "channels": channels,
            "tolerances": dict(design.tolerances),
            "actuators": design.actuator_mode,
            "added_poles": [list(p) for p in design.added_poles],
        },
        "actuators": [_actuator(a) for a in aircraft.actuators],
        "assessment": design.assessment.as_dict() if design.assessment is not None else None,
        "predicted": {
            "poles_designed": [_complex_list(p) for p in verification.designed_poles],
            "poles_hidden": _complex_list(verification.hidden_poles),
            "continuous_stable": verification.stable,
            "discrete_spectral_radius": verification.discrete_spectral_radius,
            "coupling_per_unit_step": verification.coupling,
            "step_per_unit_setpoint": [_metrics(m) for m in verification.step],
            "impulse_per_unit_e0": [_metrics(m) for m in verification.impulse],
        },
    }
    canonical_json(body)
    return {**body, "sha256": content_hash(body)}


def write_controller_file(path: str | Path, document: Mapping[str, Any], *, overwrite: bool = False) -> Path:
    """Validate ``document`` and write it as indented JSON; refuse an existing file unless ``overwrite``."""
    path = Path(path)
    text = json.dumps(document, sort_keys=True, indent=2, allow_nan=False) + "\n"
    parse_controller_document(text, source=str(path))
    if path.exists() and not overwrite:
        raise ControllerFileError(
            str(path), "", problem="exists; pass overwrite=True (--force on the command line) to replace it"
        )
    try:
        with path.open("w" if overwrite else "x", encoding="utf-8") as handle:
            handle.write(text)
    except FileExistsError as exc:
        raise ControllerFileError(str(path), "", problem="appeared while writing; not overwritten") from exc
    except OSError as exc:
        raise ControllerFileError(str(path), "", problem=f"cannot write controller file: {exc.strerror}") from exc
    return path


def read_controller_file(path: str | Path) -> ControllerFile:
    """Read and validate a controller file from disk."""
    text = read_text(path, error=ControllerFileError, kind="controller file")
    return parse_controller_document(text, source=str(path))


def parse_controller_document(text: str, *, source: str) -> ControllerFile:
    """Parse and validate the JSON text of a controller file (format, version, hash, shapes)."""
    return _Reader(source).controller(parse_json(text, source=source, error=ControllerFileError))


class _Reader:
    """Checks a decoded document: the header first, then the layout (msgspec), then the shapes."""

    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, key: str, value: Any, allowed: str, problem: str | None = None) -> ControllerFileError:
        return ControllerFileError(self.source, key, value, allowed, problem=problem)

    def header(self, document: Any) -> str:
        """Check format, version and hash before the layout (another version may have another layout)."""
        if not isinstance(document, dict):
            raise self.fail("", document, "a JSON object", problem=f"the document is a {type(document).__name__}")
        fmt = document.get("format", MISSING)
        if fmt != FORMAT:
            raise self.fail("format", fmt, repr(FORMAT))
        version = document.get("format_version", MISSING)
        if version not in READABLE_VERSIONS:
            problem = None if version is MISSING else f"got {version!r}, this software reads {list(READABLE_VERSIONS)}"
            raise self.fail("format_version", version, str(list(READABLE_VERSIONS)), problem=problem)
        stated = document.get("sha256", MISSING)
        actual = content_hash(document)
        if stated != actual:
            raise self.fail(
                "sha256", stated, f"the hash of the content, {actual!r}",
                problem=None if stated is MISSING else
                f"file says {stated!r} but its content hashes to {actual!r}: the file was edited or damaged",
            )
        return actual

    def realization(self, table: Realization, kind: str, ny: int, nu: int) -> tuple[np.ndarray, ...]:
        A = matrix(table.A, f"{kind}.A", (None, None), source=self.source, error=ControllerFileError)
        n = A.shape[0]
        if A.shape[1] != n:
            raise self.fail(f"{kind}.A", table.A, "a square matrix", problem=f"shape {A.shape[0]}x{A.shape[1]}")
        return (
            A,
            matrix(table.B, f"{kind}.B", (n, ny), source=self.source, error=ControllerFileError),
            matrix(table.C, f"{kind}.C", (nu, n), source=self.source, error=ControllerFileError),
            matrix(table.D, f"{kind}.D", (nu, ny), source=self.source, error=ControllerFileError),
        )

    def controller(self, document: Any) -> ControllerFile:
        sha256 = self.header(document)
        doc = decode(document, ControllerDocument, source=self.source, error=ControllerFileError)
        inputs = tuple(_signal_of(entry) for entry in doc.inputs)
        outputs = tuple(_signal_of(entry) for entry in doc.outputs)
        lo, hi = RATE_RANGE_HZ
        if not lo <= doc.rate_hz <= hi:
            raise self.fail("rate_hz", doc.rate_hz, f"{lo:g}..{hi:g} Hz")
        ny, nu = len(inputs), len(outputs)
        A, B, C, D = self.realization(doc.discrete, "discrete", ny, nu)
        Ac, Bc, Cc, Dc = self.realization(doc.continuous, "continuous", ny, nu)
        dt_s = doc.discrete.dt_s
        if abs(dt_s * doc.rate_hz - 1.0) > DT_CONSISTENCY_RTOL:
            raise self.fail("discrete.dt_s", dt_s, f"1 / rate_hz = {1.0 / doc.rate_hz!r}")
        plant = doc.design.plant
        F = matrix(plant.F, "design.plant.F", (None, None), source=self.source, error=ControllerFileError)
        if F.shape[1] != F.shape[0]:
            raise self.fail("design.plant.F", plant.F, "a square matrix", problem=f"shape {F.shape[0]}x{F.shape[1]}")
        G = matrix(plant.G, "design.plant.G", (F.shape[0], nu), source=self.source, error=ControllerFileError)
        H = matrix(plant.H, "design.plant.H", (ny, F.shape[0]), source=self.source, error=ControllerFileError)
        return ControllerFile(
            sha256=sha256,
            format_version=doc.format_version,
            rate_hz=doc.rate_hz,
            dt_s=dt_s,
            prewarp_rad_s=doc.discrete.prewarp_rad_s,
            A=A, B=B, C=C, D=D,
            Ac=Ac, Bc=Bc, Cc=Cc, Dc=Dc,
            inputs=inputs,
            outputs=outputs,
            plant_F=F, plant_G=G, plant_H=H,
            aircraft_name=doc.aircraft.name,
            source=self.source,
            document=document,
            actuators=self.actuators(doc, outputs),
            verdict=self.verdict(doc),
        )

    def actuators(self, doc: ControllerDocument, outputs: tuple[Signal, ...]) -> tuple[Actuator, ...]:
        """``actuators`` (v2): one per output (actuator), with the limits of ``outputs``; none in a v1 file."""
        if doc.format_version < 2:
            return ()
        if len(doc.actuators) != len(outputs):
            raise self.fail("actuators", len(doc.actuators), f"{len(outputs)} actuators (one per output)")
        out = []
        for i, (entry, signal) in enumerate(zip(doc.actuators, outputs, strict=True)):
            where = f"actuators[{i}]"
            if entry.name != signal.name:
                raise self.fail(f"{where}.name", entry.name, f"{signal.name!r} (output {i}, in output order)")
            try:
                out.append(Actuator(name=signal.name, **{k: getattr(entry, k) for k in _ACTUATOR_FIELDS},
                                    rate_limit_per_s=signal.rate_limit_per_s, min=signal.min, max=signal.max,
                                    trim=signal.trim))
            except DesignError as exc:
                raise self.fail(where, msgspec.structs.asdict(entry), "a valid actuator", problem=str(exc)) from exc
        return tuple(out)

    def verdict(self, doc: ControllerDocument) -> str | None:
        """``assessment.verdict`` (v2), or None for a file without an assessment."""
        if doc.assessment is None:
            return None
        verdict = doc.assessment.get("verdict", MISSING)
        if verdict not in VERDICTS:
            raise self.fail("assessment.verdict", verdict, str(list(VERDICTS)))
        return verdict


def _signal_of(entry: SignalEntry) -> Signal:
    return Signal(
        name=entry.name,
        unit=entry.unit,
        model_unit=entry.unit if entry.model_unit is None else entry.model_unit,
        per_model_unit=entry.per_model_unit,
        trim=entry.trim,
        min=entry.min,
        max=entry.max,
        rate_limit_per_s=getattr(entry, "rate_limit_per_s", None),
        sign=entry.sign,
    )

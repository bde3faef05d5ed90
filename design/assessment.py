"""The design judged against the aircraft as it flies: margins, authority, hidden modes, verdict.

Whatever the design model was (rigid or with actuators,
:func:`design.pipeline.design_plant`), the loop judged here is the discrete
controller against the sampled plant *with* every actuator's dynamics and
transport delay (:func:`design.loop.sampled_plant`):

1. stability: spectral radius of that loop;
2. margins (:mod:`design.margins`) per channel, broken at the plant input and
   at the plant output, and the disk margin of the whole loop; the loop's
   own delay ``loop_delay_s`` is subtracted from the delay margins;
3. authority: for a reference step on each output (default 1 m/s for an
   output in m/s, 1° for one in rad, 1 unit otherwise), the peak command
   deviation of each actuator up and down and its peak rate, from the
   linear sampled loop, against the headroom ``max - trim``, ``trim - min``
   and the rate limit; the largest step that stays linear is the step times
   the smallest ratio limit / peak;
4. hidden modes: the closed-loop modes ``N`` cancels (eigenvalues of the
   design-model loop not moved by the regulator), with damping
   ``ζ = -Re λ / |λ|`` and time constant ``1 / |Re λ|``; flagged when slow
   or lightly damped;
5. the verdict: ``"do not fly"`` when the loop with the actuators is
   unstable or a channel's delay margin is used up by the loop delay;
   ``"fly with care"`` when a margin is below its threshold, a step
   saturates an actuator, or a hidden mode is flagged; else ``"fly"``;
   with the reasons.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from design.errors import DesignError
from design.loop import closed_loop_matrix, sampled_plant, spectral_radius
from design.margins import DiskMargin, LoopMargins, disk_margin, loop_grid, loop_margins

if TYPE_CHECKING:
    from design.pipeline import ControllerDesign

VERDICTS = ("fly", "fly with care", "do not fly")
#: Most ticks an authority step is simulated for.
MAX_STEP_TICKS = 20000


@dataclass(frozen=True)
class AssessmentOptions:
    """Thresholds and inputs of :func:`assess`, validated when built.

    ``loop_delay_s`` (default 0): the loop's own transport delay (measured
    telemetry to command plus sensor delays), subtracted from the delay
    margins. ``steps_eng``: the reference step per output in its engineering
    unit (default None: 1 m/s, 1° = 0.01745 rad, else 1). ``min_gain_margin_db``
    (6 dB), ``min_phase_margin_deg`` (45°), ``min_delay_margin_ticks`` (2 ticks
    left after the loop delay), ``min_disk_alpha`` (0.33: about ±2.9 dB and
    ±19° in every channel at once): below any, "fly with care".
    ``slow_time_constant_s`` (30 s) and ``light_damping`` (0.2): a hidden mode
    slower or less damped is flagged. ``strict`` (False): a step that
    saturates raises DesignError instead of a warning.
    """

    loop_delay_s: float = 0.0
    steps_eng: tuple[float, ...] | None = None
    min_gain_margin_db: float = 6.0
    min_phase_margin_deg: float = 45.0
    min_delay_margin_ticks: float = 2.0
    min_disk_alpha: float = 0.33
    slow_time_constant_s: float = 30.0
    light_damping: float = 0.2
    strict: bool = False

    def __post_init__(self) -> None:
        for key in ("loop_delay_s", "min_gain_margin_db", "min_phase_margin_deg", "min_delay_margin_ticks",
                    "min_disk_alpha", "slow_time_constant_s", "light_damping"):
            value = getattr(self, key)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
                raise DesignError(f"assessment option {key} must be a finite number >= 0, got {value!r}")
        if self.steps_eng is not None and not all(isinstance(v, (int, float)) and v > 0 for v in self.steps_eng):
            raise DesignError(f"assessment option steps_eng must be positive numbers, got {self.steps_eng!r}")


@dataclass(frozen=True)
class ActuatorDemand:
    """One actuator's demand for one step: peaks of the command deviation (engineering units) and of its rate."""

    actuator: str
    unit: str
    peak_up: float
    peak_down: float
    peak_rate_per_s: float
    headroom_up: float
    headroom_down: float
    rate_limit_per_s: float | None
    linear_fraction: float


@dataclass(frozen=True)
class ChannelAuthority:
    """Authority for a step of ``step_eng`` on ``output``; ``largest_linear_step_eng`` stays inside every limit.

    The peaks are over ``ticks`` ticks from the step (the verification's horizon, 10 slowest designed
    time constants, at most :data:`MAX_STEP_TICKS`).
    """

    output: str
    unit: str
    step_eng: float
    ticks: int
    demands: tuple[ActuatorDemand, ...]
    largest_linear_step_eng: float
    saturates: bool


@dataclass(frozen=True)
class HiddenMode:
    """A closed-loop mode the decoupler cancels: the regulator does not move it."""

    pole: complex
    damping: float
    time_constant_s: float
    slow: bool
    lightly_damped: bool


@dataclass(frozen=True)
class Assessment:
    """The loop as it flies (module docstring)."""

    actuator_mode: str
    loop_delay_s: float
    spectral_radius: float
    stable: bool
    margins: tuple[LoopMargins, ...]
    disk: tuple[DiskMargin, ...]
    authority: tuple[ChannelAuthority, ...]
    hidden_modes: tuple[HiddenMode, ...]
    verdict: str
    reasons: tuple[str, ...]
    options: AssessmentOptions = field(default_factory=AssessmentOptions)

    def as_dict(self) -> dict[str, Any]:
        """Plain JSON-able data (complex poles as ``[re, im]``, infinities as None)."""
        return _plain(asdict(self))


def _plain(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, complex):
        return [value.real, value.imag]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def default_step(unit: str) -> float:
    """1 m/s, 1° (in rad) or 1 of any other unit."""
    return math.radians(1.0) if unit == "rad" else 1.0


def hidden_modes(poles: np.ndarray, options: AssessmentOptions) -> tuple[HiddenMode, ...]:
    """Each hidden pole once (upper half plane for a pair), with its damping, time constant and flags."""
    out = []
    for pole in sorted((complex(p) for p in poles if p.imag >= 0.0), key=lambda z: abs(z)):
        size = abs(pole)
        damping = -pole.real / size if size > 0.0 else 1.0
        tau = 1.0 / abs(pole.real) if pole.real != 0.0 else math.inf
        out.append(HiddenMode(
            pole=pole, damping=damping, time_constant_s=tau, slow=tau > options.slow_time_constant_s,
            lightly_damped=pole.imag > 0.0 and damping < options.light_damping,
        ))
    return tuple(out)


def _step_commands(plant: Any, controller: Any, channel: int, r_model: float, ticks: int) -> np.ndarray:
    """Commands ``u_k`` (model units, ``(ticks, m)``) of the linear sampled loop, step ``r_model`` on ``channel``."""
    M = closed_loop_matrix(plant, controller)
    n = plant.order
    m = plant.C.shape[0]
    r = np.zeros(m)
    r[channel] = r_model
    drive = np.concatenate([plant.B @ controller.D @ r, controller.B @ r])
    state = np.zeros(M.shape[0])
    out = np.empty((ticks, controller.C.shape[0]))
    for k in range(ticks):
        y = plant.C @ state[:n]
        out[k] = controller.C @ state[n:] + controller.D @ (r - y)
        state = M @ state + drive
    return out


def authority(design: ControllerDesign, plant: Any, options: AssessmentOptions) -> tuple[ChannelAuthority, ...]:
    """:class:`ChannelAuthority` per output (module docstring, step 3)."""
    aircraft = design.aircraft
    out = []
    for i, signal in enumerate(aircraft.outputs):
        step = options.steps_eng[i] if options.steps_eng else default_step(signal.unit)
        ticks = min(MAX_STEP_TICKS, math.ceil(design.verification.step[i].horizon_s / design.dt_s) + 1)
        u = _step_commands(plant, design.discrete, i, step / signal.per_model_unit, ticks)
        demands = []
        for j, act in enumerate(aircraft.inputs):
            eng = u[:, j] * act.per_model_unit
            up, down = max(0.0, float(eng.max())), max(0.0, float(-eng.min()))
            rate = float(np.max(np.abs(np.diff(np.concatenate([[0.0], eng]))))) / design.dt_s
            ratios = [(act.max - act.trim) / up if up > 0 else math.inf,
                      (act.trim - act.min) / down if down > 0 else math.inf]
            if act.rate_limit_per_s is not None and rate > 0:
                ratios.append(act.rate_limit_per_s / rate)
            demands.append(ActuatorDemand(
                actuator=act.name, unit=act.unit, peak_up=up, peak_down=down, peak_rate_per_s=rate,
                headroom_up=act.max - act.trim, headroom_down=act.trim - act.min,
                rate_limit_per_s=act.rate_limit_per_s, linear_fraction=min(ratios),
            ))
        largest = step * min(d.linear_fraction for d in demands)
        out.append(ChannelAuthority(output=signal.name, unit=signal.unit, step_eng=step, ticks=ticks,
                                    demands=tuple(demands),
                                    largest_linear_step_eng=largest, saturates=largest < step))
    return tuple(out)


def _verdict(stable: bool, radius: float, margins: tuple[LoopMargins, ...], disk: tuple[DiskMargin, ...],
             auth: tuple[ChannelAuthority, ...], hidden: tuple[HiddenMode, ...],
             o: AssessmentOptions) -> tuple[str, tuple[str, ...]]:
    stop, care = [], []
    if not stable:
        stop.append(f"the sampled loop with the actuators is unstable (spectral radius {radius:.6g} >= 1)")
    for mg in margins:
        tag = f"{mg.channel} broken at the plant {mg.where}"
        if stable and mg.delay_margin_left_s <= 0.0:
            stop.append(f"{tag}: the loop delay {mg.loop_delay_s * 1e3:.3g} ms uses up the delay margin "
                        f"{mg.delay_margin_s * 1e3:.3g} ms")
        if abs(mg.gain_margin_db) < o.min_gain_margin_db:
            care.append(f"{tag}: gain margin {mg.gain_margin_db:.3g} dB < {o.min_gain_margin_db:g} dB")
        if abs(mg.phase_margin_deg) < o.min_phase_margin_deg:
            care.append(f"{tag}: phase margin {mg.phase_margin_deg:.3g} deg < {o.min_phase_margin_deg:g} deg")
        if mg.delay_margin_left_s > 0.0 and mg.delay_margin_left_ticks < o.min_delay_margin_ticks:
            care.append(f"{tag}: delay margin left {mg.delay_margin_left_ticks:.3g} ticks "
                        f"< {o.min_delay_margin_ticks:g}")
    for dm in disk:
        if dm.alpha < o.min_disk_alpha:
            care.append(f"disk margin at the plant {dm.where}: alpha {dm.alpha:.3g} < {o.min_disk_alpha:g}")
    for a in auth:
        if a.saturates:
            care.append(f"authority: a {a.step_eng:.4g} {a.unit} {a.output} step leaves the linear range "
                        f"(largest linear step {a.largest_linear_step_eng:.3g} {a.unit})")
    for h in hidden:
        if h.slow or h.lightly_damped:
            what = " and ".join(w for w, flag in (("slow", h.slow), ("lightly damped", h.lightly_damped)) if flag)
            care.append(f"hidden mode {h.pole.real:.4g}{h.pole.imag:+.4g}j is {what} (zeta {h.damping:.3g}, "
                        f"time constant {h.time_constant_s:.3g} s), not moved by the regulator")
    verdict = "do not fly" if stop else ("fly with care" if care else "fly")
    return verdict, tuple(stop + care)


def assess(design: ControllerDesign, options: AssessmentOptions | None = None) -> Assessment:
    """The loop as it flies (module docstring); DesignError in strict mode when a step saturates."""
    o = options or AssessmentOptions()
    aircraft = design.aircraft
    plant = sampled_plant(aircraft.F, aircraft.G, aircraft.H, aircraft.actuators, design.dt_s)
    radius = spectral_radius(closed_loop_matrix(plant, design.discrete))
    stable = radius < 1.0
    names = [s.name for s in aircraft.outputs]
    inputs = [s.name for s in aircraft.inputs]
    grid = loop_grid(plant, design.discrete, design.dt_s)
    margins = tuple(
        loop_margins(grid, at=at, channel=j, name=(inputs if at == "input" else names)[j], loop_delay_s=o.loop_delay_s)
        for at in ("input", "output") for j in range(len(names))
    )
    disk = tuple(disk_margin(grid, at=at) for at in ("input", "output"))
    auth = authority(design, plant, o) if stable else ()
    hidden = hidden_modes(design.verification.hidden_poles, o)
    verdict, reasons = _verdict(stable, radius, margins, disk, auth, hidden, o)
    if o.strict and any(a.saturates for a in auth):
        raise DesignError("strict: " + "; ".join(r for r in reasons if r.startswith("authority")))
    return Assessment(actuator_mode=design.actuator_mode, loop_delay_s=o.loop_delay_s, spectral_radius=radius,
                      stable=stable, margins=margins, disk=disk, authority=auth, hidden_modes=hidden,
                      verdict=verdict, reasons=reasons, options=o)

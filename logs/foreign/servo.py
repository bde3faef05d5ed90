"""ArduPilot servo outputs (PWM) as normalised elevator and throttle, with the log's own SERVOn_* parameters.

Elevator (``SERVOn_FUNCTION`` 19): ``(pwm - trim) / (max - trim)`` above
trim, ``/ (trim - min)`` below, negated when ``SERVOn_REVERSED`` is 0, since
ArduPilot's elevator output above trim is nose up and ours (``elevator_norm``)
is positive trailing edge down, nose down. Throttle (function 70):
``(pwm - min) / (max - min)``. Without the parameters the output is missing,
never guessed.
"""

from __future__ import annotations

import numpy as np

from logs.foreign.series import ForeignLog, Series

FUNCTION_ELEVATOR = 19
FUNCTION_THROTTLE = 70


def channel_of(params: dict[str, float], function: int) -> int | None:
    """The first servo channel whose ``SERVOn_FUNCTION`` is ``function``."""
    for n in range(1, 33):
        if params.get(f"SERVO{n}_FUNCTION") == function:
            return n
    return None


def servo_outputs(
    log: ForeignLog, t_us: np.ndarray, pwm: dict[int, np.ndarray], params: dict[str, float], *, source: str
) -> None:
    """Add ``elevator_norm`` and ``throttle_norm`` to ``log`` from servo PWM, or say why not."""
    if not len(t_us):
        for name in ("elevator_norm", "throttle_norm"):
            log.add_output(name, None, "no servo outputs in the log")
        return
    order = np.argsort(t_us, kind="stable")
    for name, function in (("elevator_norm", FUNCTION_ELEVATOR), ("throttle_norm", FUNCTION_THROTTLE)):
        n = channel_of(params, function)
        keys = [f"SERVO{n}_{k}" for k in ("MIN", "TRIM", "MAX", "REVERSED")]
        if n is None or n not in pwm or any(k not in params for k in keys):
            log.add_output(
                name,
                None,
                f"the log has no SERVOn_FUNCTION = {function} with its SERVOn_MIN/TRIM/MAX/REVERSED parameters",
            )
            continue
        lo, trim, hi, reversed_ = (params[k] for k in keys)
        value = pwm[n][order]
        if function == FUNCTION_THROTTLE:
            norm = np.clip((value - lo) / (hi - lo), 0.0, 1.0)
        else:
            norm = np.where(value >= trim, (value - trim) / (hi - trim), (value - trim) / (trim - lo))
            norm = norm if reversed_ else -norm
        valid = value > 0  # 0: the channel is not driven
        log.add_output(name, Series(t_us[order][valid], norm[valid], source.format(n=n)), "")

"""When the loop ticks: pure deadline and phase arithmetic, no system call.

* :mod:`autopilot.timing.deadlines`: :class:`DeadlineClock`, absolute
  deadlines on a fixed grid and the wait for each (sleep, then spin);
* :mod:`autopilot.timing.spin`: :class:`SpinMargin`, the spin learned from
  the sleep's overshoots;
* :mod:`autopilot.timing.phase`: :class:`PhaseAligner`, the grid delayed to
  just after the telemetry's arrival phase.

The loop thread's operating-system settings (SCHED_FIFO, memory lock, timer
slack, CPU affinity) are :mod:`autopilot.realtime_os`.
"""

from autopilot.timing.deadlines import POLL_STOP_NS, SPIN_MAX_PERIOD_SHARE, DeadlineClock, loop_deadlines
from autopilot.timing.phase import ALIGN_GUARD_NS, ALIGN_GUARD_ON_TELEMETRY_NS, PhaseAligner, telemetry_aligner
from autopilot.timing.spin import SpinMargin

__all__ = [
    "ALIGN_GUARD_NS", "ALIGN_GUARD_ON_TELEMETRY_NS", "POLL_STOP_NS", "SPIN_MAX_PERIOD_SHARE", "DeadlineClock",
    "PhaseAligner", "SpinMargin", "loop_deadlines", "telemetry_aligner",
]

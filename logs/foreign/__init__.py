"""Real autopilot logs: MAVLink telemetry logs (.tlog), ArduPilot DataFlash (.bin), PX4 ULog (.ulg).

Each reader turns its file into one :class:`~logs.foreign.series.ForeignLog`
(time series of what the log holds, on the log's own microsecond clock, with
where each came from and what is missing and why);
:func:`logs.foreign.convert.write_run_log` writes that as our run log
(``logs/channels.py``), so ``log info``, ``analyze``, ``view`` and ``replay``
read a foreign log as they read a run. :mod:`logs.foreign.tlog_export` goes
the other way: a run log's raw MAVLink as a ``.tlog``.
"""

from __future__ import annotations

from pathlib import Path

#: File suffix (lower case) -> format name.
FORMATS = {".tlog": "tlog", ".bin": "dataflash", ".ulg": "ulog"}


def foreign_format(path: str | Path) -> str | None:
    """The format of ``path`` by its suffix (``tlog``, ``dataflash``, ``ulog``), or ``None`` for anything else."""
    return FORMATS.get(Path(path).suffix.lower())

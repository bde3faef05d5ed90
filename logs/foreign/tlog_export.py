"""Our run log's raw MAVLink as a ``.tlog`` (MAVExplorer, mavgraph, mavlogdump and ground stations open it).

A ``.tlog`` is a sequence of records ``(uint64 big-endian microseconds since
the Unix epoch, one raw MAVLink frame)``. The run log keeps every datagram
received on ``/mavlink/in`` and sent on ``/mavlink/out``, each of one or more
frames (packed bursts), with its log time on the run clock (wall-clock
epoch + monotonic elapsed, ``logs/channels.py``). Export merges the two in
time order, splits each datagram into its frames (by the MAVLink 1/2 header
lengths, signature included) and writes each frame with its datagram's
time. Bytes that do not start a frame (a damaged datagram) are counted and
skipped.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from logs.channels import MAVLINK_IN, MAVLINK_OUT
from logs.errors import LogError, LogFormatError
from logs.reader import Run

STX_V1, STX_V2 = 0xFE, 0xFD
V1_OVERHEAD = 8  # stx, len, seq, sys, comp, msgid, crc16
V2_OVERHEAD = 12  # stx, len, incompat, compat, seq, sys, comp, msgid24, crc16
SIGNATURE_LEN = 13
INCOMPAT_SIGNED = 0x01
TIMESTAMP = struct.Struct(">Q")


@dataclass(frozen=True)
class TlogExport:
    path: Path
    frames: int
    datagrams: int
    skipped_bytes: int


def split_frames(datagram: bytes) -> tuple[list[bytes], int]:
    """The MAVLink frames of ``datagram`` and the number of bytes that started none."""
    frames, skipped, i = [], 0, 0
    while i < len(datagram):
        stx = datagram[i]
        if stx == STX_V2 and i + 3 <= len(datagram):
            n = V2_OVERHEAD + datagram[i + 1] + (SIGNATURE_LEN if datagram[i + 2] & INCOMPAT_SIGNED else 0)
        elif stx == STX_V1 and i + 2 <= len(datagram):
            n = V1_OVERHEAD + datagram[i + 1]
        else:
            skipped += 1
            i += 1
            continue
        if i + n > len(datagram):
            skipped += len(datagram) - i
            break
        frames.append(datagram[i : i + n])
        i += n
    return frames, skipped


def export_tlog(run: Run, out: str | Path) -> TlogExport:
    """Write ``run``'s ``/mavlink/in`` and ``/mavlink/out`` as the ``.tlog`` ``out`` (never overwritten)."""
    out = Path(out)
    have = [t for t in (MAVLINK_IN.topic, MAVLINK_OUT.topic) if run.counts.get(t, 0)]
    if not have:
        raise LogFormatError(
            f"run log {run.path} has no raw MAVLink (/mavlink/in, /mavlink/out): nothing to write as a .tlog"
        )
    arrays = run.arrays_many(have)
    times = np.concatenate([arrays[t]["log_time_ns"] for t in have])
    datas = [d for t in have for d in arrays[t]["data"]]
    order = np.argsort(times, kind="stable")
    frames = skipped = 0
    try:
        with out.open("xb") as f:
            for k in order.tolist():
                parts, bad = split_frames(datas[k])
                skipped += bad
                stamp = TIMESTAMP.pack(int(times[k]) // 1000)
                for frame in parts:
                    f.write(stamp)
                    f.write(frame)
                frames += len(parts)
    except FileExistsError as exc:
        raise LogError(f"refusing to overwrite existing file {out}; choose another path or remove it") from exc
    except OSError as exc:
        raise LogError(f"cannot write {out}: {exc.strerror}") from exc
    return TlogExport(out, frames, len(order), skipped)

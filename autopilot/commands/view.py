"""``autopilot view``: build a Rerun recording from a run log and open or save it.

The recording is built by ``logs.rerun_log.convert_run``, the same
converter the live view (``autopilot fly --rerun``) uses, so entity paths and
layout are the same. Without ``--save`` a local Rerun viewer is spawned
(listening on 127.0.0.1 only), or the one already running there is used.
"""

from __future__ import annotations

import argparse
from pathlib import Path

HELP = "Build a Rerun recording from a run log and open or save it."

#: Longest wait for the file or the viewer to take the whole recording.
FLUSH_TIMEOUT_S = 120.0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("run", type=Path, metavar="RUN.mcap", help="the run log to show, or a .tlog, .bin or .ulg")
    parser.add_argument(
        "--save",
        type=Path,
        metavar="OUT.rrd",
        help="write the recording to this .rrd file (never overwritten) instead of opening a viewer",
    )


def run(args: argparse.Namespace) -> int:
    import rerun as rr

    from logs.errors import LogError
    from logs.foreign.convert import open_any

    if args.save is not None and args.save.exists():
        raise LogError(f"refusing to overwrite existing file {args.save}; choose another path or remove it")
    with open_any(args.run) as run_log:
        return _show(args, run_log, rr)


def _show(args: argparse.Namespace, run_log: object, rr: object) -> int:
    from logs.errors import LogError
    from logs.rerun_layout import APPLICATION_ID
    from logs.rerun_live import spawn_local_viewer
    from logs.rerun_log import convert_run

    recording = rr.RecordingStream(APPLICATION_ID)
    try:
        if args.save is not None:
            recording.save(args.save)  # the layout is sent when the conversion ends (whole flight, scaled)
        else:
            recording.connect_grpc(spawn_local_viewer())
    except Exception as exc:
        target = args.save if args.save is not None else "a Rerun viewer"
        raise LogError(f"cannot open {target} for the recording: {exc}") from exc
    drawn = convert_run(run_log, recording)
    try:
        recording.flush(timeout_sec=FLUSH_TIMEOUT_S)
    except Exception as exc:
        raise LogError(f"the Rerun viewer did not take the recording: {exc}; try --save OUT.rrd") from exc
    finally:
        recording.disconnect()
    where = f"Wrote {args.save}" if args.save is not None else "Sent to the Rerun viewer"
    print(f"{where}: {drawn.rows} rows from {args.run}.")
    if drawn.skipped:
        print(f"  skipped: {drawn.skipped} records off their schema")
    print(f"  limits: {'from the attached controller' if drawn.limits else 'none (no controller attached)'}")
    print(f"  prediction: {drawn.prediction}")
    if args.save is not None:
        print(f"Open it with: rerun {args.save}")
    return 0

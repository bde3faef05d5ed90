"""``autopilot log``: inspect a run log, import a real autopilot's log, export a run's MAVLink as a .tlog."""

from __future__ import annotations

import argparse

HELP = "Inspect a run log (autopilot log info RUN.mcap); import .tlog/.bin/.ulg; export a .tlog."


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="log_command", metavar="ACTION", required=True)
    info = sub.add_parser(
        "info",
        help="Duration, channels, counts and rates, drops, finished or recovered, controller hash.",
        description="Summarise a run log. A file that was never finished (killed) is read up to its last "
        "complete chunk. A .tlog, DataFlash .bin or PX4 .ulg is imported first (see `log import`).",
    )
    info.add_argument("run", metavar="RUN", help="the run log (.mcap), or a .tlog, .bin or .ulg")
    info.add_argument("--json", action="store_true", help="print the summary as JSON")
    imp = sub.add_parser(
        "import",
        help="Convert a real autopilot's log (.tlog, DataFlash .bin, PX4 .ulg) to a run log.",
        description="Convert a MAVLink telemetry log (.tlog), an ArduPilot DataFlash log (.bin) or a PX4 ULog (.ulg) "
        "to our run log: telemetry, the log's targets as setpoints, its actuator outputs as commands; what the log "
        "lacks is listed, never filled in.",
    )
    imp.add_argument("log", metavar="FILE", help="the .tlog, .bin or .ulg")
    imp.add_argument("--out", metavar="RUN.mcap", required=True, help="the run log to write (never overwritten)")
    exp = sub.add_parser(
        "export",
        help="Write a run log's raw MAVLink (/mavlink/in and /mavlink/out) as a .tlog.",
        description="Write a run log's raw MAVLink as a .tlog (8-byte big-endian microseconds + one frame per record), "
        "which MAVExplorer, mavgraph and mavlogdump read.",
    )
    exp.add_argument("run", metavar="RUN", help="the run log (.mcap), or a .tlog/.bin/.ulg")
    exp.add_argument("--tlog", metavar="OUT.tlog", required=True, help="the .tlog to write (never overwritten)")


def run(args: argparse.Namespace) -> int:
    if args.log_command == "import":
        return _import(args)
    from logs.foreign.convert import open_any

    with open_any(args.run) as run_log:
        if args.log_command == "export":
            from logs.foreign.tlog_export import export_tlog

            done = export_tlog(run_log, args.tlog)
            print(f"Wrote {done.path}: {done.frames} MAVLink frames from {done.datagrams} datagrams of {args.run}"
                  + (f"; {done.skipped_bytes} bytes skipped (not a frame)" if done.skipped_bytes else "") + ".")
            return 0
        import json

        from logs.summary import format_info, run_info

        info = run_info(run_log)
    print(json.dumps(info, indent=2) if args.json else format_info(info))
    return 0


def _import(args: argparse.Namespace) -> int:
    from logs.foreign.convert import read_foreign, write_run_log

    log = read_foreign(args.log)
    path = write_run_log(log, args.out)
    print(f"Wrote {path} from {args.log} ({log.format}: {log.vehicle}).")
    for label, source in sorted(log.sources.items()):
        print(f"  {label:<28} {source}")
    for label, why in sorted(log.missing.items()):
        print(f"  {label:<28} MISSING: {why}")
    if not log.raw:
        print("  raw MAVLink                  MISSING: not in this format (nothing on /mavlink/in|out)")
    return 0

"""``autopilot replay``: re-execute a run log's telemetry through the loop and compare the commands."""

from __future__ import annotations

import argparse

HELP = "Re-execute a run log's telemetry through the loop and compare the commands."

#: Exit status when the run's own controller does not reproduce its commands bit for bit.
EXIT_NOT_IDENTICAL = 1


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "run", metavar="RUN.mcap",
        help="the run log (a file that was never finished is read too), or a .tlog, .bin or .ulg (needs --controller)",
    )
    parser.add_argument(
        "--controller",
        metavar="FILE",
        help="fly this controller file instead of the run's own (what-if: same logged telemetry, open loop)",
    )
    parser.add_argument("--out", metavar="NEW.mcap", help="write the replay as a new run log (never overwrites)")
    parser.add_argument("--json", action="store_true", help="print the comparison as JSON")


def _format(result: dict, run_name: str) -> str:
    same = result["same_controller"]
    lines = [
        f"replay          {run_name}: {result['ticks']} ticks, {result['packets_fed']} logged packets fed",
        f"controller      {result['controller_sha256'][:12]}"
        + (" (the run's own)" if same else f" (the run flew {str(result['logged_controller_sha256'])[:12]})"),
    ]
    for d in result["commands"]:
        lines.append(
            f"  {d['field']:<15} max |replayed - logged| {d['max_abs']:.3e}  rms {d['rms']:.3e}  "
            f"{d['ticks_different']} ticks differ" + (f" (first: tick {d['first_tick_different']})" if d["ticks_different"] else "")
        )
    lines.append(f"  engaged         {result['engaged_ticks_different']} ticks differ")
    lines.append(
        f"  packets         {result['packet_ticks_different']} of {result['packet_ticks_compared']} ticks' packets differ"
    )
    if same:
        verdict = "bit-identical (maximum difference exactly 0)" if result["identical"] else "NOT bit-identical: the loop did not re-execute exactly"
    else:
        verdict = "what-if with another controller on the flown telemetry (open loop: the vehicle is not re-simulated)"
    lines.append(f"result          {verdict}")
    if result["logged_source_sha256"] is None:
        lines.append("code            the run does not say which code flew it (no source_sha256)")
    elif result["logged_source_sha256"] != result["source_sha256"]:
        lines.append(
            f"code            the run was flown by other code (source {result['logged_source_sha256'][:16]}, "
            f"this is {result['source_sha256'][:16]}): bit-identity is expected only for the same code"
        )
    if result.get("out"):
        lines.append(f"written         {result['out']}")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from logs.errors import LogError
    from logs.foreign.analysis import IMPORT_KEY
    from logs.foreign.convert import open_any

    controller_text = None
    if args.controller:
        try:
            controller_text = Path(args.controller).read_text(encoding="utf-8")
        except OSError as exc:
            raise LogError(f"cannot read controller file {args.controller}: {exc.strerror}") from exc
    with open_any(args.run) as run_log:
        if IMPORT_KEY in run_log.run_metadata:
            return _what_if(args, run_log, controller_text)
        return _replay(args, run_log, controller_text)


def _what_if(args: argparse.Namespace, run_log: object, controller_text: str | None) -> int:
    """An imported real autopilot's log: the open-loop what-if of ``autopilot.what_if``."""
    import json

    from autopilot.what_if import format_what_if, what_if
    from logs.errors import LogError

    if controller_text is None or args.out:
        raise LogError(
            f"{args.run} is a foreign log: replay it with --controller FILE (the what-if of that controller on its "
            "telemetry); it has no controller of ours to re-execute, and --out is not available for it"
        )
    result = what_if(run_log, controller_text, source=args.controller)
    print(json.dumps(result, indent=2) if args.json else format_what_if(result))
    return 0


def _replay(args: argparse.Namespace, run_log: object, controller_text: str | None) -> int:
    import json

    from autopilot.replay import replay_run
    from logs.channels import ATTACHMENT_CONTROLLER
    from logs.run_file import source_digest

    if args.out:
        from logs.recorder import McapRecorder

        attachments = {name: a.data for name, a in run_log.attachments.items()}
        if controller_text is not None:
            attachments[ATTACHMENT_CONTROLLER] = controller_text.encode("utf-8")
        meta = run_log.run_metadata
        with McapRecorder.create(
            args.out,
            aircraft_name=meta.get("aircraft", "replay"),
            metadata={
                "replay_of": run_log.path.name,
                "replay_of_command_line": meta.get("command_line", ""),
                "replay_controller": args.controller or "the run's own",
            },
            attachments=attachments,
            run_clock=run_log.run_clock,
        ) as recorder:
            result = replay_run(run_log, controller_text=controller_text, recorder=recorder).to_dict()
            recorder.set_run_end(replay_identical=result["identical"], replay_ticks=result["ticks"])
        result["out"] = str(recorder.path)
    else:
        result = replay_run(run_log, controller_text=controller_text).to_dict()
    result["source_sha256"] = source_digest()
    result["logged_source_sha256"] = run_log.run_metadata.get("source_sha256")
    print(json.dumps(result, indent=2) if args.json else _format(result, run_log.path.name))
    if result["same_controller"] and not result["identical"]:
        return EXIT_NOT_IDENTICAL
    return 0

"""``autopilot analyze``: judge a run against its design: step metrics, saturation, failsafes, loop timing.

OpenBLAS runs on one thread here unless ``OPENBLAS_NUM_THREADS`` says
otherwise: the prediction's matrix products are tall and thin (an hour is
``(360000, 12) x (12, 12)``), where OpenBLAS's threads cost more than they
bring on a shared 2-core machine (measured: 0.15-0.3 s of the 2-3 s an hour
takes); the results are the same.
"""

from __future__ import annotations

import argparse
import os
import sys

HELP = "Judge a run against its design: step metrics, saturation, failsafes, loop timing."


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "run", metavar="RUN.mcap", help="the run log (a file that was never finished is read too), or a .tlog/.bin/.ulg"
    )
    parser.add_argument("--json", action="store_true", help="print the results as JSON")
    parser.add_argument(
        "--plot",
        metavar="FILE.png",
        help="draw tracking, errors, actuators against their limits and loop timing "
        "(needs matplotlib; never overwritten)",
    )
    parser.add_argument("--force", action="store_true", help="let --plot overwrite an existing file")


def run(args: argparse.Namespace) -> int:
    if "numpy" not in sys.modules:  # read when numpy is first imported, just below; else it would change nothing
        os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    import json

    from autopilot.run_log import sent_disturbances
    from logs.analyze_run import analyze_run
    from logs.foreign.convert import open_any
    from logs.summary import format_analysis

    if args.plot and os.path.exists(args.plot) and not args.force:
        from logs.errors import LogError

        raise LogError(f"refusing to overwrite existing file {args.plot}; choose another path or pass --force")
    with open_any(args.run) as run_log:
        result, arrays, predicted = analyze_run(run_log, disturbances=sent_disturbances(run_log))
        print(json.dumps(result, indent=2) if args.json else format_analysis(result), flush=True)
        if args.plot:
            from logs.channels import ATTACHMENT_CONTROLLER
            from logs.plot import context_from_run, plot_run, plot_title
            from logs.summary import controller_sha256, run_info

            attached = ATTACHMENT_CONTROLLER in run_log.attachments
            controller = run_log.attachment_json(ATTACHMENT_CONTROLLER) if attached else None
            context = context_from_run(arrays, result, controller)
            title = plot_title(run_info(run_log), controller_sha256(run_log))
            written = plot_run(arrays, predicted, args.plot, title=title, context=context, overwrite=args.force)
            print(f"Plot written to {written}", file=sys.stderr if args.json else sys.stdout)
    return 0

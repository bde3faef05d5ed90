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
    parser.add_argument("--plot", metavar="FILE.png", help="draw flown and predicted responses and the commands (needs matplotlib)")


def run(args: argparse.Namespace) -> int:
    if "numpy" not in sys.modules:  # read when numpy is first imported, just below; else it would change nothing
        os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    import json

    from autopilot.run_log import sent_disturbances
    from logs.analyze_run import analyze_run
    from logs.foreign.convert import open_any
    from logs.summary import format_analysis

    with open_any(args.run) as run_log:
        result, arrays, predicted = analyze_run(run_log, disturbances=sent_disturbances(run_log))
    print(json.dumps(result, indent=2) if args.json else format_analysis(result), flush=True)
    if args.plot:
        from logs.plot import plot_run

        plot_run(arrays, predicted, args.plot, title=result["run"]["file"])
    return 0

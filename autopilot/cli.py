"""The ``autopilot`` command: a thin front door.

Each subcommand lives in ``autopilot/commands/<name>.py`` and exposes
``HELP`` (one line), ``add_arguments(parser)`` and ``run(args) -> int``.
Command modules import only the standard library at module level, so
``autopilot --help`` and the start of the loop stay fast; heavy packages are
imported inside ``run``.

This is the only place that prints an error and exits: library code raises
one of the project's errors, and ``main`` turns it into ``Error: ...`` and a
non-zero exit status.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Sequence

#: Subcommand name -> module under ``autopilot.commands``.
COMMANDS: dict[str, str] = {
    "design": "design",
    "sim": "sim",
    "fly": "fly",
    "check": "check",
    "log": "log",
    "replay": "replay",
    "analyze": "analyze",
    "view": "view",
    "linearize": "linearize",
}

EXIT_ERROR = 2
EXIT_INTERRUPTED = 130


def _project_errors() -> tuple[type[BaseException], ...]:
    from autopilot.errors import AutopilotError
    from design.errors import DesignError
    from hil.jsbsim.errors import JSBSimError
    from hil.mavlink.errors import MavlinkError
    from hil.sim.errors import SimError
    from logs.errors import LogError

    return (DesignError, SimError, MavlinkError, JSBSimError, AutopilotError, LogError)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="autopilot",
        description=(
            "MAVLink hardware-in-the-loop autopilot bridge: design the "
            "airspeed/pitch controller, fly it against a vehicle or the "
            "built-in simulator, and record, replay, analyse and view runs."
        ),
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, module_name in COMMANDS.items():
        module = importlib.import_module(f"autopilot.commands.{module_name}")
        command_parser = sub.add_parser(
            name, help=module.HELP, description=module.HELP
        )
        module.add_arguments(command_parser)
        command_parser.set_defaults(_run=module.run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "_run", None) is None:
        parser.print_help()
        return EXIT_ERROR
    errors = _project_errors()
    try:
        return int(args._run(args) or 0)
    except errors as exc:
        print(f"Error: {exc}", file=sys.stderr)
        return EXIT_ERROR
    except KeyboardInterrupt:
        print("Interrupted.", file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError:
        # The reader of our output went away (``autopilot ... | head``): not an
        # error of ours. Point stdout at devnull so the interpreter's final
        # flush does not raise again.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

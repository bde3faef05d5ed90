"""``autopilot check``: validate a deployment config and controller, and optionally that the vehicle answers, without commanding it.

Validates the ``--config`` file and everything it names
(:func:`autopilot.deployment.check_files`). With a link (``--connect``, or
``connect`` in the config, unless ``--no-link``) it opens it as
``autopilot fly`` would (exposure check, signing), listens for
``--listen`` seconds sending only its own HEARTBEAT, and judges the vehicle's
heartbeat and telemetry rates (:func:`autopilot.deployment.measure_link`).
No command, RC override, actuator message or SET_MESSAGE_INTERVAL is sent.

Exit status: 0 when nothing failed (warnings allowed), 1 when a check failed.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from autopilot.commands.sim import add_signing_arguments

HELP = "Validate a deployment config and controller, and optionally that the vehicle answers, without commanding it."


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", type=Path, metavar="FILE", required=True, help="the deployment's TOML config file")
    parser.add_argument("--connect", metavar="URL", help="link to check (default: the config's connect)")
    parser.add_argument("--no-link", dest="no_link", action="store_true", help="check the files only, open no link")
    parser.add_argument(
        "--listen", dest="listen_s", type=float, default=3.0, metavar="S", help="seconds to listen to the vehicle (default 3)"
    )
    parser.add_argument("--allow-remote", dest="allow_remote", action="store_true", default=None,
                        help="as for autopilot fly: permit a listening link beyond loopback")
    add_signing_arguments(parser)


def _config(args: argparse.Namespace) -> Any:
    import tomllib

    from autopilot.config import config_from_mapping
    from autopilot.errors import ConfigError

    try:
        data = tomllib.loads(args.config.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ConfigError(f"cannot read config file {str(args.config)!r}: {exc.strerror}") from exc
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{args.config}: not valid TOML: {exc}") from exc
    config = config_from_mapping(data, source=str(args.config))
    return config.with_overrides(
        link={
            "connect": args.connect,
            "allow_remote": args.allow_remote,
            "signing_key": args.signing_key,
            "signing_link_id": args.signing_link_id,
        }
    )


def run(args: argparse.Namespace) -> int:
    from autopilot.connection import link_report, open_config_link
    from autopilot.deployment import FAIL, Check, check_files, link_checks, measure_link
    from autopilot.errors import ConfigError, LinkError

    if not 0.5 <= args.listen_s <= 600.0:
        raise ConfigError(f"--listen: got {args.listen_s!r}, allowed: 0.5 to 600 s")
    config = _config(args)
    print(f"Checking {args.config}")
    checks, signing = check_files(config, passphrase=args.signing_passphrase)
    _print(checks)
    if config.link.connect is not None and not args.no_link and not any(c.status == FAIL and c.name in ("link", "signing") for c in checks):
        print(f"Listening to {config.link.connect} for {args.listen_s:g} s (sending only HEARTBEAT)")
        try:
            with open_config_link(config, signing=signing) as link:
                measurement = measure_link(link, config, listen_s=args.listen_s)
                report = link_report(link)
            link_lines = link_checks(measurement, config, signed=signing is not None)
            rejected = report.get("signing", {}).get("rejected_by_message", {})
            if rejected:
                detail = ", ".join(f"{k} {v}" for k, v in rejected.items())
                link_lines.append(Check("warn", "signing", f"frames rejected: {detail} (a key mismatch if they are the vehicle's)"))
        except LinkError as exc:
            link_lines = [Check(FAIL, "link", str(exc))]
        _print(link_lines)
        checks += link_lines
    failed = [c for c in checks if c.status == FAIL]
    print("Result: " + (f"{len(failed)} check(s) failed" if failed else "ready to fly"))
    return 1 if failed else 0


def _print(checks: list[Any]) -> None:
    for check in checks:
        sys.stdout.write(f"  {check.status:<4}  {check.name:<24} {check.detail}\n")
    sys.stdout.flush()

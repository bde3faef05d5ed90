"""``autopilot sim``: run the simulated fixed-wing vehicle, speaking MAVLink over UDP."""

from __future__ import annotations

import argparse
import ipaddress
import sys
import time

HELP = "Run the simulated fixed-wing vehicle, speaking MAVLink over UDP."

STATUS_INTERVAL_S = 0.5


def _listen(text: str) -> tuple[str, int]:
    prefix = "udp:"
    if not text.startswith(prefix) or text.count(":") != 2:
        raise argparse.ArgumentTypeError(f"expected udp:HOST:PORT, got {text!r}")
    host, port = text[len(prefix):].rsplit(":", 1)
    if not port.isdigit() or not 0 <= int(port) <= 65535:
        raise argparse.ArgumentTypeError(f"port must be 0..65535, got {port!r}")
    return host, int(port)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--aircraft", metavar="FILE", help="aircraft file (default: the paper's aircraft)")
    parser.add_argument(
        "--listen", metavar="udp:HOST:PORT", type=_listen, default=("127.0.0.1", 14560),
        help="UDP address to bind (default udp:127.0.0.1:14560; a non-loopback host needs --allow-remote)",
    )
    parser.add_argument("--allow-remote", action="store_true", help="permit a non-loopback --listen or --out host")
    parser.add_argument(
        "--out", metavar="udp:HOST:PORT", action="append", default=[],
        help="also send to this address from the start, for a listening ground station (MAVProxy "
        "--master=udpin:HOST:PORT, MAVSDK udpin://HOST:PORT); repeat for several",
    )
    parser.add_argument("--lockstep", action="store_true", help="simulator is the clock; wait for each answer")
    parser.add_argument("--seed", type=int, default=0, help="seed of turbulence and sensor noise (default 0)")
    parser.add_argument(
        "--turbulence", default="light", choices=("off", "light", "moderate", "severe"),
        help="Dryden turbulence level (default light)",
    )
    parser.add_argument("--speedup", type=float, default=1.0, help="real time: simulated s per wall s (default 1)")
    parser.add_argument("--no-noise", action="store_true", help="sensor noise, bias and delay off")
    parser.add_argument("--no-lags", action="store_true", help="actuator lags and rate limits off")
    parser.add_argument("--control-rate", type=float, default=50.0, metavar="HZ", help="lockstep frames per simulated s")
    parser.add_argument("--physics-rate", type=float, default=500.0, metavar="HZ", help="physics steps per simulated s")
    parser.add_argument("--controller-sysid", type=int, default=255, help="system id whose commands are accepted")
    packing = parser.add_mutually_exclusive_group()
    packing.add_argument(
        "--pack-frames", dest="pack_frames", action="store_const", const=True, default=None,
        help="one datagram per frame/burst (default: in lockstep only)",
    )
    packing.add_argument(
        "--no-pack-frames", dest="pack_frames", action="store_const", const=False,
        help="one datagram per message, also in lockstep",
    )
    add_signing_arguments(parser)


def add_signing_arguments(parser: argparse.ArgumentParser) -> None:
    """``--signing-key``, ``--signing-passphrase``, ``--signing-link-id`` (shared with ``autopilot fly``)."""
    parser.add_argument(
        "--signing-key", dest="signing_key", metavar="FILE",
        help="MAVLink 2 signing key file: 32 raw bytes, 64 hex digits or a passphrase; sign everything sent, "
        "accept only signed input",
    )
    parser.add_argument(
        "--signing-passphrase", dest="signing_passphrase", metavar="TEXT",
        help="signing key as SHA-256 of this passphrase (as MAVProxy and Mission Planner); visible in ps, "
        "prefer --signing-key",
    )
    parser.add_argument(
        "--signing-link-id", dest="signing_link_id", type=int, metavar="N", help="this end's signing link id (default 0)"
    )


def _status_line(stats: dict, *, lockstep: bool) -> str:
    rejected = stats["rejected"]
    worst = ", ".join(f"{k} {v}" for k, v in rejected.items() if v) or "none"
    return (
        f"t={stats['time_s']:9.2f}s  V={stats['airspeed_m_s']:7.2f} m/s  "
        f"pitch={stats['pitch_rad']:+.4f} rad  elev={stats['elevator_command_rad']:+.4f} rad  "
        f"thr={stats['throttle_command_norm']:.3f}  in={stats['messages_in']} out={stats['messages_out']}  "
        f"peers={stats['peers']}  clipped={stats['clipped_commands']}  rejected={stats['rejected_total']} ({worst})"
        + (f"  frames={stats['lockstep_frames']} timeouts={stats['lockstep_timeouts']}" if lockstep else "")
    )


def _config(args: argparse.Namespace, signing: object) -> object:
    from hil.sim import SimConfig

    host, port = args.listen
    chosen = {"aircraft": args.aircraft} if args.aircraft else {}
    return SimConfig(
        **chosen,
        listen_host=host,
        listen_port=port,
        allow_remote=args.allow_remote,
        lockstep=args.lockstep,
        seed=args.seed,
        turbulence=args.turbulence,
        sensor_noise=not args.no_noise,
        actuator_lags=not args.no_lags,
        speedup=args.speedup,
        controller_sysid=args.controller_sysid,
        physics_rate_hz=args.physics_rate,
        control_rate_hz=args.control_rate,
        pack_frames=args.pack_frames,
        signing=signing,
        out=tuple(args.out),
    )


def defaults_note(config: object) -> str | None:
    """A line saying how this simulator differs from ``autopilot fly``'s built-in one by default, or None."""
    from autopilot.config import FlyConfig

    fly = FlyConfig()
    flown = {"turbulence": str(fly.simulator.turbulence), "sensor_noise": fly.simulator.noise}
    differs = [f"{k} {getattr(config, k)!r} (fly: {v!r})" for k, v in flown.items() if getattr(config, k) != v]
    if not differs:
        return None
    return (
        "Note: " + ", ".join(differs) + "; for the flight `autopilot fly` flies on its own simulator, "
        "add --turbulence off --no-noise"
    )


def _where(args: argparse.Namespace, simulator: object, signing: object) -> str:
    host, _ = args.listen
    where = f"udp:{host}:{simulator.port}"
    if args.allow_remote:
        where += " (non-loopback bind allowed by --allow-remote)"
        if not ipaddress.ip_address(host).is_loopback:
            print(
                f"WARNING: listening on {host}, beyond loopback: anyone who can reach it can command the "
                "vehicle" + ("" if signing is not None else "; use MAVLink signing (--signing-key)"),
                file=sys.stderr,
            )
    if signing is not None:
        where += ", MAVLink 2 signing on"
    if args.out:
        where += ", sending to " + ", ".join(args.out)
    return where


def run(args: argparse.Namespace) -> int:
    from autopilot.signing import signing_config
    from hil.sim import Simulator

    signing, warning = signing_config(
        key_file=args.signing_key, passphrase=args.signing_passphrase,
        link_id=0 if args.signing_link_id is None else args.signing_link_id,
    )
    if warning is not None:
        print(f"WARNING: {warning}", file=sys.stderr)
    config = _config(args, signing)
    with Simulator(config) as simulator:
        mode = "lockstep" if config.lockstep else f"real time x{config.speedup:g}"
        where = _where(args, simulator, signing)
        print(f"Simulated {simulator.aircraft.name} on {where}, {mode}; connect with {simulator.connect_url}. Ctrl-C stops.")
        note = defaults_note(config)
        if note is not None:
            print(note)
        last = 0.0
        interactive = sys.stdout.isatty()

        def status() -> None:
            nonlocal last
            now = time.monotonic()
            if now - last < STATUS_INTERVAL_S:
                return
            last = now
            line = _status_line(simulator.stats(), lockstep=config.lockstep)
            if interactive:
                sys.stdout.write("\r\x1b[K" + line)
            else:
                sys.stdout.write(line + "\n")
            sys.stdout.flush()

        try:
            simulator.run(lambda: False, housekeeping=status)
        except KeyboardInterrupt:
            print()
            print(_status_line(simulator.stats(), lockstep=config.lockstep))
            print("Stopped.")
    return 0

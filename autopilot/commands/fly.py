"""``autopilot fly``: fly the controller against a MAVLink vehicle (default: the built-in simulator and demo scenario).

Options come from three places, later winning: built-in defaults, the TOML
``--config`` file (any :class:`autopilot.config.FlyConfig` key), and the
command line. Everything is validated before the link is opened.

Without ``--connect`` the built-in simulator (``hil/``) is started in its own
process on a free loopback port with the same aircraft file, the controller
is designed on the fly unless ``--controller`` is given, the scenario's
impulse disturbances are sent to it, and the run is flown in lockstep unless
``--no-lockstep``. The run ends with a summary: per setpoint step, measured
versus design-predicted metrics, actuator peaks and time saturated, loop timing.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import Any

from autopilot.commands.sim import add_signing_arguments

HELP = "Fly the controller against a MAVLink vehicle (default: the built-in simulator and demo scenario)."

_PROGRESS_PERIOD_NS = 250_000_000

#: The flags that set a key of a config group (the flag's ``dest`` -> ``group.key``).
_FLAG_KEYS = {
    "connect": "link.connect",
    "source_system": "link.source_system",
    "target_system": "link.target_system",
    "signing_key": "link.signing_key",
    "signing_link_id": "link.signing_link_id",
    "allow_remote": "link.allow_remote",
    "rate_hz": "timing.rate_hz",
    "lockstep": "timing.lockstep",
    "output": "output.kind",
    "log": "logging.run_log",
    "sim_turbulence": "simulator.turbulence",
    "sim_noise": "simulator.noise",
    "sim_seed": "simulator.seed",
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", type=Path, metavar="FILE", help="TOML file with any fly option (the flags win)")
    parser.add_argument(
        "--connect",
        metavar="URL",
        help="pymavlink connection string: udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT or DEVICE:BAUD "
        "(default: start the built-in simulator)",
    )
    parser.add_argument("--controller", metavar="FILE", help="controller file (JSON) from `autopilot design --out`")
    parser.add_argument(
        "--aircraft",
        metavar="FILE",
        help="aircraft file: designed on the fly when no --controller; flown by the built-in simulator "
        "(default: the paper's aircraft)",
    )
    parser.add_argument("--scenario", metavar="FILE", help="scenario file (TOML; default: the shipped demo)")
    parser.add_argument("--rate-hz", dest="rate_hz", type=float, metavar="R", help="loop rate, 10-400 Hz (default 50)")
    parser.add_argument("--output", choices=("hil", "rc-override"), help="actuator path (default hil)")
    parser.add_argument(
        "--lockstep",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="tick on each simulator frame, the simulator being the clock "
        "(default: on with the built-in simulator, off with --connect)",
    )
    parser.add_argument("--duration", dest="duration_s", type=float, metavar="S", help="flight time (default: the scenario's)")
    parser.add_argument(
        "--log",
        metavar="PATH",
        help="run log: an .mcap path (never overwritten), a directory, or 'none' (default: runs/)",
    )
    parser.add_argument(
        "--rerun",
        nargs="+",
        metavar="MODE",
        help="live Rerun view: off, spawn, save PATH, connect [URL] "
        "(default: the demo saves an .rrd beside its log; otherwise off)",
    )
    parser.add_argument("--source-system", dest="source_system", type=int, metavar="ID", help="own system id (default 255)")
    parser.add_argument("--target-system", dest="target_system", type=int, metavar="ID", help="vehicle system id (default 1)")
    parser.add_argument(
        "--wing-leveller",
        dest="wing_leveller",
        action="store_true",
        default=None,
        help="rc-override only: auxiliary roll hold on the aileron channel (not part of the paper's design)",
    )
    parser.add_argument(
        "--sched-fifo", dest="sched_fifo", action="store_true", default=None,
        help='the loop thread requires SCHED_FIFO, refusing to fly without it (= [timing] sched_policy = "fifo")',
    )
    _add_simulator_arguments(parser)
    parser.add_argument("--quiet", action="store_true", help="no live progress line")
    parser.add_argument(
        "--allow-remote", dest="allow_remote", action="store_true", default=None,
        help="permit a listening --connect (udpin:/tcpin:) on a non-loopback address (a warning is printed)",
    )
    add_signing_arguments(parser)


def _add_simulator_arguments(parser: argparse.ArgumentParser) -> None:
    """The built-in simulator's own flags (its [simulator] config keys)."""
    parser.add_argument(
        "--sim-turbulence",
        dest="sim_turbulence",
        choices=("off", "light", "moderate", "severe"),
        help="built-in simulator only: turbulence level (default off)",
    )
    parser.add_argument(
        "--sim-noise",
        dest="sim_noise",
        action="store_true",
        default=None,
        help="built-in simulator only: sensor noise and bias on (default off)",
    )
    parser.add_argument("--sim-seed", dest="sim_seed", type=int, metavar="N", help="built-in simulator only: random seed (0)")


def effective_config(args: argparse.Namespace) -> Any:
    """Defaults < ``--config`` file < flags, then the built-in simulator's own defaults."""
    import tomllib
    from dataclasses import replace

    from autopilot.config import GROUPS, FlyConfig, config_from_mapping
    from autopilot.errors import ConfigError

    config = FlyConfig()
    file_lockstep = False
    if args.config is not None:
        try:
            data = tomllib.loads(Path(args.config).read_text(encoding="utf-8"))
        except OSError as exc:
            raise ConfigError(f"cannot read config file {str(args.config)!r}: {exc.strerror}") from exc
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"{args.config}: not valid TOML: {exc}") from exc
        config = config_from_mapping(data, source=str(args.config))
        file_lockstep = "lockstep" in data.get("timing", {})
    groups: dict[str, dict[str, Any]] = {name: {} for name in GROUPS}
    for flag, path in _FLAG_KEYS.items():
        group, _, key = path.rpartition(".")
        groups[group][key] = getattr(args, flag)
    if args.sched_fifo:
        groups["timing"]["sched_policy"] = "fifo"
    if args.wing_leveller:
        groups["output"]["wing_leveller"] = replace(config.output.wing_leveller, enabled=True)
    config = config.with_overrides(
        controller=args.controller, aircraft=args.aircraft, scenario=args.scenario, duration_s=args.duration_s, **groups
    )
    if config.link.connect is None:
        builtin: dict[str, Any] = {"simulator": {"disturbances": True}}
        if args.lockstep is None and not file_lockstep:
            builtin["timing"] = {"lockstep": True}
        config = config.with_overrides(**builtin)
    return config


def _controller(config: Any) -> tuple[Any, str, str | None, str]:
    """(controller file, its JSON text, aircraft text or None, aircraft path) for the run."""
    import json

    from design.aircraft_file import builtin_aircraft_path, parse_aircraft
    from design.controller_file import controller_document, parse_controller_document
    from design.errors import DesignError
    from design.pipeline import design_controller

    aircraft_path = config.aircraft or str(builtin_aircraft_path("paper"))
    aircraft_text: str | None = None
    try:
        aircraft_text = Path(aircraft_path).read_text(encoding="utf-8")
    except OSError as exc:
        if config.controller is None or config.link.connect is None:
            raise DesignError(f"cannot read aircraft file {aircraft_path!r}: {exc.strerror}") from exc
    if config.controller is not None:
        try:
            text = Path(config.controller).read_text(encoding="utf-8")
        except OSError as exc:
            raise DesignError(f"cannot read controller file {config.controller!r}: {exc.strerror}") from exc
        return parse_controller_document(text, source=config.controller), text, aircraft_text, aircraft_path
    assert aircraft_text is not None
    aircraft = parse_aircraft(aircraft_text, source=aircraft_path)
    document = controller_document(design_controller(aircraft, rate_hz=config.timing.rate_hz))
    text = json.dumps(document, sort_keys=True, indent=2) + "\n"
    return parse_controller_document(text, source=f"designed from {aircraft_path}"), text, aircraft_text, aircraft_path


def _place_simulator(pid: int, config: Any) -> tuple[int, tuple[int, ...]] | None:
    """Real time, no ``cpu_affinity`` given: the built-in simulator on one CPU, the loop thread on the others.

    Returns ``(simulator CPU, loop CPUs)``, or ``None`` (lockstep, a chosen affinity, one CPU, or no
    affinity on this platform: everything stays where the kernel puts it).
    """
    from autopilot.realtime_os import split_cpus_for_simulator

    if config.timing.lockstep or config.timing.cpu_affinity is not None or not hasattr(os, "sched_setaffinity"):
        return None
    placement = split_cpus_for_simulator(os.sched_getaffinity(0))
    if placement is None:
        return None
    try:
        os.sched_setaffinity(pid, {placement[0]})
    except OSError:
        return None
    return placement


def _sim_config(config: Any, aircraft_path: str) -> Any:
    import math

    from hil.sim import SimConfig

    physics = math.ceil(500.0 / config.timing.rate_hz) * config.timing.rate_hz
    return SimConfig(
        aircraft=aircraft_path,
        lockstep=config.timing.lockstep,
        control_rate_hz=config.timing.rate_hz,
        physics_rate_hz=physics,
        turbulence=config.simulator.turbulence,
        sensor_noise=config.simulator.noise,
        seed=config.simulator.seed,
        rates_hz=dict.fromkeys(("ATTITUDE", "VFR_HUD", "HIL_STATE_QUATERNION"), config.timing.rate_hz),
        controller_sysid=config.link.source_system,
    )


class _Progress:
    """The live status line (stderr), at most four times a second, fitted to the terminal's width
    (``autopilot.status_line``), and a line per event and per setpoint change."""

    def __init__(self, duration_s: float, *, quiet: bool) -> None:
        import shutil
        import time

        from autopilot.status_line import setpoint_changes, status_line

        self._columns = lambda: shutil.get_terminal_size().columns
        self._status_line, self._setpoint_changes = status_line, setpoint_changes
        self._clock = time.monotonic_ns
        self._next = 0
        self._duration_s = duration_s
        self._quiet = quiet
        self._tty = sys.stderr.isatty()
        self._setpoint: tuple[float, ...] | None = None

    def __call__(self, out: Any) -> None:
        if self._quiet:
            return
        prefix = "\r\033[K" if self._tty else ""
        setpoint = tuple(out.setpoint)
        for message in (*out.messages, *self._setpoint_changes(self._setpoint, setpoint)):
            sys.stderr.write(f"{prefix}  {out.flight_time_s:7.2f} s  {message}\n")
        self._setpoint = setpoint
        now = self._clock()
        if now < self._next or not self._tty:
            return
        self._next = now + _PROGRESS_PERIOD_NS
        line = self._status_line(
            out.flight_time_s, self._duration_s, out.measured, setpoint, out.command, columns=self._columns()
        )
        sys.stderr.write(f"\r\033[K{line}")
        sys.stderr.flush()

    def done(self) -> None:
        if not self._quiet and self._tty:
            sys.stderr.write("\n")


def _recorders(
    config: Any,
    args: argparse.Namespace,
    controller: Any,
    attachments: dict[str, bytes],
    aircraft_name: str,
    *,
    builtin: bool,
) -> tuple[Any, Any, Any, str | None]:
    """(recorder for the loop, the MCAP recorder or None, the Rerun sink or None, the .rrd path or None)."""
    from autopilot.recording import FanoutRecorder, NullRecorder

    mcap = None
    sinks = []
    if config.logging.run_log != "none":
        from logs.recorder import McapRecorder

        mcap = McapRecorder.create(
            config.logging.run_log or "runs/",
            aircraft_name=aircraft_name,
            metadata={"command_line": " ".join(sys.argv), "controller_sha256": controller.sha256},
            attachments=attachments,
        )
        sinks.append(mcap)
    rerun_words = args.rerun
    if rerun_words is None and config.logging.rerun:
        rerun_words = config.logging.rerun.split()
    if rerun_words is None and builtin and mcap is not None:
        rerun_words = ["save", str(mcap.path.with_suffix(".rrd"))]
    rerun = None
    rrd = None
    if rerun_words is not None and rerun_words != ["off"]:
        from logs.rerun_live import open_rerun_sink

        rerun = open_rerun_sink(rerun_words, controller=controller)
        sinks.append(rerun)
        if rerun_words[0] == "save" and len(rerun_words) > 1:
            rrd = rerun_words[1]
    if not sinks:
        return NullRecorder(), None, None, None
    return (sinks[0] if len(sinks) == 1 else FanoutRecorder(*sinks)), mcap, rerun, rrd


def _link_line(report: dict[str, Any], signed: bool) -> str:
    reconnect = report.get("reconnect", {})
    line = f"{'security':<16}link lost {reconnect.get('losses', 0)} times, reopened {reconnect.get('reopens', 0)}; "
    if not signed:
        return line + "MAVLink signing off"
    signing = report["signing"]
    rejected = ", ".join(f"{k} {v}" for k, v in signing["rejected_by_message"].items()) or "none"
    return line + f"signing on: {signing['accepted']} frames accepted, rejected: {rejected}"


def _link_and_signing(config: Any, args: argparse.Namespace) -> Any:
    """The link's address checked (a warning printed when it listens beyond loopback), and the signing config."""
    from autopilot.exposure import link_exposure
    from autopilot.link import check_url
    from autopilot.signing import signing_config

    if config.link.connect is not None:
        check_url(config.link.connect)
        exposure = link_exposure(config.link.connect, allow_remote=config.link.allow_remote)
        if exposure is not None:
            print(exposure, file=sys.stderr)
    signing, key_warning = signing_config(
        key_file=config.link.signing_key, passphrase=args.signing_passphrase, link_id=config.link.signing_link_id
    )
    if key_warning is not None:
        print(f"WARNING: {key_warning}", file=sys.stderr)
    return signing


def _start_simulator(stack: Any, config: Any, aircraft_path: str, signing: Any) -> tuple[Any, Any, Any]:
    """The built-in simulator started in ``stack``: ``(simulator, placement or None, the config flying it)``."""
    from dataclasses import replace

    from hil.sim import run_simulator_process

    sim = stack.enter_context(run_simulator_process(replace(_sim_config(config, aircraft_path), signing=signing)))
    config = config.with_overrides(link={"connect": sim.connect_url})
    placement = _place_simulator(sim.pid, config)
    if placement is not None:
        config = config.with_overrides(timing={"cpu_affinity": placement[1]})
    return sim, placement, config


def _attachments(config: Any, scenario: Any, controller_text: str, aircraft_text: str | None) -> dict[str, bytes]:
    from logs.channels import ATTACHMENT_AIRCRAFT, ATTACHMENT_CONFIG, ATTACHMENT_CONTROLLER, ATTACHMENT_SCENARIO

    attachments = {
        ATTACHMENT_CONTROLLER: controller_text.encode("utf-8"),
        ATTACHMENT_SCENARIO: scenario.text.encode("utf-8"),
        ATTACHMENT_CONFIG: config.to_toml().encode("utf-8"),
    }
    if aircraft_text is not None:
        attachments[ATTACHMENT_AIRCRAFT] = aircraft_text.encode("utf-8")
    return attachments


def _announce(config: Any, scenario: Any, controller: Any, duration_s: float, aircraft_path: str, sim: Any,
              placement: Any, mcap: Any) -> None:
    timing = config.timing
    clock = "lockstep (the simulator is the clock)" if timing.lockstep else f"real time at {timing.rate_hz:g} Hz"
    where = f"built-in simulator ({aircraft_path}) at {config.link.connect}" if sim is not None else config.link.connect
    print(f"Flying {scenario.name!r} for {duration_s:g} s against {where}, {clock}, output {config.output.kind}.")
    print(f"Controller {controller.sha256[:12]} ({controller.aircraft_name}, {controller.rate_hz:g} Hz).")
    if sim is not None:
        noise = "on" if config.simulator.noise else "off"
        print(
            f"Simulator: servo and engine lags on, turbulence {config.simulator.turbulence}, sensor noise {noise} "
            "(the design prediction in the summary has no lags and no limits)."
        )
        if placement is not None:
            print(f"Simulator on CPU {placement[0]}, the loop on CPUs {list(placement[1])} (cpu_affinity to choose).")
    if mcap is not None:
        print(f"Logging to {mcap.path}")


def _fly_logged(bridge: Any, config: Any, signing: Any, sinks: tuple[Any, Any, Any], duration_s: float,
                quiet: bool) -> tuple[Any, Any]:
    """Fly over the config's link, the run log and the Rerun sink closed however it ends: ``(result, link)``."""
    from autopilot.connection import open_config_link
    from autopilot.runner import StopFlag, fly

    recorder, mcap, rerun = sinks
    progress = _Progress(duration_s, quiet=quiet)
    stop = StopFlag()
    result = None
    ended = "error"
    try:
        with open_config_link(config, signing=signing) as link, stop.installed():
            result = fly(bridge, link, recorder, duration_s=duration_s, stop=stop, on_tick=progress)
        ended = "clean" if result.ended == "duration" else "signal"
    finally:
        progress.done()
        if mcap is not None:
            if result is not None:
                mcap.set_run_end(ticks=result.ticks, overruns=result.overruns)
            mcap.close(ended=ended)
        if rerun is not None:
            rerun.close()
    return result, link


def run(args: argparse.Namespace) -> int:
    import contextlib

    from autopilot.bridge import Bridge
    from autopilot.connection import link_report
    from autopilot.deployment import verify_controller_pin
    from autopilot.link import delivers_datagrams
    from autopilot.scenario import default_scenario_path, read_scenario_file
    from autopilot.summary import format_summary, summarize

    config = effective_config(args)
    signing = _link_and_signing(config, args)
    scenario = read_scenario_file(config.scenario or str(default_scenario_path()))
    controller, controller_text, aircraft_text, aircraft_path = _controller(config)
    pinned_source = config.controller or "designed on the fly"
    verify_controller_pin(controller.sha256, config.controller_sha256, source=pinned_source)
    builtin = config.link.connect is None
    Bridge(controller, scenario, config)  # refuse a bad combination before starting anything
    with contextlib.ExitStack() as stack:
        sim = placement = None
        if builtin:
            sim, placement, config = _start_simulator(stack, config, aircraft_path, signing)
        bridge = Bridge(controller, scenario, config, datagrams=delivers_datagrams(config.link.connect))
        duration_s = config.duration_s if config.duration_s is not None else scenario.duration_s
        attachments = _attachments(config, scenario, controller_text, aircraft_text)
        recorder, mcap, rerun, rrd = _recorders(
            config, args, controller, attachments, controller.aircraft_name, builtin=builtin
        )
        _announce(config, scenario, controller, duration_s, aircraft_path, sim, placement, mcap)
        result, link = _fly_logged(bridge, config, signing, (recorder, mcap, rerun), duration_s, args.quiet)
        print(format_summary(summarize(result, controller, scenario, bridge)))
        print(_link_line(link_report(link), signing is not None))
        if mcap is not None:
            print(f"Run log: {mcap.path}  (autopilot log info / analyze / replay)")
        if rrd is not None:
            print(f"Rerun recording: {rrd}  (open it with: rerun {rrd})")
    return 0 if result.ended == "duration" else 130

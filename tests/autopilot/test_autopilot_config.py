"""Config and scenario files: validation, precedence with the flags, refusal before anything is sent."""

from __future__ import annotations

import argparse
import socket

import pytest

from autopilot.cli import main
from autopilot.commands import fly
from autopilot.config import FlyConfig, RcChannel, RcMapping, parse_config_toml
from autopilot.errors import ConfigError
from autopilot.scenario import default_scenario_path, parse_scenario_toml, read_scenario_file


def _args(*argv: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    fly.add_arguments(parser)
    return parser.parse_args(list(argv))


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("[timing]\nrate_hz = 5", "rate_hz"),
        ("[timing]\nrate_hz = 401.0", "rate_hz"),
        ("[output]\nkind = 'pwm'", "output"),
        ("[link]\ntelemetry_timeout_ticks = 0", "telemetry_timeout_ticks"),
        ("[law]\nanti_windup_gain = 1.5", "anti_windup_gain"),
        ("rate = 50", "unknown key"),
        ("[output.rc.elevator]\nchannel = 3", "different channel"),
        ("[output.rc.elevator]\npwm_min = 1600", "pwm_trim"),
        ("[output.wing_leveller]\nenabled = true", "rc-override"),
        ("[link]\nsource_system = 1\nsource_component = 1", "different"),
        ("[timing]\nlockstep = 'yes'", "lockstep"),
        # Typos and misplaced tables are refused with the nearest key, not flown on defaults.
        ("[output.rc.elevator]\nchanel = 2", "did you mean 'channel'"),
        ("[simulator.actuator]\nlags = true", "simulator.actuator: unknown key"),
        ("[timming]\nrate_hz = 50.0", "did you mean 'timing'"),
        # A key of the old flat layout names its new place.
        ("rate_hz = 50.0", r"moved: write it as \[timing\] rate_hz"),
        ("[rc.elevator]\nchannel = 2", r"moved: write it as \[output.rc\] table"),
    ],
)
def test_bad_config_is_refused_with_the_key_named(text: str, match: str) -> None:
    base = "[output]\nkind = 'rc-override'\n" if text.startswith("[output.rc") else ""
    with pytest.raises(ConfigError, match=match):
        parse_config_toml(base + text, source="bad.toml")


def test_file_then_flags(tmp_path) -> None:
    path = tmp_path / "fly.toml"
    path.write_text(
        "duration_s = 12.5\n[link]\nconnect = 'udpin:127.0.0.1:14550'\n[timing]\nrate_hz = 100\n"
        "[output]\nkind = 'rc-override'\n[output.rc.elevator]\nchannel = 5\nreversed = true\n"
    )
    config = fly.effective_config(_args("--config", str(path), "--rate-hz", "50", "--duration", "3"))
    assert config.timing.rate_hz == 50.0  # flag wins
    assert config.duration_s == 3.0  # flag wins
    assert config.output.kind == "rc-override"  # from the file
    assert config.output.rc.elevator == RcChannel(channel=5, reversed=True)  # from the file
    assert config.output.rc.throttle == RcMapping().throttle  # default
    assert config.link.connect == "udpin:127.0.0.1:14550"
    assert config.timing.lockstep is False and config.simulator.disturbances is False


def test_builtin_simulator_defaults_to_lockstep_unless_told() -> None:
    assert fly.effective_config(_args()).timing.lockstep is True
    assert fly.effective_config(_args()).simulator.disturbances is True
    assert fly.effective_config(_args("--no-lockstep")).timing.lockstep is False


@pytest.mark.parametrize(
    ("argv", "toml"),
    [
        ((), "[timing]\nrate_hz = 5.0\n"),
        ((), "[output]\nkind = 'rc-override'\n[output.rc.throttle]\nchannel = 2\n"),
        (("--rate-hz", "100"), ""),  # the controller file is discretized for 50 Hz
        (("--scenario", "missing.toml"), ""),
    ],
)
def test_bad_config_refused_before_anything_is_sent(tmp_path, free_udp_port: int, argv, toml, paper) -> None:
    # A listening "vehicle" socket: nothing may arrive on it when the config is refused.
    controller = tmp_path / "c.json"
    controller.write_text(paper.text)
    config = tmp_path / "fly.toml"
    config.write_text(toml)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as vehicle:
        vehicle.bind(("127.0.0.1", free_udp_port))
        vehicle.settimeout(0.3)
        status = main(
            [
                "fly", "--connect", f"udpout:127.0.0.1:{free_udp_port}", "--controller", str(controller),
                "--config", str(config), "--log", "none", "--quiet", *argv,
            ]
        )
        assert status == 2
        with pytest.raises(TimeoutError):
            vehicle.recvfrom(2048)


def test_malformed_connection_string_is_refused(paper, tmp_path) -> None:
    controller = tmp_path / "c.json"
    controller.write_text(paper.text)
    assert main(["fly", "--connect", "udpout:localhost", "--controller", str(controller), "--log", "none"]) == 2


def test_default_scenario_has_an_airspeed_step_a_pitch_step_and_the_impulse() -> None:
    scenario = read_scenario_file(default_scenario_path())
    kinds = [(i, seg.kind) for i, seg in scenario.steps()]
    assert (0, "step") in kinds and (1, "step") in kinds
    assert len(scenario.disturbances) == 1 and len(scenario.disturbances[0].e0) == 2
    assert scenario.duration_s > max(seg.at_s for _, seg in scenario.steps())


def test_scenario_shapes() -> None:
    scenario = parse_scenario_toml(
        """
        duration_s = 10
        [[airspeed_m_s]]
        kind = "ramp"
        at_s = 1.0
        duration_s = 2.0
        delta = 4.0
        [[pitch_rad]]
        kind = "doublet"
        at_s = 5.0
        duration_s = 1.0
        amplitude = 0.01
        """,
        source="shapes",
    )
    table = [(0.5, (0.0, 0.0)), (2.0, (2.0, 0.0)), (4.0, (4.0, 0.0)), (5.5, (4.0, 0.01)), (6.5, (4.0, -0.01)), (7.5, (4.0, 0.0))]
    for t, expected in table:
        assert scenario.offsets(t) == pytest.approx(expected)


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("name = 'x'", "duration_s"),
        ("duration_s = 5\n[[airspeed_m_s]]\nkind = 'jump'\nat_s = 1\ndelta = 1", "kind"),
        ("duration_s = 5\n[[pitch_rad]]\nkind = 'ramp'\nat_s = 1\ndelta = 1", "duration_s"),
        ("duration_s = 5\n[[disturbance]]\nat_s = 1\ne0 = [1.0]", "e0"),
        ("duration_s = 5\nspeed = 3", "unknown"),
    ],
)
def test_bad_scenario_is_refused(text: str, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        parse_scenario_toml(text, source="bad")


def test_frozen_config_is_validated_on_replace() -> None:
    with pytest.raises(ConfigError, match="rate_hz"):
        FlyConfig().with_overrides(timing={"rate_hz": 1000.0})


@pytest.mark.parametrize(
    ("url", "serial"),
    [
        ("udpin:127.0.0.1:14550", None),
        ("udpout:10.0.0.2:14550", None),
        ("tcp:127.0.0.1:5760", None),
        ("/dev/ttyUSB0:57600", ("/dev/ttyUSB0", 57600)),
        ("/dev/ttyACM0,115200", ("/dev/ttyACM0", 115200)),
    ],
)
def test_connection_strings(url: str, serial) -> None:
    from autopilot.link import check_url, split_serial

    check_url(url)
    assert split_serial(url) == serial


@pytest.mark.parametrize("url", ["udpin:127.0.0.1", "udp:host:99999", "/dev/ttyUSB0", "bogus"])
def test_bad_connection_strings(url: str) -> None:
    from autopilot.errors import LinkError
    from autopilot.link import check_url

    with pytest.raises(LinkError, match="connection string"):
        check_url(url)


def test_simulator_and_rerun_options_from_the_file(tmp_path) -> None:
    path = tmp_path / "fly.toml"
    path.write_text("[simulator]\nturbulence = 'light'\nseed = 7\n[logging]\nrerun = 'save out.rrd'\n")
    config = fly.effective_config(_args("--config", str(path), "--sim-seed", "9"))
    assert (config.simulator.turbulence, config.simulator.seed, config.simulator.noise, config.logging.rerun) == ("light", 9, False, "save out.rrd")
    with pytest.raises(ConfigError, match=r"simulator\.turbulence"):
        parse_config_toml("[simulator]\nturbulence = 'stormy'")

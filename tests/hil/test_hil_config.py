"""SimConfig and the aircraft file's [simulator] table are validated when built."""

from __future__ import annotations

import dataclasses

import pytest

from design.aircraft_file import builtin_aircraft_path, read_aircraft_file
from hil.sim import SimConfig, SimError
from hil.sim.errors import SimFileError
from hil.sim.settings import vehicle_settings


@pytest.mark.parametrize(
    "options, message",
    [
        (dict(listen_host="0.0.0.0"), "not a loopback address"),
        (dict(listen_host="localhost"), "IPv4 address"),
        (dict(listen_port=70000), "listen_port"),
        (dict(turbulence="hurricane"), "turbulence"),
        (dict(speedup=0.0), "speedup"),
        (dict(control_rate_hz=30.0), "must divide physics_rate_hz"),
        (dict(controller_sysid=0), "controller_sysid"),
        (dict(rates_hz={"ATTITUDE": -1.0}), "rates_hz"),
        (dict(rates_hz={"RAW_IMU": 10.0}), "rates_hz.RAW_IMU: unknown key"),
        (dict(override_timeout_s=0.0), "override_timeout_s"),
        (dict(aircraft=42), "aircraft"),
    ],
)
def test_invalid_configuration_is_refused_with_the_reason(options, message):
    with pytest.raises(SimError, match=message):
        SimConfig(**options)


def test_remote_bind_needs_an_explicit_option():
    config = SimConfig(listen_host="0.0.0.0", allow_remote=True)
    assert config.listen_host == "0.0.0.0"


def test_rates_merge_over_the_defaults_and_config_is_frozen():
    config = SimConfig(rates_hz={"ATTITUDE": 20.0})
    assert config.telemetry_rates_hz()["ATTITUDE"] == 20.0
    assert config.telemetry_rates_hz()["VFR_HUD"] == 50.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        config.seed = 3  # type: ignore[misc]


def test_paper_simulator_table_reads(paper_aircraft):
    settings = vehicle_settings(paper_aircraft)
    assert settings.turbulence_sigma_m_s("off") == 0.0
    assert settings.turbulence_sigma_m_s("severe") > settings.turbulence_sigma_m_s("light")
    assert set(settings.impulse_filters) == {"airspeed", "pitch"}


@pytest.mark.parametrize(
    "table, message, key",
    [
        ({"sensors": {"altitude": {}}}, "not outputs of the aircraft", "simulator.sensors.altitude"),
        ({"sensors": {"pitch": {"noise": 1.0}}}, "unknown key", "simulator.sensors.pitch.noise"),
        ({"sensors": {"pitch": {"noise_std": -1.0}}}, "noise_std", "simulator.sensors.pitch.noise_std"),
        ({"actuators": {"elevator_time_constant_s": 0.0}}, "> 0", "simulator.actuators.elevator_time_constant_s"),
        ({"impulse_disturbance": {"pitch": {"t": {"roots": [-1.0, -2.0]}, "psi": {"roots": [-3.0]}}}}, "strictly proper",
         "simulator.impulse_disturbance.pitch"),
        ({"turbulence": {"sigma_m_s": {"light": 1.0}}}, "sigma_m_s", "simulator.turbulence.sigma_m_s.moderate"),
    ],
)
def test_invalid_simulator_table_is_refused(paper_aircraft, table, message, key):
    with pytest.raises(SimError, match=message) as caught:
        vehicle_settings(dataclasses.replace(paper_aircraft, simulator=table))
    assert (caught.value.file, caught.value.key) == (paper_aircraft.source, key)


def test_config_options_refused_in_the_file_error_shape_with_a_suggestion():
    with pytest.raises(SimFileError) as caught:
        SimConfig(rates_hz={"ATTITUDE": 20.0, "ATTITUD": 20.0})
    error = caught.value
    assert (error.file, error.key, error.value, error.suggestion) == ("SimConfig", "rates_hz.ATTITUD", 20.0, "ATTITUDE")
    with pytest.raises(SimFileError) as caught:
        SimConfig(listen_port="14550")
    assert (caught.value.key, caught.value.value, caught.value.allowed) == (
        "listen_port", "14550", "an integer from 0 to 65535")
    with pytest.raises(SimFileError) as caught:
        SimConfig(speedup=2000.0)
    assert (caught.value.key, caught.value.value, caught.value.allowed) == (
        "speedup", 2000.0, "a finite number > 0 and <= 1000")


def _with_simulator(text: str) -> str:
    return builtin_aircraft_path("paper").read_text() + text


@pytest.mark.parametrize(
    ("text", "key", "value", "allowed", "suggestion"),
    [
        ("[simulator.actuator]\nelevator_time_constant_s = 0.2\n", "simulator.actuator",
         {"elevator_time_constant_s": 0.2}, "actuators", "actuators"),
        ("[simulator.sensors.pitch]\nnoise_stdev = 0.01\n", "simulator.sensors.pitch.noise_stdev", 0.01, "noise_std",
         "noise_std"),
        ("[simulator.sensors.pitch]\nnoise_std = 'low'\n", "simulator.sensors.pitch.noise_std", "low",
         "a finite number >= 0", None),
        ("[simulator.sensors.airspeed]\ndelay_s = -0.02\n", "simulator.sensors.airspeed.delay_s", -0.02,
         "a finite number >= 0", None),
    ],
    ids=["unknown table", "unknown key", "wrong type", "out of range"],
)
def test_simulator_table_of_an_aircraft_file_refuses_in_the_file_error_shape(tmp_path, text, key, value, allowed,
                                                                              suggestion):
    original = builtin_aircraft_path("paper").read_text()
    if key.startswith("simulator.sensors"):  # replace the shipped table rather than define it twice
        table = key.split(".")[2]
        start = original.index(f"[simulator.sensors.{table}]")
        end = original.index("\n\n", start)
        text = original[:start] + text.strip() + original[end:]
    else:
        text = _with_simulator(text)
    path = tmp_path / "plane.toml"
    path.write_text(text)
    aircraft = read_aircraft_file(path)  # the design does not read [simulator]: hil checks it
    with pytest.raises(SimFileError) as caught:
        vehicle_settings(aircraft)
    error = caught.value
    assert (error.file, error.key, error.value, error.suggestion) == (str(path), key, value, suggestion)
    assert allowed in error.allowed and str(error).startswith(f"{path}: {key}: ")

"""SimConfig and the aircraft file's [simulator] table are validated when built."""

from __future__ import annotations

import dataclasses

import pytest

from hil.sim import SimConfig, SimError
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
        (dict(rates_hz={"RAW_IMU": 10.0}), "unknown messages"),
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
    "table, message",
    [
        ({"sensors": {"altitude": {}}}, "not outputs of the aircraft"),
        ({"sensors": {"pitch": {"noise": 1.0}}}, "unknown keys"),
        ({"sensors": {"pitch": {"noise_std": -1.0}}}, "noise_std"),
        ({"actuators": {"elevator_time_constant_s": 0.0}}, "must be > 0"),
        ({"impulse_disturbance": {"pitch": {"t": {"roots": [-1.0, -2.0]}, "psi": {"roots": [-3.0]}}}}, "strictly proper"),
        ({"turbulence": {"sigma_m_s": {"light": 1.0}}}, "sigma_m_s"),
    ],
)
def test_invalid_simulator_table_is_refused(paper_aircraft, table, message):
    with pytest.raises(SimError, match=message):
        vehicle_settings(dataclasses.replace(paper_aircraft, simulator=table))

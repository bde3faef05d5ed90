"""The loop against the real simulator (hil/, its own process) over real UDP, in lockstep."""

from __future__ import annotations

import numpy as np
import pytest

from autopilot.bridge import Bridge
from autopilot.config import FlyConfig, LawConfig, LinkConfig, TimingConfig
from autopilot.link import MavlinkLink
from autopilot.recording import NullRecorder
from autopilot.runner import fly
from autopilot.scenario import parse_scenario_toml
from autopilot.summary import predicted
from hil.sim import SimConfig, run_simulator_process

STEPS = """
name = "steps"
duration_s = 30.0
[[airspeed_m_s]]
kind = "step"
at_s = 1.0
delta = 0.08
[[pitch_rad]]
kind = "step"
at_s = 15.0
delta = 0.01
"""

SATURATE = """
name = "unreachable airspeed for 30 s"
duration_s = 90.0
[[airspeed_m_s]]
kind = "step"
at_s = 1.0
delta = 30.0
[[airspeed_m_s]]
kind = "step"
at_s = 31.0
delta = -30.0
"""


def _sim_config(**overrides) -> SimConfig:
    rates = {"ATTITUDE": 50.0, "VFR_HUD": 50.0, "HIL_STATE_QUATERNION": 50.0}
    base = dict(lockstep=True, turbulence="off", sensor_noise=False, control_rate_hz=50.0, rates_hz=rates)
    return SimConfig(**{**base, **overrides})


def _fly(controller, scenario_text: str, sim_config: SimConfig, recorder=None, law=None):
    scenario = parse_scenario_toml(scenario_text, source="test")
    config = FlyConfig(
        timing=TimingConfig(lockstep=True),
        link=LinkConfig(heartbeat_wait_s=20.0),
        law=law or LawConfig(),
    )
    with run_simulator_process(sim_config) as sim:
        bridge = Bridge(controller, scenario, config)
        with MavlinkLink(sim.connect_url) as link:
            result = fly(bridge, link, recorder or NullRecorder(), duration_s=scenario.duration_s)
    return scenario, bridge, result


@pytest.mark.slow
def test_lockstep_flight_matches_the_design_prediction_and_stays_decoupled(paper) -> None:
    # Noise, turbulence and actuator lags off: the simulator is the linear plant behind MAVLink, so the flown
    # response must be the design's sampled-loop prediction (design.prediction, same discrete controller):
    # RMS difference under 1 % of each step, and the other channel within 1 % of the step (model units).
    c = paper.controller
    scenario, bridge, result = _fly(c, STEPS, _sim_config(actuator_lags=False))
    s = result.series
    assert result.ended == "duration"
    assert all(s.engaged)
    assert bridge.counters.failsafes == 0
    y = np.column_stack([s.measured_airspeed_m_s, s.measured_pitch_rad])
    y_pred, _ = predicted(c, scenario, result, disturbances_sent=False)
    t = np.asarray(s.flight_time_s)
    assert t[1] - t[0] == pytest.approx(0.02, abs=1e-9)
    windows = [(0, 1.0, 15.0, 0.08 / 201.0), (1, 15.0, 30.0, 0.01)]
    scale = np.array([201.0, 1.0])
    for channel, start_s, end_s, step_model in windows:
        w = (t >= start_s) & (t < end_s)
        diff = (y[w, channel] - y_pred[w, channel]) / scale[channel]
        assert np.sqrt(np.mean(diff**2)) < 0.01 * step_model
        other = 1 - channel
        moved = np.abs(y[w, other] - y_pred[w, other]) / scale[other]
        assert moved.max() < 0.01 * step_model
        own = np.abs(y[w, channel] - y[w, channel][0]) / scale[channel]
        assert own.max() > 0.5 * step_model  # the step really happened


def _saturate(controller, anti_windup: str):
    _, bridge, result = _fly(controller, SATURATE, _sim_config(actuator_lags=True), law=LawConfig(anti_windup=anti_windup))
    s = result.series
    t = np.asarray(s.flight_time_s)
    airspeed = np.asarray(s.measured_airspeed_m_s)
    saturating = (t >= 1.0) & (t < 31.0)
    release = int(np.searchsorted(t, 31.0))
    gained = airspeed[release] - 201.0
    after = airspeed[release:] - 201.0
    saturated = np.mean(np.asarray(s.throttle_saturated)[saturating])
    return saturated, gained, after, bridge


@pytest.mark.slow
def test_long_saturation_over_udp_ends_without_windup(paper) -> None:
    # +30 m/s (throttle pinned at full) for 30 s, then back to trim, with the simulator's servo and engine
    # lags on. Bound (docs/flying.md, "Control law"): after the release the airspeed rises by at most 5 % of the
    # speed gained while saturated (the engine's 0.5 s spool lag and 0.5 /s throttle rate limit keep it
    # accelerating briefly, whatever the controller does) and undershoots trim by at most 10 % of it.
    # The same flight without anti-windup winds up: several times more.
    saturated, gained, after, bridge = _saturate(paper.controller, "conditioning")
    assert saturated > 0.9
    assert gained > 5.0
    windup = max(after.max() - gained, -after.min())
    assert after.max() - gained <= 0.05 * gained
    assert -after.min() <= 0.10 * gained
    assert bridge.counters.failsafes == 0
    _, gained_none, after_none, _ = _saturate(paper.controller, "none")
    windup_none = max(after_none.max() - gained_none, -after_none.min())
    assert windup_none > 3.0 * windup

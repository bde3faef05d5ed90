"""The actuator output paths alone, decoded by pymavlink: HIL_ACTUATOR_CONTROLS, RC_CHANNELS_OVERRIDE, the
wing leveller, and the frame encoder they share."""

from __future__ import annotations

from types import SimpleNamespace

import pytest
from pymavlink.dialects.v20 import common as mavlink

from autopilot.config import RcChannel, RcMapping, WingLeveller
from autopilot.encoder import FrameEncoder
from autopilot.outputs import HilOutput, RcOverrideOutput, aileron_pwm
from hil.mavlink import codec

ELEVATOR = SimpleNamespace(min=-0.35, max=0.35)


def _one(frame: bytes):
    (msg,) = mavlink.MAVLink(None).parse_buffer(frame)
    return msg


def test_hil_output_normalises_the_elevator_and_arms_while_engaged() -> None:
    output = HilOutput(FrameEncoder(255, 191), ELEVATOR, lockstep=True)
    packet, elevator_norm, elevator_pwm, throttle_pwm = output.command(0.175, 0.6, True, 40_000, 9.9, None)
    msg = _one(packet)
    assert elevator_norm == pytest.approx(0.5) and (elevator_pwm, throttle_pwm) == (None, None)
    assert msg.controls[1] == pytest.approx(0.5) and msg.controls[3] == pytest.approx(0.6)
    assert msg.time_usec == 40_000 and msg.mode == mavlink.MAV_MODE_FLAG_SAFETY_ARMED and msg.flags == 1
    before_any_frame = _one(output.command(-0.35, 0.0, False, None, 1.25, None)[0])
    assert (before_any_frame.time_usec, before_any_frame.mode, before_any_frame.controls[1]) == (1_250_000, 0, -1.0)
    last = _one(output.stop(0.0, 0.6, None))
    assert (last.time_usec, last.mode, last.flags, last.controls[1]) == (0, 0, 1, 0.0)
    assert (last.get_srcSystem(), last.get_srcComponent(), last.get_seq()) == (255, 191, 2)


def test_rc_override_drives_and_releases_its_channels() -> None:
    rc = RcMapping(elevator=RcChannel(channel=2, reversed=True), throttle=RcChannel(channel=10))
    output = RcOverrideOutput(FrameEncoder(255, 191), ELEVATOR, rc=rc, wing_leveller=WingLeveller(),
                              target_system=1, target_component=1)
    packet, elevator_norm, elevator_pwm, throttle_pwm = output.command(0.175, 0.75, True, None, 0.0, (0.3, 0.0))
    msg = _one(packet)
    assert elevator_norm == pytest.approx(0.5) and (elevator_pwm, throttle_pwm) == (1250, 1750)  # reversed: 1500-250
    assert (msg.chan2_raw, msg.chan10_raw, msg.chan1_raw, msg.chan11_raw) == (1250, 1750, 65535, 0)  # aileron off
    released = _one(output.command(0.175, 0.75, False, None, 0.0, None)[0])
    assert (released.chan2_raw, released.chan10_raw) == (0, 65534)  # channel 10 releases with UINT16_MAX - 1
    assert output.command(0.175, 0.75, False, None, 0.0, None)[2:] == (0, 0)
    last = _one(output.stop(0.0, 0.6, None))
    assert (last.chan2_raw, last.chan10_raw, last.chan1_raw, last.target_system) == (0, 65534, 65535, 1)


def test_the_wing_leveller_commands_against_the_roll_and_is_limited() -> None:
    leveller = WingLeveller(enabled=True, kp_per_rad=1.0, kd_per_rad_s=0.5, limit_norm=0.3)
    channel = RcChannel(channel=1)
    assert aileron_pwm(leveller, channel, True, (0.1, 0.1)) == 1425  # -(0.1 + 0.05) -> 1500 - 75 us
    assert aileron_pwm(leveller, channel, True, (-2.0, 0.0)) == 1650  # limited to +0.3
    assert aileron_pwm(leveller, channel, False, (0.1, 0.0)) == 0 and aileron_pwm(leveller, channel, True, None) == 0
    output = RcOverrideOutput(FrameEncoder(255, 191), ELEVATOR, rc=RcMapping(), wing_leveller=leveller,
                              target_system=1, target_component=1)
    assert _one(output.command(0.0, 0.5, True, None, 0.0, (0.1, 0.1))[0]).chan1_raw == 1425
    assert _one(output.stop(0.0, 0.5, None)).chan1_raw == 0  # the aileron released at the end too


def test_the_encoder_packs_fields_as_pymavlink_packs_the_message() -> None:
    by_fields, by_object = FrameEncoder(255, 191), FrameEncoder(255, 191)
    layout = codec.layout_of(mavlink.MAVLink_hil_actuator_controls_message)
    controls = [0.0, 0.25, 0.0, 0.5] + [0.0] * 12
    for _ in range(300):
        a = by_fields.pack_fields(layout, 123_456, controls, 128, 1)
        b = by_object.pack(by_object.mav.hil_actuator_controls_encode(123_456, controls, 128, 1))
        assert a == b
    pymavlink = mavlink.MAVLink(None, srcSystem=255, srcComponent=191)
    pymavlink.seq = 300 % 256
    assert by_object.pack(by_object.mav.heartbeat_encode(18, 8, 0, 0, 4)) == bytes(
        pymavlink.heartbeat_encode(18, 8, 0, 0, 4).pack(pymavlink)
    )

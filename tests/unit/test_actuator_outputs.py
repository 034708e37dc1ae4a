"""Unit tier: a finned vehicle's actuator outputs — the control core's output channels, the
SERVOn_* parameters that map them to the vehicle's wiring, and the GCS streams that show them."""

from __future__ import annotations

import numpy as np
import pytest

from autopilot.config import load_autopilot_config
from autopilot.config.profiles import load_profiles
from autopilot.control.allocation import ACTUATOR_NAMES
from autopilot.control.reference import CircleReference
from autopilot.frames import ActuatorFrame, StateFrame
from autopilot.links.gcs.outputs import pulse_us
from autopilot.links.gcs.params import ParamTable
from autopilot.links.gcs.telemetry import Snapshot, build
from autopilot.links.mavlink import MavlinkTransport
from autopilot.links.zenoh_link import decode_actuators, encode_actuators
from autopilot.vehicle.core import ControlCore
from autopilot.vehicle_file import read_vehicle_file

REMUS = read_vehicle_file("remus100")
CONFIG = load_autopilot_config(REMUS.autopilot)
PROFILES = load_profiles(REMUS.autopilot, REMUS.profiles)


def cruise_frame(t=0.0):
    return StateFrame(int(t * 1e6), 0, np.array([0.0, 0.0, 5.0]), np.array([1.0, 0.0, 0.0, 0.0]),
                      np.array([1.5, 0.0, 0.0]), np.zeros(3))


def tick(config):
    core = ControlCore(PROFILES.controller_for(config), CircleReference(50.0, 1.5, origin=(3.0, -2.0, 5.0)),
                       config.controller.limits)
    core.arm()
    return core.tick(cruise_frame(), 0.01)


def test_the_core_sends_output_channels_of_the_allocated_actuators():
    r = tick(CONFIG)
    act = r.command.actuators
    assert act is not None and act[0] > 0, "the propeller turns"
    out = r.frame.outputs
    assert out.shape == (8,)
    np.testing.assert_allclose(out[:5], CONFIG.actuators.normalised(act))   # the default map: identity
    assert not out[5:].any()
    assert np.all(np.abs(out) <= 1.0)


def test_servo_parameters_remap_reverse_and_trim_without_code_changes():
    table = ParamTable(CONFIG)
    for name, value in (("SERVO4_REVERSED", 1.0), ("SERVO2_TRIM", 0.05), ("SERVO2_FUNCTION",
                                                                          ACTUATOR_NAMES.index("fin_bottom") + 1.0),
                        ("SERVO3_FUNCTION", ACTUATOR_NAMES.index("fin_top") + 1.0)):
        result = table.propose(name, value, armed=False, max_ref_speed=None)
        assert result.accepted, (name, result.reason)
        if name == "SERVO2_FUNCTION":      # fin_bottom twice, fin_top nowhere: accepted, arming refused
            assert "arming will be refused" in result.reason and table.config.actuators.problems, result.reason
    assert not table.config.actuators.problems
    base, new = tick(CONFIG), tick(table.config)
    c = CONFIG.actuators.normalised(base.command.actuators)
    servo2 = table.config.actuators.channels.servos[1]
    assert new.frame.outputs[1] == pytest.approx(servo2.output(c[2]))        # channel 2 now drives fin_bottom
    assert new.frame.outputs[2] == pytest.approx(c[1])                       # channel 3 fin_top
    assert new.frame.outputs[3] == pytest.approx(-c[3])                      # channel 4 reversed
    gone = table.propose("SERVO1_FUNCTION", 0.0, armed=False, max_ref_speed=None)
    assert "leaves propeller without an output channel" in gone.reason and "arming will be refused" in gone.reason


def test_the_channels_cross_both_transports():
    frame = ActuatorFrame(1000, 0.1, np.array([0.2, 0.3, 0.4]), outputs=np.array([0.5, -0.25, 0.125, 1.0, -1.0]))
    z = decode_actuators(encode_actuators(frame))
    assert len(encode_actuators(frame)) == 148
    np.testing.assert_array_equal(z.channels, frame.channels)
    torque = ActuatorFrame(1000, 0.1, np.array([0.2, 0.3, 0.4]))
    assert len(encode_actuators(torque)) == 52 and decode_actuators(encode_actuators(torque)).outputs is None
    autopilot = MavlinkTransport.__new__(MavlinkTransport)
    from pymavlink.dialects.v20 import common as mavlink2
    autopilot._mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    msg = mavlink2.MAVLink(None).parse_buffer(MavlinkTransport.encode_actuators(autopilot, frame))[0]
    got = MavlinkTransport._to_actuators(autopilot, msg)
    np.testing.assert_allclose(got.channels, frame.channels, rtol=1e-7)      # float32 on the wire


def test_actuator_output_status_and_servo_output_raw_show_the_outputs():
    out = np.array([0.6, 0.1, -0.1, 0.5, -1.0, 0.0, 0.0, 0.0])
    s = Snapshot(time_boot_ms=1234, custom_mode=0, armed=True, critical=False, time_usec=1_234_000, actuators=out)
    status = build("actuator_output_status", s, CONFIG.geodetic)[0]
    assert status.active == 0xFF and list(status.actuator[:8]) == pytest.approx(list(out))
    raw = build("servo_output_raw", s, CONFIG.geodetic)[0]
    assert (raw.servo1_raw, raw.servo2_raw, raw.servo5_raw, raw.servo6_raw, raw.servo9_raw) == (1800, 1550, 1000, 1500, 0)
    assert raw.time_usec == 1_234_000 and raw.port == 0
    assert pulse_us(2.0) == 2000 and pulse_us(float("nan")) == 1500

"""The CAN motor backend against a stand-in ODrive on python-can's virtual bus: arming,
torque, encoder, the lost bus, error frames, motor errors, and the controller core in front."""

from __future__ import annotations

import math
import time
import uuid

import can
import pytest
from standin_odrive import WATCHDOG_TIMER_EXPIRED, StandInODrive

from controller.messages import GuidanceFlags
from controller.motors import make_motor
from controller.motors.can_motor import CanMotor
from controller.motors.can_profiles import ODRIVE, PROFILES

NODE = 3


@pytest.fixture
def rig():
    channel = f"steerlab-{uuid.uuid4().hex}"
    odrive = StandInODrive(channel, NODE)
    bus = can.Bus(interface="virtual", channel=channel)
    # timeouts long enough for a loaded test machine (the defaults are 0.3 s and 0.05 s)
    motor = CanMotor(
        bus, node_id=NODE, gear_ratio=2.0, max_motor_torque=1.0, heartbeat_timeout=1.0,
        feedback_timeout=0.5,
    )  # fmt: skip
    yield odrive, motor
    motor.close()
    bus.shutdown()
    odrive.close()


def run_for(motor: CanMotor, seconds: float, torque: float | None = None) -> None:
    """Poll (and command) at about 1 kHz for `seconds` of wall time."""
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        now = time.monotonic()
        if torque is not None:
            motor.command(torque, now)
        motor.poll(now)
        time.sleep(0.001)


def wait_until(condition, timeout: float = 3.0) -> None:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if condition():
            return
        time.sleep(0.002)
    raise AssertionError("condition not met in time")


def test_open_arms_the_motor_in_torque_mode(rig):
    odrive, motor = rig
    wait_until(lambda: odrive.snapshot()["state"] == ODRIVE.closed_loop_state)
    assert odrive.received[:4] == [0x18, 0x0B, 0x0E, 0x07]  # clear, mode, zero, arm
    assert (odrive.control_mode, odrive.input_mode) == (1, 1)
    assert motor.fault is None


def test_torque_and_encoder(rig):
    odrive, motor = rig
    wait_until(lambda: odrive.snapshot()["state"] == 8)
    applied = motor.command(0.8, time.monotonic())  # rim torque; gear 2 → 0.4 at the shaft
    assert applied == pytest.approx(0.8)
    wait_until(lambda: odrive.snapshot()["torque"] == pytest.approx(0.4))
    run_for(motor, 0.3, torque=0.8)
    assert motor.fault is None
    reading = motor.poll(time.monotonic())
    state = odrive.snapshot()
    # rev → rad, divided by the gear ratio; the encoder message is at most 5 ms old
    assert reading.angle == pytest.approx(state["position"] * math.pi, abs=0.05)
    assert reading.angle > 0 and reading.angular_rate > 0
    # clipped to the motor's limit: 3 N·m at the rim would be 1.5 at the shaft
    assert motor.command(3.0, time.monotonic()) == pytest.approx(2.0)
    wait_until(lambda: odrive.snapshot()["torque"] == pytest.approx(1.0))
    assert motor.command(math.nan, time.monotonic()) == 0.0


def test_lost_bus_is_a_fault_and_stops_the_motor(rig):
    odrive, motor = rig
    wait_until(lambda: odrive.snapshot()["state"] == 8)
    run_for(motor, 0.1, torque=0.5)
    assert motor.fault is None
    odrive.silence()  # the motor's messages stop arriving
    start = time.monotonic()
    while motor.fault is None and time.monotonic() - start < 2.0:
        motor.command(0.5, time.monotonic())
        motor.poll(time.monotonic())
        time.sleep(0.001)
    assert "no encoder estimate" in motor.fault
    assert time.monotonic() - start < motor.feedback_timeout + 0.5
    assert motor.command(0.5, time.monotonic()) == 0.0
    wait_until(lambda: odrive.snapshot()["torque"] == 0.0 and odrive.snapshot()["state"] == 1)


def test_error_frame_is_a_fault(rig):
    odrive, motor = rig
    wait_until(lambda: odrive.snapshot()["state"] == 8)
    odrive.error_frame()
    wait_until(lambda: (motor.poll(time.monotonic()), motor.fault)[1] is not None)
    assert motor.fault == "CAN error frame on the bus"
    assert motor.poll(time.monotonic()) is None


def test_motor_error_is_a_fault(rig):
    odrive, motor = rig
    wait_until(lambda: odrive.snapshot()["state"] == 8)
    run_for(motor, 0.05, torque=0.2)
    odrive.fail(0x40)
    wait_until(lambda: (motor.poll(time.monotonic()), motor.fault)[1] is not None)
    assert motor.fault == "motor reports error 0x40" and motor.motor_error == 0x40


def test_closed_bus_is_a_fault(rig):
    _, motor = rig
    motor.bus.shutdown()
    assert motor.command(0.5, time.monotonic()) == 0.0
    assert motor.fault.startswith("CAN send failed")


def test_the_motors_own_watchdog_disarms_a_silent_host(rig):
    """What the motor-side watchdog does when the host dies (the stand-in's model of it)."""
    odrive, motor = rig
    wait_until(lambda: odrive.snapshot()["state"] == 8)
    run_for(motor, 0.05, torque=0.3)
    time.sleep(odrive.watchdog_timeout + 0.1)  # the host says nothing
    assert odrive.snapshot()["state"] == 1
    assert odrive.snapshot()["error"] & WATCHDOG_TIMER_EXPIRED
    wait_until(lambda: (motor.poll(time.monotonic()), motor.fault)[1] is not None)


def test_controller_core_flags_a_lost_motor_as_watchdog(rig):
    from controller.controller_node import ControllerCore, ControllerOptions
    from controller.messages import VehicleState

    odrive, motor = rig
    wait_until(lambda: odrive.snapshot()["state"] == 8)
    core = ControllerCore(ControllerOptions(law="tlc"), motor, time.monotonic())

    def state(seq: int) -> bytes:
        return VehicleState(seq=seq, t=seq * 0.001, s=seq * 0.036, lateral_offset=1.0,
                            heading_error=0.02, steering_wheel_angle=0.0,
                            speed=36.0, yaw_rate=0.0, road_curvature=0.0,
                            lane_width=3.0, lateral_velocity=0.0,
                            course_error=0.02).to_bytes()  # fmt: skip

    seq = 0
    for _ in range(50):
        core.tick(time.monotonic())
        command = core.handle_state(state(seq), time.monotonic())
        seq += 1
        time.sleep(0.001)
    assert command.torque < 0 and not command.flags & GuidanceFlags.WATCHDOG
    wait_until(lambda: odrive.snapshot()["torque"] < 0)
    odrive.silence()
    end = time.monotonic() + 2.0
    while motor.fault is None and time.monotonic() < end:
        core.tick(time.monotonic())
        core.handle_state(state(seq), time.monotonic())
        seq += 1
        time.sleep(0.001)
    command = core.handle_state(state(seq), time.monotonic())
    assert command.flags & GuidanceFlags.WATCHDOG and command.torque == 0.0
    assert core.health(time.monotonic()).values["motor_fault"] == motor.fault


def test_profiles_and_bad_options():
    assert PROFILES["odrive"].arbitration_id(3, "set_torque") == 3 << 5 | 0x0E
    assert ODRIVE.messages["encoder"].unpack(ODRIVE.messages["encoder"].pack(position=1.5,
                                                                          velocity=-2.0)) == {
        "position": 1.5, "velocity": -2.0}  # fmt: skip
    bus = can.Bus(interface="virtual", channel=f"steerlab-{uuid.uuid4().hex}")
    try:
        with pytest.raises(ValueError, match="profile must be one of"):
            CanMotor(bus, profile="nope")
        with pytest.raises(ValueError, match="node id"):
            CanMotor(bus, node_id=64)
        with pytest.raises(ValueError, match="gear_ratio"):
            CanMotor(bus, gear_ratio=0.0)
    finally:
        bus.shutdown()
    with pytest.raises(ValueError, match="cannot open CAN bus"):
        make_motor("can", interface="socketcan", channel="steerlab-no-such-can")

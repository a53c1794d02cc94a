"""EG2 driver against our emulated Modbus RTU slave (real bytes over a pty), with faults."""

from __future__ import annotations

import dataclasses
import time

import pytest
import serial
from hw_fixtures import OK_CONFIG, SLACK_S

from agpt.hardware.base import GripperStatus
from agpt.hardware.eg2 import EG2Config, EG2Gripper
from agpt.hardware.emulated.faults import FaultInjector
from agpt.hardware.emulated.modbus_slave import EG2ModbusSlave, modbus_crc16, rtu_frame
from agpt.hardware.emulated.model import KinematicGripper
from agpt.hardware.errors import (
    DeviceFault,
    DeviceTimeout,
    FramingError,
    HardwareError,
    ModbusExceptionReply,
)
from agpt.hardware.profiles import EG2_4C2

FAST = EG2Config(attempt_timeout_s=0.04, retries=1, call_budget_s=0.1, connect_budget_s=2.0)


def wait_for(predicate, timeout_s: float = 3.0):  # type: ignore[no-untyped-def]
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.01)
    raise AssertionError("condition not reached")


def test_modbus_crc_known_vector() -> None:
    # Read holding registers 0x0000 x 1 from slave 1: the textbook frame 01 03 00 00 00 01 84 0A.
    assert rtu_frame(bytes.fromhex("010300000001")) == bytes.fromhex("010300000001840a")
    assert modbus_crc16(b"123456789") == 0x4B37


def test_grasp_on_the_kinematic_model(
    gripper: EG2Gripper, model: KinematicGripper, slave: EG2ModbusSlave
) -> None:
    state = gripper.read_state()
    assert state.opening == 1000 and state.status is GripperStatus.OPEN and state.force == 0
    sent = gripper.command(opening=0, speed=1000, force=300)
    assert model.commands[-1] == sent
    closing = wait_for(lambda: (s := gripper.read_state()).status == GripperStatus.CLOSING and s)
    assert closing.opening < 1000
    held = wait_for(
        lambda: (s := gripper.read_state()).status == GripperStatus.STOPPED_ON_OBJECT and s
    )
    # Object contact at 400; the fingers squeeze until the spring force reaches the limit 300.
    assert held.force == 300 and held.opening == 385
    assert held.force_n == pytest.approx(300 * EG2_4C2.max_force_n / 1000)
    assert gripper.opening_to_mm(held.opening) == pytest.approx(385 * 70 / 1000)
    gripper.command(opening=1000, speed=500, force=300)
    wait_for(lambda: gripper.read_state().status == GripperStatus.OPEN)
    gripper.stop()
    assert model.stops == 1
    gripper.clear_error()
    assert model.clears == 1

    p = EG2_4C2
    used = set(slave.accesses)
    assert {(3, a) for a in range(p.state_start, p.state_start + p.state_count)} <= used
    assert {(16, a) for a in range(p.setpoint_start, p.setpoint_start + 3)} <= used
    assert {(6, p.stop_register), (6, p.clear_error_register)} <= used


def test_exception_replies(gripper: EG2Gripper) -> None:
    instr = gripper._instr()
    cases = [
        (lambda: instr.read_registers(2000, 2), 2),  # unmapped
        (lambda: instr.read_registers(EG2_4C2.state_start, 7), 2),  # runs past the block
        (lambda: instr.write_register(EG2_4C2.state_start, 1, functioncode=6), 2),  # read-only
        (lambda: instr.write_registers(EG2_4C2.setpoint_start, [1001, 0, 0]), 3),  # > 1000
        (lambda: instr.write_register(EG2_4C2.stop_register, 7, functioncode=6), 3),
        (lambda: instr.read_register(EG2_4C2.state_start, functioncode=4), 1),  # fc 4 unsupported
    ]
    for op, code in cases:
        with pytest.raises(ModbusExceptionReply) as info:
            gripper._call(op)
        assert info.value.code == code
    assert gripper.counters["retries"] == 0
    # The rejected set-point write changed nothing.
    assert instr.read_registers(EG2_4C2.setpoint_start, 3) == [0, 0, 0]
    with pytest.raises(ValueError):
        gripper.command(1001, 0, 0)  # caught before the wire


def test_serial_like_object_is_used_and_not_closed(slave: EG2ModbusSlave) -> None:
    ser = serial.Serial(slave.path, baudrate=115200, timeout=0.1)
    g = EG2Gripper(ser, config=OK_CONFIG)
    g.connect()
    assert g.read_state().opening == 1000
    g.disconnect()
    assert ser.is_open
    ser.close()


def test_connect_errors(slave: EG2ModbusSlave) -> None:
    with pytest.raises(HardwareError):
        EG2Gripper("/dev/does-not-exist", config=FAST).connect()
    with pytest.raises(HardwareError):
        EG2Gripper(slave.path, config=FAST).read_state()  # not connected
    cfg = dataclasses.replace(FAST, connect_budget_s=0.15)
    t0 = time.monotonic()
    with pytest.raises(DeviceTimeout):
        EG2Gripper(slave.path, slave_id=2, config=cfg).connect()  # nobody answers id 2
    assert time.monotonic() - t0 <= 0.15 + SLACK_S
    assert slave.stats.other_slave >= 1


def test_crc_error_retried(slave: EG2ModbusSlave, injector: FaultInjector) -> None:
    g = EG2Gripper(slave.path, config=OK_CONFIG)
    g.connect()
    injector.corrupt_next(1)
    assert g.read_state().opening == 1000
    assert (g.counters["framing_errors"], g.counters["retries"]) == (1, 1)
    injector.corrupt_next(OK_CONFIG.retries + 1)
    with pytest.raises(FramingError, match="3 attempt"):
        g.read_state()
    assert injector.counts["crc"] == 1 + OK_CONFIG.retries + 1
    g.disconnect()


@pytest.mark.parametrize("fault", ["drop_byte", "truncate", "garbage"])
def test_damaged_replies_become_framing_errors(
    slave: EG2ModbusSlave, injector: FaultInjector, fault: str
) -> None:
    # The CI-proof attempt timeout: a reply delayed by a loaded machine must not pass for a
    # damaged one (FAST's 40 ms flaked under the full suite).
    g = EG2Gripper(slave.path, config=dataclasses.replace(OK_CONFIG, retries=0))
    g.connect()
    if fault == "drop_byte":
        injector.drop_byte_next(1)
    elif fault == "truncate":
        injector.truncate_next(1)
    else:
        injector.garbage_next(5)
    # A short reply ends at the attempt timeout as an incomplete frame; garbage in front of a
    # reply breaks the address/CRC check. Either way: a framing error, never a wrong value.
    with pytest.raises(FramingError):
        g.read_state()
    assert g.read_state().opening == 1000  # the link recovers on the next call
    g.disconnect()


def test_silence_times_out_within_budget(slave: EG2ModbusSlave, injector: FaultInjector) -> None:
    g = EG2Gripper(slave.path, config=FAST)
    g.connect()
    injector.configure(silent=True)
    for call in (g.read_state, lambda: g.command(500, 500, 500), g.stop):
        t0 = time.monotonic()
        with pytest.raises(DeviceTimeout):
            call()
        assert time.monotonic() - t0 <= FAST.call_budget_s + SLACK_S
    # Retries bounded: at most 1 + retries attempts per call (fewer if load ate the budget).
    assert 3 <= g.counters["timeouts"] <= 3 * (1 + FAST.retries)
    injector.configure(silent=False)
    # Only the replies were lost: the device executed the command and then the stop.
    assert g.read_state().status is GripperStatus.STOPPED
    g.disconnect()


def test_late_reply_does_not_poison_the_next_call(
    slave: EG2ModbusSlave, injector: FaultInjector
) -> None:
    g = EG2Gripper(slave.path, config=dataclasses.replace(FAST, retries=0))
    g.connect()
    injector.delay_next(0.08)  # longer than the 40 ms attempt timeout
    with pytest.raises(DeviceTimeout):
        g.read_state()
    time.sleep(0.1)  # the late reply lands in the input buffer
    g.command(900, 100, 100)  # the buffer is flushed before the request: the write succeeds
    assert g.read_state().opening <= 1000
    g.disconnect()


def test_budget_caps_retries(slave: EG2ModbusSlave, injector: FaultInjector) -> None:
    # Budget for one and a half attempts: the second attempt gets only what is left.
    cfg = EG2Config(attempt_timeout_s=0.04, retries=5, call_budget_s=0.06)
    g = EG2Gripper(slave.path, config=cfg)
    g.connect()
    injector.configure(silent=True)
    t0 = time.monotonic()
    with pytest.raises(DeviceTimeout):
        g.read_state()
    # The proof is the count: not 6 attempts, the budget ran out first (one attempt only if a
    # loaded box delayed the first). The time is only checked for a hang: on a busy CI machine
    # the pty round trips alone can overrun a tight bound (this test flaked with 50 ms slack).
    assert 1 <= g.counters["timeouts"] <= 2
    assert time.monotonic() - t0 <= cfg.call_budget_s + 1.0
    injector.configure(silent=False)
    g.disconnect()


def test_device_fault_codes(
    slave: EG2ModbusSlave, injector: FaultInjector, model: KinematicGripper
) -> None:
    g = EG2Gripper(slave.path, config=OK_CONFIG)
    g.connect()
    injector.raise_device_fault(3)
    state = g.read_state()
    assert state.faulted and state.error_code == 3
    assert g.fault_info(3).name == "over_current"
    with pytest.raises(DeviceFault, match="over_current") as info:
        g.check_fault()
    assert info.value.code == 3
    n_before = len(model.commands)
    g.command(0, 500, 500)  # a faulted device ignores motion
    assert len(model.commands) == n_before
    g.clear_error()
    assert not g.read_state().faulted

    strict = EG2Gripper(slave.path, config=dataclasses.replace(OK_CONFIG, raise_on_fault=True))
    strict.connect()
    model.set_error(8)  # a fault of the device model itself, not injected
    with pytest.raises(DeviceFault, match="not clearable") as info:
        strict.read_state()
    assert info.value.code == 8
    assert strict.last_state is not None and strict.last_state.error_code == 8
    strict.clear_error()
    assert strict.read_state().error_code == 0
    assert strict.fault_info(99).name == "unknown_99"
    strict.disconnect()
    g.disconnect()


def test_injector_rates_are_seeded(slave: EG2ModbusSlave, injector: FaultInjector) -> None:
    g = EG2Gripper(slave.path, config=dataclasses.replace(OK_CONFIG, retries=3))
    g.connect()
    injector.configure(crc_corrupt_p=0.3)
    for _ in range(30):
        g.read_state()  # 0.3 per reply, 4 tries: failure odds 0.8 % per call
    injector.configure(crc_corrupt_p=0.0)
    assert injector.counts["crc"] == g.counters["framing_errors"] > 0
    assert [e.kind for e in injector.events] == ["crc"] * injector.counts["crc"]
    g.disconnect()

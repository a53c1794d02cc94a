"""The EG2-4B1 driver (agpt.hardware.eg2_4b) over a pty: against a reference device written here
from the protocol description (its own frame code, not agpt.hardware.eg2_frame), and against the
emulated EG2-4B1 (agpt.hardware.emulated.eg2_4b_slave) on the kinematic model, with faults.

Timeouts are proven by the driver's attempt counters; the wall-time checks only catch a hang.
"""

from __future__ import annotations

import dataclasses
import threading
import time
from collections.abc import Callable, Iterator

import pytest
from hw_fixtures import OK_CONFIG, SLACK_S

from agpt.hardware import open_gripper
from agpt.hardware.base import GripperStatus
from agpt.hardware.eg2 import EG2Config, EG2Gripper
from agpt.hardware.eg2_4b import CommandRefused, EG2FrameGripper
from agpt.hardware.emulated.eg2_4b_slave import EG2FrameSlave
from agpt.hardware.emulated.faults import FaultInjector
from agpt.hardware.emulated.modbus_slave import EG2ModbusSlave
from agpt.hardware.emulated.model import KinematicGripper, KinematicGripperParams
from agpt.hardware.emulated.pty import PtyPair
from agpt.hardware.errors import DeviceFault, DeviceTimeout, FramingError, HardwareError
from agpt.hardware.ports import probe
from agpt.hardware.profiles import EG2_4B1

# -------------------------------------------------------------------------------------------------
# The reference device: the protocol as documented, written independently of the driver's code
# -------------------------------------------------------------------------------------------------

REQ = bytes([0xEB, 0x90])
REP = bytes([0xEE, 0x16])


def ref_frame(header: bytes, device_id: int, cmd: int, data: bytes = b"") -> bytes:
    length = 1 + len(data)
    return (
        header
        + bytes([device_id, length, cmd])
        + data
        + bytes([(device_id + length + cmd + sum(data)) % 256])
    )


def le(*values: int) -> bytes:
    out = b""
    for v in values:
        out += bytes([v & 0xFF, v >> 8])
    return out


class RefDevice:
    """An EG2-4B1 as the protocol description says: replies to 0x41 / 0x14 / 0xD9 / 0x13 from its
    fields, acknowledges actions with 1. ``mode`` damages the replies; ``requests`` keeps every
    request's raw bytes."""

    def __init__(self) -> None:
        self.pty = PtyPair()
        self.device_id = 1
        self.status, self.faults, self.temperature = 1, 0, 31
        self.opening, self.force_setpoint = 1000, 0
        self.force_opening, self.force, self.threshold = 1000, 0, 0
        self.ack = 1
        self.mode = "ok"
        self.requests: list[bytes] = []
        self._buf = b""
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    @property
    def path(self) -> str:
        return self.pty.path

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self.pty.close()

    def _run(self) -> None:
        while not self._stop.is_set():
            self._buf += self.pty.read(0.01)
            while True:
                start = self._buf.find(REQ)
                if start < 0 or len(self._buf) < start + 4:
                    break
                end = start + 5 + self._buf[start + 3]
                if len(self._buf) < end:
                    break
                raw, self._buf = self._buf[start:end], self._buf[end:]
                self.requests.append(raw)
                self._reply(raw[4], raw[5:-1])

    def _reply(self, cmd: int, data: bytes) -> None:
        if cmd == 0x41:
            body = bytes([self.status, self.faults, self.temperature])
            body += le(self.opening, self.force_setpoint)
        elif cmd == 0x14:
            body = le(self.force_opening, self.force, self.threshold)
        elif cmd == 0xD9:
            body = le(self.opening)
        elif cmd == 0x13:
            body = le(1000, 0)
        else:
            body = bytes([self.ack])
        mode = self.mode
        if mode == "silent":
            return
        reply = ref_frame(REP, self.device_id, cmd, body)
        if mode == "bad_sum":
            reply = reply[:-1] + bytes([(reply[-1] + 1) % 256])
        elif mode == "wrong_header":
            reply = REQ + reply[2:]
        elif mode == "wrong_id":
            reply = ref_frame(REP, self.device_id + 1, cmd, body)
        elif mode == "wrong_cmd":
            reply = ref_frame(REP, self.device_id, cmd ^ 0x01, body)
        elif mode == "truncated":
            reply = reply[: len(reply) - 3]
        elif mode == "garbage":
            reply = bytes([0x55, 0xAA, 0x00]) + reply
        self.pty.write(reply)


@pytest.fixture
def ref() -> Iterator[RefDevice]:
    d = RefDevice()
    yield d
    d.close()


@pytest.fixture
def drv(ref: RefDevice) -> Iterator[EG2FrameGripper]:
    g = EG2FrameGripper(ref.path, config=dataclasses.replace(OK_CONFIG, retries=1))
    g.connect()
    yield g
    g.disconnect()


# -------------------------------------------------------------------------------------------------
# Bytes on the wire
# -------------------------------------------------------------------------------------------------


def test_each_command_is_the_documented_frame(ref: RefDevice, drv: EG2FrameGripper) -> None:
    def sent_by(call: Callable[[], object]) -> list[bytes]:
        n = len(ref.requests)
        call()
        return ref.requests[n:]

    # connect() read the state: the force read, then the run state.
    assert ref.requests == [bytes.fromhex("eb90 01 01 14 16"), bytes.fromhex("eb90 01 01 41 43")]
    # Opening 1000: open (0x11) at the speed.
    assert sent_by(lambda: drv.command(1000, 300, 40)) == [ref_frame(REQ, 1, 0x11, le(300))]
    # Opening 0: close-and-hold (0x18) with speed and force; force 40 is below the device's 50.
    assert sent_by(lambda: drv.command(0, 250, 40)) == [bytes.fromhex("eb90 01 05 18 fa00 3200 4a")]
    assert drv.last_command is not None and drv.last_command.force == 50
    assert sent_by(lambda: drv.command(0, 0, 1000)) == [ref_frame(REQ, 1, 0x18, le(1, 1000))]
    # In between, no object: seek (0x54), which carries neither speed nor force.
    assert sent_by(lambda: drv.command(500, 300, 40)) == [ref_frame(REQ, 1, 0x54, le(500))]
    sent = drv.command(500, 300, 40)
    assert (sent.opening, sent.speed, sent.force) == (500, EG2_4B1.seek_speed, EG2_4B1.seek_force)
    # On an object (force read 250 at opening 478): closing further with a force limit is the
    # closing command at that force; opening up, or closing at full force, is a seek.
    ref.force_opening, ref.force = 478, 250
    drv.read_state()
    assert sent_by(lambda: drv.command(470, 300, 100)) == [ref_frame(REQ, 1, 0x18, le(300, 100))]
    assert sent_by(lambda: drv.command(490, 300, 100)) == [ref_frame(REQ, 1, 0x54, le(490))]
    assert sent_by(lambda: drv.command(470, 300, 1000)) == [ref_frame(REQ, 1, 0x54, le(470))]
    # The rest of the protocol the driver speaks.
    assert sent_by(drv.stop) == [bytes.fromhex("eb90 01 01 16 18")]
    assert sent_by(drv.read_opening) == [ref_frame(REQ, 1, 0xD9)]
    assert sent_by(drv.read_limits) == [ref_frame(REQ, 1, 0x13)]
    assert sent_by(lambda: drv.set_limits(900, 10)) == [ref_frame(REQ, 1, 0x12, le(900, 10))]
    with pytest.raises(ValueError):
        drv.command(1001, 0, 0)  # caught before the wire
    assert drv.counters["retries"] == 0


def test_close_command_and_id_come_from_the_profile(ref: RefDevice) -> None:
    ref.device_id = 7
    profile = dataclasses.replace(EG2_4B1, close_command=0x10)
    g = EG2FrameGripper(ref.path, slave_id=7, profile=profile, config=OK_CONFIG)
    g.connect()
    g.command(0, 100, 200)
    assert ref.requests[-1] == ref_frame(REQ, 7, 0x10, le(100, 200))
    g.disconnect()
    assert ref.requests[-1] == ref_frame(REQ, 7, 0x16)  # disconnect() stops


def test_read_state_decodes_both_replies(ref: RefDevice, drv: EG2FrameGripper) -> None:
    ref.status, ref.faults, ref.temperature = 6, 0, 37
    ref.opening, ref.force_setpoint = 480, 300
    ref.force_opening, ref.force, ref.threshold = 478, 250, 300
    s = drv.read_state()
    assert (s.opening, s.force, s.temperature_c, s.error_code) == (478, 250, 37, 0)
    assert s.status is GripperStatus.STOPPED_ON_OBJECT
    assert s.force_n == pytest.approx(250 * EG2_4B1.max_force_n / 1000)
    assert s.current_ma == 0  # the protocol has no current reading
    rs = drv.last_run_state
    assert rs is not None and (rs.opening, rs.force_setpoint, rs.force_threshold) == (480, 300, 300)
    ref.status = 9  # outside the table
    assert drv.read_state().status is GripperStatus.UNKNOWN


# -------------------------------------------------------------------------------------------------
# Damaged replies, silence, refusals, faults
# -------------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "mode", ["bad_sum", "wrong_header", "wrong_id", "wrong_cmd", "truncated", "garbage"]
)
def test_damaged_replies_are_framing_errors_never_a_state(
    ref: RefDevice, drv: EG2FrameGripper, mode: str
) -> None:
    good = drv.last_state
    assert good is not None and good.opening == 1000
    ref.opening = ref.force_opening = 123  # what a damaged reply would carry
    ref.mode = mode
    t0 = time.monotonic()
    with pytest.raises(FramingError, match="2 attempt"):
        drv.read_state()
    with pytest.raises(FramingError):
        drv.command(500, 300, 300)
    # Each call: 1 + retries attempts, every one a framing error (no timeout: the bytes came).
    assert drv.counters["framing_errors"] == 4 and drv.counters["timeouts"] == 0
    assert drv.counters["retries"] == 2
    assert time.monotonic() - t0 <= 2 * OK_CONFIG.call_budget_s + SLACK_S  # a hang check only
    assert drv.last_state is good  # never a wrong state
    ref.mode = "ok"
    assert drv.read_state().opening == 123  # the link recovers on the next call


def test_silent_device_times_out_bounded(ref: RefDevice) -> None:
    cfg = EG2Config(attempt_timeout_s=0.05, retries=2, call_budget_s=0.5, connect_budget_s=0.2)
    g = EG2FrameGripper(ref.path, config=cfg)
    g.connect()
    ref.mode = "silent"
    for call in (g.read_state, lambda: g.command(500, 500, 500), g.stop):
        t0 = time.monotonic()
        with pytest.raises(DeviceTimeout):
            call()
        assert time.monotonic() - t0 <= cfg.call_budget_s + SLACK_S  # a hang check only
    # The proof: at most 1 + retries attempts per call, all timeouts.
    assert 3 <= g.counters["timeouts"] == g.counters["transactions"] - 2 <= 3 * (1 + cfg.retries)
    ref.mode = "ok"
    g.disconnect()
    # Connecting to a silent device gives up after the connect budget.
    ref.mode = "silent"
    with pytest.raises(DeviceTimeout):
        EG2FrameGripper(ref.path, config=cfg).connect()


def test_refused_action_is_typed_and_not_retried(ref: RefDevice, drv: EG2FrameGripper) -> None:
    ref.ack = 0
    n = drv.counters["transactions"]
    with pytest.raises(CommandRefused, match="refused seek") as info:
        drv.command(500, 300, 300)
    assert isinstance(info.value, DeviceFault) and info.value.code == 0
    assert drv.counters["transactions"] == n + 1 and drv.counters["refusals"] == 1


def test_fault_bits(ref: RefDevice, drv: EG2FrameGripper) -> None:
    ref.faults = 0x05
    s = drv.read_state()
    assert s.faulted and s.error_code == 0x05
    assert drv.fault_info(0x05).name == "stall+over_current"
    with pytest.raises(DeviceFault, match="stall\\+over_current") as info:
        drv.check_fault()
    assert info.value.code == 0x05
    with pytest.raises(DeviceFault, match="power-cycle"):
        drv.clear_error()  # no clear command is known: it says so while a fault is latched
    ref.faults = 0
    drv.clear_error()  # nothing latched: nothing to do
    strict = EG2FrameGripper(ref.path, config=dataclasses.replace(OK_CONFIG, raise_on_fault=True))
    strict.connect()
    ref.faults = 0x10
    with pytest.raises(DeviceFault, match="communication"):
        strict.read_state()
    assert strict.last_state is not None and strict.last_state.error_code == 0x10
    strict.disconnect()


def test_not_connected_and_bad_port() -> None:
    with pytest.raises(HardwareError, match="not connected"):
        EG2FrameGripper("/dev/null").read_state()
    with pytest.raises(HardwareError):
        EG2FrameGripper("/dev/does-not-exist").connect()


# -------------------------------------------------------------------------------------------------
# Against the emulated EG2-4B1 on the kinematic model
# -------------------------------------------------------------------------------------------------


@pytest.fixture
def injector4b() -> FaultInjector:
    return FaultInjector(seed=99)


@pytest.fixture
def model4b() -> KinematicGripper:
    return KinematicGripper(KinematicGripperParams(object_opening=400.0, max_force_n=40.0))


@pytest.fixture
def slave4b(model4b: KinematicGripper, injector4b: FaultInjector) -> Iterator[EG2FrameSlave]:
    with EG2FrameSlave(model4b, injector=injector4b, turnaround_s=0.001) as s:
        yield s


def wait_for(predicate: Callable[[], object], tries: int = 300) -> object:
    for _ in range(tries):  # bounded by a count: each try is one state read plus 10 ms
        value = predicate()
        if value:
            return value
        time.sleep(0.01)
    raise AssertionError("condition not reached")


def test_grasp_through_the_emulated_eg2_4b(
    slave4b: EG2FrameSlave, model4b: KinematicGripper
) -> None:
    g = open_gripper(slave4b.path, "eg2-4b1", config=OK_CONFIG)
    assert isinstance(g, EG2FrameGripper)
    assert g.read_state().status is GripperStatus.OPEN
    sent = g.command(0, 1000, 300)
    assert model4b.commands[-1] == sent
    # The opening and force (0x14) and the status (0x41) are two samples, a round trip apart: the
    # status may say "stopped on the object" one read before the force shows the full threshold.
    held = wait_for(
        lambda: (
            (s := g.read_state()).status == GripperStatus.STOPPED_ON_OBJECT and s.force == 300 and s
        )
    )
    # Contact at 400; the fingers squeeze until the spring force reaches the threshold 300: the
    # same state the Modbus driver reads from the same model (test_eg2_emulated).
    assert held.opening == 385  # type: ignore[attr-defined]
    rs = g.last_run_state
    assert rs is not None and rs.force_setpoint == 300 and rs.force_threshold == 300
    g.command(700, 300, 1000)  # seek away from the object
    assert model4b.commands[-1].opening == 700
    wait_for(lambda: g.read_state().opening == 700)
    g.command(1000, 500, 0)
    wait_for(lambda: g.read_state().status == GripperStatus.OPEN)
    g.stop()
    assert model4b.stops == 1
    assert g.read_limits() == (1000, 0) and g.read_opening() == 1000
    g.disconnect()
    c = EG2_4B1.commands
    assert {c.run_state, c.read_force, c.close_hold, c.seek, c.open, c.stop} <= set(
        slave4b.accesses
    )
    assert slave4b.stats.crc_errors == 0 and slave4b.stats.refusals == 0
    assert [cmd for _, cmd in slave4b.motion_commands()] == model4b.commands


def test_emulated_link_faults(slave4b: EG2FrameSlave, injector4b: FaultInjector) -> None:
    g = EG2FrameGripper(slave4b.path, config=OK_CONFIG)  # 1 + 2 retries
    g.connect()
    injector4b.corrupt_next(1)
    assert g.read_state().opening == 1000
    assert (g.counters["framing_errors"], g.counters["retries"]) == (1, 1)
    injector4b.corrupt_next(3)
    with pytest.raises(FramingError, match="3 attempt"):
        g.read_state()
    for inject in (
        lambda: injector4b.truncate_next(3),
        lambda: injector4b.drop_byte_next(3),
        lambda: injector4b.garbage_next(5, 3),
    ):
        inject()
        with pytest.raises(FramingError):
            g.read_state()
        assert g.read_state().opening == 1000  # recovers, never a wrong value
    injector4b.configure(silent=True)
    with pytest.raises(DeviceTimeout, match="3 attempt"):
        g.stop()
    injector4b.configure(silent=False)
    injector4b.delay_next(0.4)  # later than the attempt: the retry gets the fresh reply
    assert g.read_state().opening == 1000
    g.disconnect()


def test_emulated_device_fault(
    slave4b: EG2FrameSlave, injector4b: FaultInjector, model4b: KinematicGripper
) -> None:
    g = EG2FrameGripper(slave4b.path, config=OK_CONFIG)
    g.connect()
    injector4b.raise_device_fault(0x02)
    s = g.read_state()
    assert s.faulted and s.error_code == 0x02 and g.fault_info(2).name == "over_temperature"
    n = len(model4b.commands)
    with pytest.raises(CommandRefused):
        g.command(0, 500, 500)  # a faulted device refuses motion
    assert len(model4b.commands) == n
    with pytest.raises(DeviceFault, match="power-cycle"):
        g.clear_error()
    slave4b.power_cycle()
    assert not g.read_state().faulted
    g.command(0, 500, 500)
    assert len(model4b.commands) == n + 1
    g.disconnect()


def test_open_gripper_and_probe_both_protocols(
    slave4b: EG2FrameSlave, model4b: KinematicGripper
) -> None:
    with EG2ModbusSlave(model4b) as modbus:
        g = open_gripper(modbus.path, "eg2-4c2", config=OK_CONFIG)
        assert isinstance(g, EG2Gripper) and g.read_state().opening == 1000
        g.disconnect()
        assert isinstance(open_gripper(modbus.path, "eg2-4c2", connect=False), EG2Gripper)
        with pytest.raises(KeyError, match="known"):
            open_gripper(modbus.path, "eg2-9z")
        modbus.accesses.clear()
        stops = model4b.stops  # the disconnect above stopped the Modbus device
        report = probe([modbus.path, slave4b.path], tactile=False)
        found = {p.port: p for p in report.grippers}
        assert found[modbus.path].found and found[modbus.path].profile == "eg2-4c2"
        assert found[slave4b.path].found and found[slave4b.path].profile == "eg2-4b1"
        assert found[slave4b.path].protocol == "eg2-framed"
        # The probes only read: no motion, stop or write reached either device.
        assert all(fc == 3 for fc, _ in modbus.accesses)
        c = EG2_4B1.commands
        assert set(slave4b.accesses) <= {c.run_state, c.read_force}
        assert not slave4b.command_log and model4b.stops == stops

"""Ride-through on the hardware path, without the simulator: OS-level port failures as typed
errors, the gripper I/O thread's miss / staleness budget, write retries and newest-wins
commands. Counters and a hand-driven clock decide, never elapsed wall time (the polls below only
bound a hang)."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hw_fixtures import OK_CONFIG

from agpt.hardware.arm_link import ArmLink
from agpt.hardware.base import ArmPose, Gripper, GripperCommand, GripperState, Pose
from agpt.hardware.eg2 import EG2Config, EG2Gripper
from agpt.hardware.emulated.arm_server import ArmLinkServer
from agpt.hardware.emulated.faults import FaultInjector
from agpt.hardware.emulated.modbus_slave import EG2ModbusSlave
from agpt.hardware.emulated.model import KinematicGripper, SyntheticTactile
from agpt.hardware.emulated.tactile_board import TactileBoardEmulator
from agpt.hardware.errors import DeviceDisconnected, DeviceTimeout, FramingError
from agpt.hardware.link import GripperLink, LinkConfig, StaleState, load_link_config
from agpt.hardware.tactile import SerialTactileSensor


def poll(predicate: Callable[[], bool], limit: int = 500) -> bool:
    """Poll every 10 ms, at most ``limit`` times (a hang check, not a timing assertion)."""
    for _ in range(limit):
        if predicate():
            return True
        time.sleep(0.01)
    return predicate()


# -------------------------------------------------------------------------------------------------
# A vanished port is a DeviceDisconnected naming it, in both drivers
# -------------------------------------------------------------------------------------------------


def test_vanished_gripper_port_is_device_disconnected(slave: EG2ModbusSlave) -> None:
    path = slave.path
    g = EG2Gripper(path, config=OK_CONFIG)
    g.connect()
    g.read_state()
    before = g.counters["transactions"]
    slave.vanish()
    for _ in range(2):  # the first read fails on the read, the next on the line settings
        with pytest.raises(DeviceDisconnected) as err:
            g.read_state()
        assert err.value.port == path and err.value.device == "gripper"
        assert path in str(err.value)
    assert g.counters["transactions"] == before + 2  # never retried
    g.disconnect()  # its stop fails quietly: the port is gone
    slave.reappear()  # and it comes back, as a new port
    g2 = EG2Gripper(slave.path, config=OK_CONFIG)
    g2.connect()
    assert g2.read_state().error_code == 0
    g2.disconnect()


def test_vanished_tactile_port_is_device_disconnected(model: KinematicGripper) -> None:
    with TactileBoardEmulator(SyntheticTactile(model, seed=3)) as board:
        path = board.path
        sensor = SerialTactileSensor(path)
        sensor.connect()
        try:
            assert poll(lambda: sensor.latest() is not None)
            board.vanish()
            assert poll(lambda: sensor.error is not None)
            with pytest.raises(DeviceDisconnected) as err:
                sensor.latest()
            assert err.value.port == path and err.value.device == "tactile"
            assert sensor.link_stats().read_errors == sensor.disconnect_after_errors
        finally:
            sensor.disconnect()


# -------------------------------------------------------------------------------------------------
# GripperLink against a scripted driver and a hand-driven clock
# -------------------------------------------------------------------------------------------------


class Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


class ScriptedGripper(Gripper):
    """A driver whose reads and writes fail when told to; records what was written."""

    max_force_n = 20.0
    stroke_mm = 70.0

    def __init__(self, clock: Clock) -> None:
        self.clock = clock
        self.read_fail = False
        self.write_failures_left = 0
        self.gone = False
        self.written: list[GripperCommand] = []
        self.reads = 0
        self.stops = 0
        self.gate = threading.Event()
        self.gate.set()
        self.read_gate = threading.Event()
        self.read_gate.set()

    def connect(self) -> None:
        pass

    def disconnect(self) -> None:
        pass

    def read_state(self) -> GripperState:
        if self.gone:
            raise DeviceDisconnected("gripper port /dev/fake failed", "/dev/fake", "gripper")
        self.reads += 1
        self.read_gate.wait(5.0)
        if self.read_fail:
            raise DeviceTimeout("no reply")
        return GripperState(t_s=self.clock(), opening=500, force=0, force_n=0.0)

    def command(self, opening: int, speed: int, force: int) -> GripperCommand:
        self.gate.wait(5.0)
        if self.gone:
            raise DeviceDisconnected("gripper port /dev/fake failed", "/dev/fake", "gripper")
        if self.write_failures_left > 0:
            self.write_failures_left -= 1
            raise FramingError("bad reply")
        cmd = GripperCommand(opening, speed, force)
        self.written.append(cmd)
        return cmd

    def stop(self) -> None:
        self.stops += 1

    def clear_error(self) -> None:
        pass


@pytest.fixture
def scripted() -> Any:
    clock = Clock()
    drv = ScriptedGripper(clock)
    link = GripperLink(drv, LinkConfig(miss_budget_ticks=4, stale_ms=250.0), clock=clock)
    link.connect()
    yield clock, drv, link
    link.disconnect()


def test_failed_read_keeps_the_last_state_and_counts_misses(scripted: Any) -> None:
    _, drv, link = scripted
    link.read_state()
    drv.read_fail = True
    assert poll(lambda: link.stats.misses >= 2)
    last = link.read_state()  # the newest good state, kept from now on
    # Within the budget: the last good state, no exception, the miss ticks counted; one tick
    # more than the budget (4) is FAULT material.
    with pytest.raises(StaleState, match="5 ticks in a row"):
        for _ in range(10):
            assert link.read_state() is last
    assert link.stats.max_miss_run_ticks == 5
    drv.read_fail = False
    reads = link.stats.reads
    assert poll(lambda: link.stats.reads > reads)
    assert link.read_state() is not last  # a good read ends the run
    assert link._miss_run == 0


def test_a_state_older_than_the_staleness_limit_faults(scripted: Any) -> None:
    clock, drv, link = scripted
    drv.read_gate.clear()  # a read that does not come back (no miss yet: it has not failed)
    reads = drv.reads
    assert poll(lambda: drv.reads > reads)
    link.read_state()
    clock.t += 0.240
    link.read_state()  # 240 ms: within the limit
    clock.t += 0.020
    with pytest.raises(StaleState, match="260 ms old"):
        link.read_state()
    assert link.stats.misses == 0
    drv.read_gate.set()


def test_failed_write_is_retried_next_cycle(scripted: Any) -> None:
    _, drv, link = scripted
    drv.write_failures_left = 2
    link.command(300, 500, 400)
    assert link.flush(2.0)
    assert drv.written == [GripperCommand(300, 500, 400)]
    assert link.stats.write_failures == 2 and link.stats.write_retries == 1
    assert [(c, ok) for _, c, ok in link.command_log] == [(GripperCommand(300, 500, 400), True)]


def test_newest_command_wins_and_nothing_is_lost_silently(scripted: Any) -> None:
    _, drv, link = scripted
    drv.gate.clear()  # the bus is busy with the first write
    link.command(100, 500, 400)
    assert poll(lambda: link._in_flight)
    for opening in (110, 120, 130):
        link.command(opening, 500, 400)
    drv.gate.set()
    assert link.flush(2.0)
    assert [c.opening for c in drv.written] == [100, 130]  # in flight, then the newest
    log = [(c.opening, ok) for _, c, ok in link.command_log]
    assert sorted(log) == [(100, True), (110, False), (120, False), (130, True)]
    assert link.stats.superseded == 2 and link.stats.writes == 2


def test_a_vanished_port_ends_the_thread_with_the_typed_error(scripted: Any) -> None:
    _, drv, link = scripted
    drv.gone = True
    assert poll(lambda: link.error is not None)
    with pytest.raises(DeviceDisconnected, match="/dev/fake"):
        link.read_state()
    with pytest.raises(DeviceDisconnected):
        link.command(1000, 500, 400)
    assert not link.flush(0.1)


def test_link_over_modbus_rides_through_a_silent_reply(
    slave: EG2ModbusSlave, injector: FaultInjector
) -> None:
    """Three replies swallowed = every attempt of one driver call: one miss, then reads go on."""
    cfg = LinkConfig()
    driver = EG2Gripper(
        slave.path,
        config=EG2Config(
            attempt_timeout_s=cfg.attempt_timeout_ms / 1000.0,
            retries=cfg.retries,
            call_budget_s=cfg.call_budget_ms / 1000.0,
            connect_budget_s=2.0,
        ),
    )
    link = GripperLink(driver, cfg)
    link.connect()
    try:
        assert poll(lambda: link.stats.reads >= 3)
        injector.silence_next(3)
        assert poll(lambda: link.stats.misses == 1 and injector.counts["silence"] == 3)
        reads = link.stats.reads
        assert poll(lambda: link.stats.reads > reads + 3)
        link.read_state()
        assert link.stats.misses == 1 and link.error is None
        assert driver.counters["timeouts"] >= 3
    finally:
        link.disconnect()


def test_hardware_table_of_the_config_file(tmp_path: Path) -> None:
    f = tmp_path / "c.toml"
    f.write_text(
        "[controller]\nwatchdog_ms = 80.0\n[hardware]\nmiss_budget_ticks = 8\nstale_ms = 90\n"
    )
    cfg = load_link_config(f, retries=None, attempt_timeout_ms=25.0)
    assert (cfg.miss_budget_ticks, cfg.stale_ms, cfg.attempt_timeout_ms) == (8, 90.0, 25.0)
    assert load_link_config(None) == LinkConfig()
    f.write_text("[hardware]\nmiss_budget = 8\n")
    with pytest.raises(ValueError, match=r"unknown field 'hardware\.miss_budget'"):
        load_link_config(f)
    f.write_text("[hardware]\nstale_ms = 'x'\n")
    with pytest.raises(ValueError, match="wrong type"):
        load_link_config(f)


# -------------------------------------------------------------------------------------------------
# The arm link
# -------------------------------------------------------------------------------------------------


class StillArm(ArmPose):
    """An arm that jumps to each target (enough to check the protocol)."""

    def __init__(self) -> None:
        self.pose = Pose(t_s=0.0, position_m=np.array([0.1, 0.0, 0.2]))
        self.moves: list[tuple[Pose, float]] = []

    def read_pose(self) -> Pose:
        return self.pose

    def move_to(self, target: Pose, speed_m_s: float) -> None:
        self.moves.append((target, speed_m_s))
        self.pose = Pose(t_s=0.0, position_m=target.position_m.copy())

    def is_moving(self) -> bool:
        return False


def test_arm_link_moves_the_arm_and_a_vanished_link_faults() -> None:
    arm = StillArm()
    server = ArmLinkServer(arm, lambda: Pose(t_s=0.0, position_m=np.array([0.1, 0.0, 0.2])))
    server.start()
    link = ArmLink(server.path)
    try:
        link.connect()
        lift = link.grasp_pose((0.0, 0.0, 50.0))
        assert lift.position_m[2] == pytest.approx(0.25)
        link.move_to(lift, 0.1)
        assert poll(lambda: not link.is_moving())  # acknowledged and arrived
        assert [(m.position_m[2], v) for m, v in arm.moves] == [(pytest.approx(0.25), 0.1)]
        assert link.read_pose().position_m[2] == pytest.approx(0.25)
        server.close()  # the arm controller goes away
        assert poll(lambda: link.error is not None)
        with pytest.raises(DeviceDisconnected) as err:
            link.read_pose()
        assert err.value.device == "arm"
        link.move_to(lift, 0.1)  # queued, never raised out of the control tick
    finally:
        link.disconnect()
        server.close()

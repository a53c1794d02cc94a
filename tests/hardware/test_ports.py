"""Port tools: the probe finds the emulated gripper and board on their ptys."""

from __future__ import annotations

import pytest

from agpt.cli.ports import main
from agpt.hardware.emulated.modbus_slave import EG2ModbusSlave
from agpt.hardware.emulated.tactile_board import TactileBoardEmulator
from agpt.hardware.ports import list_ports, probe, probe_gripper, probe_tactile


def test_probe_finds_both(slave: EG2ModbusSlave, board: TactileBoardEmulator) -> None:
    report = probe([slave.path, board.path], listen_s=0.3)
    boards = {b.port: b for b in report.boards}
    grippers = {g.port: g for g in report.grippers}
    assert boards[board.path].found and boards[board.path].frames >= 3
    assert not boards[slave.path].found
    assert grippers[slave.path].found and grippers[slave.path].slave_id == 1
    assert board.path not in grippers  # a board is not asked Modbus questions
    # The probe only read: no set-point, stop or clear register was written.
    assert all(fc == 3 for fc, _ in slave.accesses)


def test_probe_misses(slave: EG2ModbusSlave) -> None:
    assert not probe_gripper(slave.path, slave_ids=(7,), timeout_s=0.05).found
    assert not probe_tactile(slave.path, baudrates=(921600,), listen_s=0.1).found
    assert not probe_gripper("/dev/nonexistent-port", timeout_s=0.05).found
    assert isinstance(list_ports(), list)


def test_main_prints_what_answered(
    slave: EG2ModbusSlave, board: TactileBoardEmulator, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main([slave.path, board.path, "--listen-s", "0.3", "--tactile-baud", "921600"]) == 0
    out = capsys.readouterr().out
    assert f"gripper on {slave.path}" in out and f"tactile board on {board.path}" in out
    assert main(["--no-tactile", "--slave-ids", "9", slave.path]) == 1

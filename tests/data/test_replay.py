"""Replay: a recorded log served back through the device interfaces, tick by tick, exactly."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from agpt.data.reader import read_log
from agpt.data.recorder import RunRecorder, tick_row
from agpt.data.replay import ReplayBackend, ReplayError
from agpt.demo.trial import TrialResult
from agpt.hardware.backend import Backend
from agpt.hardware.base import ArmPose, Gripper, TactileSensor


def test_replay_reproduces_every_observation(trial_log: Path, tmp_path: Path) -> None:
    backend = ReplayBackend.open(trial_log)
    assert isinstance(backend, Backend) and backend.lockstep
    assert isinstance(backend.gripper, Gripper)
    assert isinstance(backend.tactile, TactileSensor)
    assert isinstance(backend.arm, ArmPose)
    backend.connect()
    # Re-record what the replay serves, through the same recorder, with the recorded commands.
    out = tmp_path / "again"
    with RunRecorder(out) as rec:
        while not backend.done:
            frame = backend.tactile.latest()
            state = backend.gripper.read_state()
            pose = backend.arm.read_pose()
            cmd, sent = backend.recorded_command()
            row = tick_row(
                frame=frame, state=state, pose=pose, command=cmd, sent=sent, phase=backend.phase
            )
            row["timestamp"] = backend.now_s()
            rec.append(row)
            backend.advance(0.00625)
    original = read_log(trial_log).table
    replayed = read_log(out).table
    assert replayed.num_rows == original.num_rows > 100
    for name in replayed.column_names:
        if name.startswith(("observation.", "action.")) or name in (
            "frame_index",
            "timestamp",
            "phase",
        ):
            assert replayed.column(name).equals(original.column(name)), name


def test_replay_records_commands_and_drains_frames_once(trial_log: Path) -> None:
    backend = ReplayBackend.open(trial_log, episode=0)
    with pytest.raises(ReplayError, match="connect"):
        backend.arm.read_pose()  # no row before connect()
    with pytest.raises(ReplayError, match="not connected"):
        backend.gripper.read_state()
    backend.connect()
    assert backend.index == 0
    seqs: list[int] = []
    n = 0
    while not backend.done:
        seqs += [f.seq for f in backend.tactile.drain()]
        backend.gripper.command(500, 100, 200)
        n += 1
        backend.advance(0.00625)
    assert n == len(backend) and backend.index == n - 1
    backend.advance(0.00625)  # past the end: stays on the last row
    assert backend.done and backend.index == n - 1
    assert len(seqs) == len(set(seqs))  # each recorded frame once
    recs = backend.compare_commands()
    assert len(recs) == n
    assert recs[-1].given.opening == 500
    assert any(r.recorded_sent for r in recs)
    with pytest.raises(NotImplementedError):
        backend.arm.move_to(backend.arm.read_pose(), 0.1)
    with pytest.raises(ReplayError, match="no episode 5"):
        ReplayBackend.open(trial_log, episode=5)


def test_replay_is_deterministic(short_trial: TrialResult) -> None:
    a, b = ReplayBackend(short_trial.table), ReplayBackend(short_trial.table)
    a.connect()
    b.connect()
    while not (a.done or b.done):
        fa, fb = a.tactile.latest(), b.tactile.latest()
        assert (fa is None) == (fb is None)
        if fa is not None and fb is not None:
            assert np.array_equal(fa.counts, fb.counts) and fa.seq == fb.seq
        assert a.gripper.read_state() == b.gripper.read_state()
        a.advance(0.00625)
        b.advance(0.00625)


def test_committed_trial_log_replays() -> None:
    """The committed sample run (tests/data/sample/trial_log) replays for offline regressions."""
    path = Path(__file__).parent / "sample" / "trial_log"
    log = read_log(path)
    backend = ReplayBackend.open(path)
    backend.connect()
    openings = []
    while not backend.done:
        openings.append(backend.gripper.read_state().opening)
        backend.advance(0.00625)
    assert openings == log.table.column("observation.opening").to_pylist()
    assert log.meta["object"] == "spice_jar"

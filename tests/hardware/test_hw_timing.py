"""The hardware path's timing against the simulator path's: the loop phase-locked to the tactile
frames (TactileSync), the gripper reads phased to end just before the tick (GripperLink), the
emulated board sending every physics frame once, as it is sampled, and the rig computing the
physics up to the moment a device touches it.

TactileSync and GripperLink's read schedule are checked as functions of given times (no wall
clock); the emulated parts over ptys with bounds that only catch a broken design, not jitter."""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np
import pytest

from agpt.control.backend import TactileSync
from agpt.hardware.base import TactileFrame
from agpt.hardware.emulated.tactile_board import TactileBoardEmulator
from agpt.hardware.link import GUARD_STEP_S, READ_GUARD_S, GripperLink, LinkConfig
from agpt.hardware.tactile import SerialTactileSensor

P = 1.0 / 160.0


def poll(predicate: Callable[[], bool], limit: int = 500) -> bool:
    for _ in range(limit):
        if predicate():
            return True
        time.sleep(0.01)
    return predicate()


def frame(k: int, t_arrival: float, board_t0_us: int = 0) -> TactileFrame:
    t_us = (board_t0_us + round(k * P * 1e6)) & 0xFFFFFFFF
    return TactileFrame(seq=k & 0xFFFF, t_us=t_us, counts=np.zeros(32, np.int64), t_s=t_arrival)


def run_sync(
    sync: TactileSync,
    *,
    n: int,
    delay: Callable[[int], float],
    board_period: float = P,
    board_t0_us: int = 0,
    start: float = 0.0031,
) -> list[float]:
    """A loop on the host clock against a board sampling frame k at k * board_period (host
    time), delivered ``delay(k)`` later; the phase of each deadline after the newest frame's
    sampling, in periods."""
    deadline = start
    phases = []
    for _ in range(n):
        # The newest frame that has arrived by the deadline.
        k = int(deadline / board_period)
        while k >= 0 and k * board_period + delay(k) > deadline:
            k -= 1
        f = frame(k, k * board_period + delay(k), board_t0_us) if k >= 0 else None
        if f is not None and board_period != P:
            f = TactileFrame(f.seq, round(k * board_period * 1e6), f.counts, f.t_s)
        deadline += P
        deadline += sync.correction(f, deadline, P)
        phases.append((deadline % board_period) / board_period)
    return phases


def test_tactile_sync_locks_the_ticks_to_the_frames() -> None:
    rng = np.random.default_rng(0)
    jitter = rng.uniform(0.0, 0.002, 4000)  # delivery 0.3-2.3 ms after sampling

    sync = TactileSync(0.7)
    phases = run_sync(sync, n=400, delay=lambda k: 0.0003 + jitter[k % 4000])
    # From an arbitrary start the deadlines settle 0.7 periods after the earliest arrival
    # (0.3 ms after sampling), then stay there.
    settled = np.array(phases[200:])
    assert np.all(np.abs(settled - (0.7 + 0.0003 / P)) < 0.0004 / P), settled[:5]
    assert sync.locked and sync.frame_period_s == pytest.approx(P, rel=1e-6)


def test_tactile_sync_survives_the_board_clock_wrapping() -> None:
    sync = TactileSync(0.5)
    start_us = 0xFFFFFFFF - 500_000  # the board's u32 microsecond clock wraps 0.5 s in
    phases = run_sync(sync, n=400, delay=lambda k: 0.0005, board_t0_us=start_us)
    assert np.all(np.abs(np.array(phases[150:]) - (0.5 + 0.0005 / P)) < 0.001 / P)


def test_tactile_sync_leaves_a_board_at_another_rate_alone() -> None:
    sync = TactileSync(0.7)
    run_sync(sync, n=200, delay=lambda k: 0.0005, board_period=1.0 / 200.0)
    assert not sync.locked
    assert sync.correction(None, 1.0, P) == 0.0
    with pytest.raises(ValueError):
        TactileSync(1.0)


def test_gripper_reads_are_phased_to_end_before_the_tick() -> None:
    link = GripperLink.__new__(GripperLink)  # only the schedule: no driver, no thread
    link.tick_s, link._rtt_s, link._guard_s = P, 0.003, READ_GUARD_S
    link._tick_t = link._read_for = None
    # No loop yet: one read per period.
    assert link._next_read(10.0, 10.001) == pytest.approx(10.0 + P)
    # The loop ticked at 20.0: the next read starts a round trip plus the guard before 20.0 + P.
    link._tick_t = 20.0
    lead = 0.003 + READ_GUARD_S
    assert link._next_read(0.0, 20.0005) == pytest.approx(20.0 + P - lead)
    # A read that ended just before the tick: the next one is for the tick after.
    assert link._next_read(0.0, 20.0 + P - 0.0005) == pytest.approx(20.0 + 2 * P - lead)
    # A read that ended after its tick (the thread woke late) widens the guard; reads on time
    # narrow it again, never below READ_GUARD_S; a read the bus delayed (a write) counts not.
    link._next_read(0.0, 20.0005)
    link._adapt_guard(20.0 + P + 0.0001, delayed_by_write=False)
    assert link._guard_s == pytest.approx(READ_GUARD_S + GUARD_STEP_S)
    assert link._next_read(0.0, 20.0005) == pytest.approx(20.0 + P - lead - GUARD_STEP_S)
    link._adapt_guard(20.0 + P + 0.0001, delayed_by_write=True)
    assert link._guard_s == pytest.approx(READ_GUARD_S + GUARD_STEP_S)
    for _ in range(200):
        link._adapt_guard(20.0 + P - 0.0001, delayed_by_write=False)
    assert link._guard_s == pytest.approx(READ_GUARD_S)
    # The loop stopped ticking: back to one read per period.
    assert link._next_read(30.0, 20.1) == pytest.approx(30.0 + P)
    assert LinkConfig().tactile_phase == 0.7
    with pytest.raises(ValueError):
        LinkConfig(tactile_phase=1.0)


def test_a_board_clocked_by_its_sampler_sends_every_frame_once() -> None:
    with TactileBoardEmulator(None) as board, SerialTactileSensor(board.path) as sensor:
        for k in range(40):
            board.push(np.full(32, 100 + k, np.int64), 1_000_000 + 6250 * k)
        assert poll(lambda: sensor.link_stats().parser.frames >= 40)
        frames = sensor.drain()
    assert [f.t_us for f in frames] == [1_000_000 + 6250 * k for k in range(40)]
    assert [int(f.counts[0]) for f in frames] == [100 + k for k in range(40)]
    assert board.stats.frames_pushed == board.stats.frames_sent == 40
    with pytest.raises(RuntimeError):
        TactileBoardEmulator(object()).push(np.zeros(32, np.int64))  # type: ignore[arg-type]


@pytest.mark.sim
def test_the_rig_streams_the_physics_frames_and_serves_the_present() -> None:
    """Each physics frame reaches the host once, stamped with its sample time; a device read sees
    the physics of the moment it comes, not of the last frame boundary."""
    pytest.importorskip("mujoco")
    from agpt.rigs.sim_rig import SimRig

    with SimRig() as rig:
        with SerialTactileSensor(rig.tactile_port) as sensor:
            assert poll(lambda: sensor.link_stats().parser.frames >= 80)
            frames = sensor.drain()
        t_us = np.array([f.t_us for f in frames], dtype=np.int64)
        steps = np.diff(t_us)
        # One frame per 6.25 ms of physics, none twice (a stall of the host may skip some).
        assert np.all(steps > 0) and np.all(steps % 6250 == 0), steps
        assert np.median(steps) == 6250
        lags = []
        for _ in range(20):
            time.sleep(0.0031)
            state = rig.gripper.read_state()  # what the Modbus slave does for a read
            lags.append(time.monotonic() - rig._t0 - rig._skipped_s - state.t_s)
    # The state is of the present, within a physics step (1.6 ms), not up to a frame (6.25 ms)
    # behind; the bound allows for the scheduler on a shared box.
    assert np.median(lags) < 0.0025, lags

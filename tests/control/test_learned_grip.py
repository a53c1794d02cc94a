"""The learned grip: its inputs (the grip layout, runtime and offline alike), the safety shell
against a policy that asks for too much or too little, the controller refusing a policy of
another kind, and the teacher's label."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from agpt.control.config import ControllerConfig
from agpt.control.shell import CONFIRM_TICKS, PROBE_FLOOR_FRACTION, GripShell
from agpt.eval.controllers import TRUTH_BOUND
from agpt.eval.dagger import teacher_force_n, windows_of
from agpt.features import SKIN_REL_NOISE, SKIN_VAR0, FeaturePipeline, features_from_log
from agpt.hardware.tactile import Calibration
from agpt.layout import GRIP_INPUTS, LAYOUT, LAYOUT_SKIN, Layout, engine_layout
from agpt.sim.catalog import GRAVITY_M_S2

GRIP = Layout.of(LAYOUT.pad, skin_change=True, grip=True)


def test_the_grip_layout_and_the_engine_layout_by_width() -> None:
    assert GRIP.adaptation_features == GRIP_INPUTS and GRIP.grip
    assert not LAYOUT_SKIN.grip
    assert engine_layout(42, 66) == LAYOUT_SKIN
    assert engine_layout(42, 4) == GRIP
    assert engine_layout(40, 4) == Layout.of(LAYOUT.pad, grip=True)
    with pytest.raises(ValueError, match="68 inputs"):
        engine_layout(42, 68)


def test_the_grip_inputs_agree_online_and_offline() -> None:
    rng = np.random.default_rng(0)
    cal = Calibration(np.full(32, 50.0), np.full(32, 0.5), np.full(32, 3.0))
    pipe = FeaturePipeline(cal, layout=GRIP)
    n = 11
    counts = rng.integers(0, 4000, size=(n, 32))
    opening = rng.uniform(300, 700, size=n).round()
    pose = rng.normal(size=(n, 7))
    shift = rng.normal(0.0, 0.5, size=n)
    anchor_shift = np.where(np.arange(n) < 4, 0.0, 0.3)  # the probe ends at tick 4
    anchor = np.where(np.arange(n) < 4, 0.0, 0.7)
    stab, pol, _ = features_from_log(
        counts,
        opening,
        pose,
        cal,
        layout=GRIP,
        load_shift_mm=shift,
        anchor_shift_mm=anchor_shift,
        anchor_n=anchor,
    )
    assert pol.shape == (n, 4)
    for k in range(n):
        pipe.update(counts[k], float(opening[k]), pose[k])
        pipe.set_grip_inputs(float(shift[k]), float(anchor_shift[k]), float(anchor[k]))
        np.testing.assert_array_equal(pipe.policy_x, pol[k])
        np.testing.assert_allclose(pipe.stability_x, stab[k], rtol=1e-12, atol=1e-12)
    s = cal.apply(counts[5].astype(float))
    ds = s - cal.apply(counts[4].astype(float))
    change = math.log1p(float(np.mean(ds**2 / (SKIN_VAR0 + (SKIN_REL_NOISE * s) ** 2))))
    assert pol[5, -4] == pytest.approx(change, rel=1e-6) and pol[5, -3] == np.float32(shift[5])
    assert tuple(pol[5, -2:]) == (np.float32(0.3), np.float32(0.7))
    with pytest.raises(ValueError, match="load cue"):
        features_from_log(counts, opening, pose, cal, layout=GRIP, load_shift_mm=shift)


def _shell(**over: float) -> GripShell:
    cfg = ControllerConfig(grip_mode="policy").replace(**{"policy_probe_rate": 0.0, **over})
    shell = GripShell(cfg, max_force_n=20.0, stroke_mm=70.0)
    shell.start(1.0)  # no probe: the anchor is the start's force
    return shell


def test_the_policy_asks_over_the_anchor_and_a_teacher_can_drive() -> None:
    shell = _shell()
    assert shell.anchor_n == 1.0 and not shell.probing
    assert shell.ask_n(1.4) == pytest.approx(1.4)
    shell.teacher_n = 0.8
    assert shell.ask_n(1.4) == 0.8


@pytest.mark.parametrize("end", ["slip", "floor", "lift"])
def test_the_probe_eases_until_the_skin_shows_a_slip_the_floor_or_the_lifts_end(end: str) -> None:
    """The lift's probe: the set-point eases at policy_probe_rate from the initial grasp's
    force and ignores the policy; where it ends, the force read is the anchor."""
    cfg = ControllerConfig(grip_mode="policy").replace(policy_probe_rate=2.0)
    shell = GripShell(cfg, max_force_n=20.0, stroke_mm=70.0)
    shell.start(1.0)
    assert shell.probing and math.isnan(shell.ask_n(5.0))
    for k in range(40):
        got = shell.update(shell.ask_n(5.0), 500.0, shell.force_n, lifting=True)
        assert got == pytest.approx((1.0 - 2.0 * cfg.period_s) ** (k + 1))
    assert shell.probing and shell.anchor_n == shell.force_n  # the probe's course, so far
    read = shell.force_n
    if end == "floor":  # the probe's, below the hold's
        while shell.probing:
            read = shell.force_n
            shell.update(float("nan"), 500.0, read, lifting=True, shift_mm=0.2)
        assert read == pytest.approx(PROBE_FLOOR_FRACTION * cfg.grip_min_n)
    else:
        stat = 0.6 * cfg.slip_stat if end == "slip" else 1.0  # a creep ends it; a still skin not
        lifting = end != "lift"
        shell.update(float("nan"), 500.0, read, skin_stat=stat, shift_mm=0.2, lifting=lifting)
    assert not shell.probing
    assert shell.anchor_n == pytest.approx(read)
    assert shell.anchor_shift_mm == 0.2
    assert shell.ask_n(1.5) == pytest.approx(1.5 * shell.anchor_n)
    # The slip is caught at once, probe_margin over the force that slipped; and the grip is
    # back to at least the hold's floor.
    caught = read * (1.0 + cfg.probe_margin) if end == "slip" else read
    assert shell.force_n == pytest.approx(max(caught, cfg.grip_min_n))


def test_the_crush_fit_starts_again_from_the_eased_grip() -> None:
    """The initial grasp's force-squeeze points are dropped when the probe ends: the wall is
    loaded again from the eased grip along another curve (a fit over both bent early)."""
    cfg = ControllerConfig(grip_mode="policy").replace(policy_probe_rate=2.0)
    shell = GripShell(cfg, max_force_n=20.0, stroke_mm=70.0)
    for k in range(12):  # the initial grasp squeezes a giving wall: 1 unit per 0.05 N
        force = 0.3 + 0.05 * k
        shell.watch(600.0 - k, force, force)
    assert shell.crush._n_points >= 6
    shell.start(0.85)
    while shell.probing:
        shell.update(float("nan"), 611.0, shell.force_n, lifting=True)
    assert shell.crush._n_points == 0 and shell.crush.cap_n == shell.max_force_n


def test_a_rise_passes_at_once_while_the_skin_shows_a_slip() -> None:
    cfg = ControllerConfig(grip_mode="policy")
    shell = _shell()
    got = shell.update(1.5, opening=500.0, force_n=1.0, skin_stat=2.0 * cfg.slip_stat)
    assert got == pytest.approx(min(1.5, 1.0 + cfg.policy_rise_n_s * cfg.period_s))


def test_the_shell_caps_a_policy_that_asks_for_too_much() -> None:
    shell = _shell(grip_max_n=5.0)
    for _ in range(160):  # a second of asking for 100 N
        got = shell.update(100.0, opening=500.0, force_n=shell.force_n)
    assert got == pytest.approx(5.0) and shell.force_units() == 250
    assert shell.clamped > 0


def test_the_shell_rises_at_its_rate_and_falls_slower() -> None:
    cfg = ControllerConfig(grip_mode="policy")
    shell = _shell()
    for _ in range(CONFIRM_TICKS - 1):  # a rise waits for CONFIRM_TICKS asks in a row
        assert shell.update(3.0, opening=500.0, force_n=1.0) == pytest.approx(1.0)
    got = shell.update(3.0, opening=500.0, force_n=1.0)
    assert got == pytest.approx(1.0 + cfg.policy_rise_n_s * cfg.period_s)
    for _ in range(40):
        shell.update(3.0, opening=500.0, force_n=shell.force_n)
    assert shell.force_n == pytest.approx(3.0)
    got = shell.update(0.0, opening=500.0, force_n=3.0)  # a policy that lets go ...
    assert got == pytest.approx(3.0 - cfg.grip_fall_n_s * cfg.period_s)  # ... eases down


def test_the_shell_ignores_a_short_burst_of_asking_for_more() -> None:
    """Outliers shorter than CONFIRM_TICKS do not move the set-point: fast up and slow down
    they would stay for seconds (a ratchet); a rise that lasts is followed from its least ask."""
    shell = _shell()
    for burst in ([2.7], [0.8, 2.7], [2.7, 0.3, 1.7]):
        for ask in burst:
            shell.update(ask, opening=500.0, force_n=1.0)
        for _ in range(CONFIRM_TICKS):
            shell.update(0.9, opening=500.0, force_n=1.0)
        assert shell.force_n <= 1.0
    for _ in range(CONFIRM_TICKS):
        shell.update(1.5, opening=500.0, force_n=1.0)
    assert shell.force_n > 1.0


def test_the_shell_keeps_the_grip_floor_and_a_nan() -> None:
    cfg = ControllerConfig(grip_mode="policy")
    shell = _shell()
    for _ in range(2000):
        shell.update(-5.0, opening=500.0, force_n=shell.force_n)
    assert shell.force_n == pytest.approx(cfg.grip_min_n)
    before = shell.force_n
    assert shell.update(float("nan"), opening=500.0, force_n=before) == pytest.approx(before)


def test_the_shell_caps_at_the_sensed_crush_limit() -> None:
    """A thin wall whose force bends over to a limit load of 1.2 N: the fit caps the shell at
    knee_margin of it, whatever the policy asks."""
    cfg = ControllerConfig(grip_mode="policy")
    shell = _shell()
    opening = 600.0
    for _ in range(3000):
        # The wall's curve: F = 1.2 - 0.004 (30 - x)^2 for squeeze x < 30 units.
        x = max(0.0, 600.0 - opening)
        wall_n = 1.2 - 0.004 * (30.0 - min(x, 30.0)) ** 2 + 0.3
        shell.update(10.0, opening=opening, force_n=min(wall_n, shell.force_n))
        if shell.force_n > wall_n:
            opening -= 0.25  # the fingers press on: the wall gives
    assert shell.crush.knee_found
    assert shell.force_n <= cfg.knee_margin * shell.crush.limit_n + 1e-9
    assert shell.force_n < 1.5


def test_the_controller_refuses_a_policy_that_is_not_a_grip_policy() -> None:
    from agpt.control.backend import SimBackend
    from agpt.control.episode import load_engine
    from agpt.control.loop import Controller
    from agpt.core import ModelError
    from agpt.sim.catalog import load_builtin_objects
    from agpt.sim.world import SimWorld

    world = SimWorld(load_builtin_objects("test")["ink"], seed=0)
    with pytest.raises(ModelError, match="grip_per_anchor"):
        Controller(SimBackend(world), load_engine(), ControllerConfig(grip_mode="policy"))


def test_the_teacher_holds_the_truth_bounds_grip() -> None:
    w = 0.1 * GRAVITY_M_S2
    kw = {"margin": 1.1, "ceiling": 0.96}
    assert teacher_force_n(100.0, (0.0, 0.0, 0.0), 0.0, 0.5, 20.0, **kw) == pytest.approx(1.1 * w)
    pulled = teacher_force_n(100.0, (0.0, 0.0, -w), 0.0, 0.5, 20.0, **kw)
    assert pulled == pytest.approx(2.2 * w)
    ahead = teacher_force_n(100.0, (0.0, 0.0, 0.0), 3.0 * w, 0.5, 20.0, **kw)
    assert ahead == pytest.approx(3.3 * w)
    assert teacher_force_n(100.0, (0.0, 0.0, -50.0), 0.0, 0.5, 1.15, **kw) == pytest.approx(
        0.96 * 1.15
    )
    # A slip the truth bound feels (0.5 mm/s) gets its slip boost; a slower creep does not.
    slipping = teacher_force_n(100.0, (0.0, 0.0, 0.0), 0.0, 0.5, 20.0, slip_mm_s=2.0, **kw)
    assert slipping == pytest.approx(1.1 * w * (1.0 + TRUTH_BOUND.slip_boost))
    creep = teacher_force_n(100.0, (0.0, 0.0, 0.0), 0.0, 0.5, 20.0, slip_mm_s=0.4, **kw)
    assert creep == pytest.approx(1.1 * w)


def test_windows_end_at_labelled_ticks_with_a_full_history() -> None:
    x = np.arange(40, dtype=np.float32)[:, None].repeat(3, axis=1)
    y = np.full(40, np.nan)
    y[10:30] = np.arange(20.0)
    seg = np.zeros(40, np.int8)
    seg[20:] = 1
    keep = np.arange(40.0) / 10.0
    w, t, s, k, a = windows_of(x, y, window_steps=16, every=2, segment=seg, keep=keep)
    assert a.tolist() == [0.0] * 7  # no anchors given
    assert w.shape == (7, 16, 3)  # ticks 16, 18, ..., 28
    assert w[0, -1, 0] == 16.0 and w[0, 0, 0] == 1.0 and t[0] == 6.0
    assert s.tolist() == [0, 0, 1, 1, 1, 1, 1]
    assert k.tolist() == pytest.approx([1.6, 1.8, 2.0, 2.2, 2.4, 2.6, 2.8])


def test_the_scenarios_segments() -> None:
    from agpt.sim.disturbances import DisturbanceSet, Pour, Push

    ds = DisturbanceSet([Pour(1.0, 2.0, 20.0), Push("pull", 5.0, 0.5, 1.0)], 0, 0.05)
    got = [ds.segment_at(t) for t in (0.5, 1.0, 2.9, 3.0, 3.99, 4.0, 5.2, 5.6, 6.6)]
    assert got == [0, 1, 1, 2, 2, 0, 1, 2, 0]


def test_a_run_log_rebuilds_what_the_learned_grip_read(tmp_path: Path) -> None:
    """The log's skin, raw load cue and probe columns give the very inputs the core read."""
    pytest.importorskip("mujoco")
    from agpt.control.episode import LEARNED_GRIP_FILE, SimEpisode, load_engine, make_sim
    from agpt.control.loop import Controller
    from agpt.control.runlog_io import RunLogWriter
    from agpt.data.reader import read_log
    from agpt.learning.sets import GRIP_LOG_COLUMNS

    ep = SimEpisode("milk_bottle", duration_s=3.5)
    world, backend = make_sim(ep)
    engine = load_engine(policy_file=LEARNED_GRIP_FILE)
    cfg = ControllerConfig(grip_mode="policy")
    ctrl = Controller(backend, engine, cfg, object_width_mm=world.object.width_mm, max_ticks=700)
    seen: list[np.ndarray] = []
    ctrl.on_tick.append(lambda c: seen.append(c.features.policy_x.copy()))
    with RunLogWriter(ctrl, tmp_path / "run") as w:
        ctrl.run(ep.duration_s)
    table = read_log(w.path).table
    assert table.num_rows == len(seen) == ctrl.log.n
    cues = [table.column(c).to_numpy() for c in GRIP_LOG_COLUMNS.values()]
    assert np.nanmax(cues[2]) > 0.0  # the probe ended: the anchor is a force
    counts = np.asarray(table.column("observation.tactile").to_pylist(), dtype=np.int64)
    opening = table.column("observation.opening").to_numpy()
    pose = np.asarray(table.column("observation.pose").to_pylist())
    # The calibration is taken on tick calibration_ticks; the deltas restart on the next one.
    k0 = ctrl.calibration_ticks + 1
    _, pol, _ = features_from_log(
        counts[k0:],
        opening[k0:],
        pose[k0:],
        ctrl.features.calibration,
        layout=GRIP,
        load_shift_mm=cues[0][k0:],
        anchor_shift_mm=cues[1][k0:],
        anchor_n=cues[2][k0:],
    )
    np.testing.assert_array_equal(pol, np.asarray(seen[k0:]))

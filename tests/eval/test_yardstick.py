"""The yardstick: the truth bound's one ceiling and its preview, load classes, near-drops, the
periodic cases' per-cycle peak need, and economy against the truth bound paired run by run."""

from __future__ import annotations

import math

import numpy as np
import pytest

from agpt.demo.expert import ScriptedExpert
from agpt.eval.aggregate import economy_vs_bound, knife_edge
from agpt.eval.controllers import TRUTH_BOUND, TRUTH_BOUND_CEILING
from agpt.eval.metrics import NEAR_DROP_MM, cycle_peak_need_n, load_class, suite_metrics
from agpt.eval.spec import RunSpec, Series
from agpt.eval.suite import CASES, limit_load_n, suite_spec
from agpt.sim.catalog import GRAVITY_M_S2, load_builtin_objects
from agpt.sim.disturbances import DisturbanceSet, Push, Shake, Vibration
from agpt.sim.truth import SimTruth


def _truth(mass_g: float, pull_n: float) -> SimTruth:
    return SimTruth(
        t_s=1.0,
        mass_g=mass_g,
        water_g=0.0,
        slip_mm=0.0,
        slip_velocity_mm_s=0.0,
        slip_rotation_deg=0.0,
        pad_contact=(True, True),
        normal_force_n=(1.0, 1.0),
        tangential_force_n=(0.5, 0.5),
        load_force_n=1.0,
        external_force_n=(0.0, 0.0, -pull_n),
        grasped=True,
        contact_lost=False,
        on_table=False,
        dropped=False,
        drop_t_s=None,
        crushed=False,
        object_pos_m=(0.0, 0.0, 0.1),
    )


def test_the_truth_bounds_ceiling_is_one_fraction_of_the_crush_force_applied_once() -> None:
    tea = load_builtin_objects("test")["tea_can"]
    assert tea.crush_force_n is not None
    op = ScriptedExpert(tea, seed=0, config=TRUTH_BOUND)
    assert op.force_limit_n == pytest.approx(TRUTH_BOUND_CEILING * tea.crush_force_n)
    # A need far above the crush force: the wanted force stops at the ceiling, not below it.
    op._seen.append(_truth(tea.mass_g, pull_n=50.0))
    assert op._target_force(op._seen[0]) == pytest.approx(op.force_limit_n)
    # The device set-point's ceiling is the same force, to within one force unit (0.02 N).
    assert abs(op.force_limit * op.max_force_n / 1000.0 - op.force_limit_n) <= 0.02


def test_the_preview_holds_the_coming_peak_of_the_scenario() -> None:
    tea = load_builtin_objects("test")["tea_can"]
    peak_n = 3.0
    op = ScriptedExpert(tea, seed=0, config=TRUTH_BOUND, preview=lambda t0, t1: peak_n)
    op._seen.append(_truth(tea.mass_g, pull_n=0.0))
    want = TRUTH_BOUND.margin[0] * peak_n / (2.0 * tea.friction)
    assert op._target_force(op._seen[0]) == pytest.approx(min(want, op.force_limit_n))
    blind = ScriptedExpert(tea, seed=0, config=TRUTH_BOUND)
    blind._seen.append(_truth(tea.mass_g, pull_n=0.0))
    assert blind._target_force(blind._seen[0]) < 0.5 * want


def test_peak_grip_load_over_a_window_from_the_disturbances() -> None:
    m = 0.1
    w = m * GRAVITY_M_S2
    d = DisturbanceSet(
        [
            Vibration(0.5, 2.0, 8.0, 1.0),
            Push("pull", 3.0, 3.0, 2.0, profile="ramp", rise_s=2.0),
            Shake(6.0, 2.0, 3.0, 5.0, (0.0, 0.0, 1.0)),
        ],
        seed=0,
        object_half_height_m=0.05,
    )
    assert d.peak_grip_load_n(0.0, 0.4, m) == pytest.approx(w)
    assert d.peak_grip_load_n(0.5, 0.7, m) == pytest.approx(w + 1.0, rel=1e-4)
    assert d.peak_grip_load_n(4.9, 5.1, m) == pytest.approx(w + 2.0, rel=1e-3)
    accel = 0.005 * (2.0 * math.pi * 3.0) ** 2
    assert d.peak_grip_load_n(6.0, 6.5, m) == pytest.approx(m * (GRAVITY_M_S2 + accel), rel=1e-4)


def _series(n: int, slip_mm: np.ndarray, dropped: np.ndarray | None = None) -> Series:
    t = np.arange(n) / 160.0
    return Series(
        t_s=t,
        holding=t >= 0.5,
        adapting=np.zeros(n, dtype=bool),
        command=np.full(n, 700.0),
        opening=np.full(n, 702.0),
        force_n=np.full(n, 2.0),
        normal_n=np.full(n, 2.0),
        load_n=np.full(n, 1.0),
        mass_g=np.full(n, 100.0),
        water_g=np.zeros(n),
        contact=t >= 0.4,
        on_table=t < 0.7,
        dropped=np.zeros(n, dtype=bool) if dropped is None else dropped,
        crushed=np.zeros(n, dtype=bool),
        slip_mm=slip_mm,
        t_hold_s=1.0,
    )


def test_a_run_that_slides_6_mm_without_falling_is_a_near_drop() -> None:
    obj = load_builtin_objects("test")["ink"]
    spec = RunSpec("suite", "x", "grip_law", obj, 0, window_s=(0.5, 2.0))
    n = 600
    t = np.arange(n) / 160.0
    slide = np.clip((t - 1.6) * 10.0, 0.0, 6.0)  # 6 mm from the onset on, then at rest
    m = suite_metrics(_series(n, slide), spec)
    assert m["success"] and m["slip_mm"] == pytest.approx(6.0) and m["near_drop"]
    m = suite_metrics(_series(n, 0.6 * slide), spec)
    assert m["success"] and not m["near_drop"]  # 3.6 mm: held
    assert 3.6 < NEAR_DROP_MM < 6.0
    dropped = np.zeros(n, dtype=bool)
    dropped[500:] = True
    m = suite_metrics(_series(n, 2.5 * slide, dropped), spec)
    assert not m["success"] and not m["near_drop"]  # a drop is a drop, not a near-drop


def test_load_classes_and_the_tea_cans_knife_edge() -> None:
    assert load_class(0.5) == "within" and load_class(0.8999) == "within"
    assert load_class(0.9) == "knife_edge" and load_class(0.95) == "knife_edge"
    assert load_class(1.0) == "knife_edge" and load_class(1.01) == "above"
    tea = load_builtin_objects("test")["tea_can"]
    pull = next(c for c in CASES if c.name == "pull_ramp_1w")
    spec = suite_spec(pull, tea, "truth_bound", 0)
    assert spec.load_fraction == pytest.approx(spec.peak_load_n / limit_load_n(tea))
    assert load_class(spec.load_fraction) == "knife_edge" and spec.below_limit


def test_the_per_cycle_peak_need_holds_each_cycles_peak() -> None:
    n = 320
    t = np.arange(n) / 160.0
    s = _series(n, np.zeros(n))
    s.load_n = 1.0 + 0.5 * np.sin(2.0 * np.pi * 2.0 * t)  # 2 Hz: 80 ticks a cycle
    mask = np.ones(n, dtype=bool)
    env = cycle_peak_need_n(s, mask, 0.5, 0.0, 2.0)
    for c in range(4):
        sel = slice(80 * c, 80 * (c + 1))
        assert np.all(env[sel] == pytest.approx(s.load_n[sel].max()))
    assert env.mean() > s.load_n.mean()


def _run(ctrl: str, obj: str, case: str, seed: int, force: float, **over: object) -> dict:
    r = {
        "key": f"suite/{case}/{ctrl}/{obj}/{seed}",
        "protocol": "suite",
        "case": case,
        "controller": ctrl,
        "object": obj,
        "seed": seed,
        "dropped": False,
        "below_limit": True,
        "load_class": "within",
        "mean_force_n": force,
    }
    r.update(over)
    return r


def test_economy_against_the_bound_pairs_runs_by_object_case_and_seed() -> None:
    runs = [
        _run("truth_bound", "a", "pull", 0, 1.0),
        _run("truth_bound", "a", "pull", 1, 2.0),
        _run("truth_bound", "a", "press", 0, 4.0),
        _run("truth_bound", "b", "pull", 0, 1.0),
        _run("grip_law", "a", "pull", 1, 3.0),  # 1.5x its own pair (not 3x seed 0's)
        _run("grip_law", "a", "press", 0, 4.0),  # 1.0x
        _run("grip_law", "a", "pull", 0, 9.0, dropped=True),  # left out, counted
        _run("grip_law", "b", "pull", 0, 2.0),  # 2.0x
        _run("grip_law", "b", "vibration", 0, 2.0),  # no bound run: unpaired
    ]
    e = economy_vs_bound(runs, "grip_law")
    assert e["per_object"] == {"a": 1.25, "b": 2.0}
    assert e["mean"] == pytest.approx(1.625) and e["worst_object"] == "b" and e["worst"] == 2.0
    assert e["runs"] == 3 and e["left_out_dropped"] == 1 and e["unpaired"] == 1
    edge = [
        _run("truth_bound", "tea", "pull", 0, 1.0, load_class="knife_edge", outcome="held"),
        _run("grip_law", "tea", "pull", 0, 1.0, load_class="knife_edge", outcome="dropped"),
    ]
    rows = knife_edge(runs + edge, ["grip_law", "truth_bound"])
    assert len(rows) == 1 and rows[0]["controllers"]["grip_law"]["outcome"] == "dropped"

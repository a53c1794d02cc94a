"""Thin walls soften before they dent (agpt.sim.model.WallCurve), in the curve and in MuJoCo."""

from __future__ import annotations

import pytest

from agpt.sim.catalog import find_object
from agpt.sim.model import PhysicsConfig, WallCurve


def _slope(curve: WallCurve, pad_mm: float, h: float = 1e-3) -> float:
    return (curve.force_at_pad_n(pad_mm + h) - curve.force_at_pad_n(pad_mm)) / h


def test_curve_starts_at_the_catalog_stiffness_and_peaks_at_the_crush_force() -> None:
    obj = find_object("test", "milk_bottle")
    cfg = PhysicsConfig()
    curve = WallCurve(obj, cfg)
    k_series = 1.0 / (1.0 / obj.wall_stiffness_n_per_mm + 1.0 / cfg.skin_stiffness_n_per_mm)
    # Per pad deflection is half the squeeze across: dF/dx_pad = 2 x the series stiffness.
    assert _slope(curve, 0.01) == pytest.approx(2.0 * k_series, rel=0.02)
    peak = max(curve.force_n)
    assert peak == pytest.approx(obj.crush_force_n, rel=1e-4)
    # Softening: at 95 % of the peak the slope is well under half the initial one.
    i95 = next(i for i, f in enumerate(curve.force_n) if f >= 0.95 * peak)
    assert _slope(curve, curve.pad_mm[i95]) < 0.5 * _slope(curve, 0.01)
    # Past the peak the wall gives way: less force at a deeper squeeze.
    assert curve.force_at_pad_n(curve.pad_mm[-1]) < 0.5 * peak


def test_rigid_object_stays_linear() -> None:
    curve = WallCurve(find_object("test", "wine_bottle"), PhysicsConfig())
    assert curve.linear
    assert curve.force_at_pad_n(0.2) == pytest.approx(2.0 * curve.force_at_pad_n(0.1))


@pytest.mark.sim
def test_force_controlled_squeeze_bends_over_then_crushes() -> None:
    """Squeezing a thin wall by force set-point: the opening given up per newton grows near the
    limit load, and a set-point above it crushes the object."""
    pytest.importorskip("mujoco")
    from agpt.sim.world import SimWorld

    obj = find_object("test", "tea_can")
    w = SimWorld(obj, seed=0)
    w.connect()
    g = w.gripper
    contact = obj.width_mm / g.stroke_mm * 1000.0
    g.command(int(contact + 30), 1000, 50)
    w.run_for(0.5)
    openings = []
    for force_n in (0.3, 0.5, 0.9, 1.1):
        g.command(0, 300, round(force_n / g.max_force_n * 1000))
        w.run_for(0.4)
        openings.append(g.read_state().opening)
        assert not w.truth().crushed
    low = (openings[0] - openings[1]) / 0.2  # units per N at low force
    high = (openings[2] - openings[3]) / 0.2  # ... near the limit load (1.15 N)
    assert high > 1.5 * low
    g.command(0, 300, round(1.3 / g.max_force_n * 1000))
    w.run_for(0.5)
    assert w.truth().crushed

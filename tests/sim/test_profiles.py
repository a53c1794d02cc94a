"""A different pad or gripper is a profile: the simulator and the feature pipeline follow it."""

from __future__ import annotations

import numpy as np
import pytest

from agpt.features import FeaturePipeline, features_from_log
from agpt.hardware.tactile import Calibration
from agpt.layout import LAYOUT, Layout
from agpt.profiles import EG2_SIM, PAD_4X4, GripperProfile, PadProfile
from agpt.sim.catalog import load_builtin_objects
from agpt.sim.gripper import GripperConfig
from agpt.sim.world import SimWorld

pytestmark = pytest.mark.sim

PERFUME = load_builtin_objects("test")["perfume"]  # 30 mm wide: fits a 40 mm stroke


def _unloaded_then_closed(world: SimWorld, force: int = 400) -> tuple[np.ndarray, np.ndarray]:
    """Frames with the fingers open (for the calibration), then frames once they hold."""
    world.connect()
    world.step_until(world.t_s + 0.05)  # past the board's wire latency
    open_frames = []
    for _ in range(20):
        world.tick()
        frame = world.tactile.latest()
        assert frame is not None
        open_frames.append(frame.counts.copy())
    world.gripper.command(0, 1000, force)
    world.step_until(world.t_s + 0.8)
    held = []
    for _ in range(10):
        world.tick()
        frame = world.tactile.latest()
        assert frame is not None
        held.append(frame.counts.copy())
    return np.array(open_frames), np.array(held)


def test_the_shipped_layout_is_our_pads() -> None:
    assert Layout.of(PAD_4X4) == LAYOUT
    assert LAYOUT.n_taxels == 32 and LAYOUT.taxels[16] == "S1_00"
    assert (len(LAYOUT.stability_features), len(LAYOUT.initial_grasp_features)) == (40, 33)
    assert len(LAYOUT.adaptation_features) == 66


def test_a_3x3_pad_through_the_simulator_and_the_features() -> None:
    pad = PadProfile("3x3", rows=3, cols=3, pitch_mm=6.0)
    layout = Layout.of(pad)
    assert layout.n_taxels == 18 and layout.taxels[-1] == "S1_08"
    assert len(layout.stability_features) == 18 + 1 + 7
    assert len(layout.initial_grasp_features) == 18 + 1
    assert len(layout.adaptation_features) == 2 * 18 + 2

    world = SimWorld(PERFUME, seed=0, pad=pad)
    names = [world.model.geom(i).name for i in range(world.model.ngeom)]
    assert sum(n.startswith("taxel") for n in names) == 18
    unloaded, held = _unloaded_then_closed(world)
    assert unloaded.shape == (20, 18) and held.shape == (10, 18)
    truth = world.truth()
    assert truth.pad_contact[0] and truth.pad_contact[1]

    cal = Calibration.fit(unloaded.astype(np.float64), min_frames=20)
    features = FeaturePipeline(cal, layout=layout)
    opening = float(world.gripper.read_state().opening)
    pose = world.arm.read_pose().as_vector(np.zeros(7))
    for counts in held:
        features.update(counts, opening, pose)
    assert features.stability_x.shape == (26,) and features.policy_x.shape == (38,)
    assert features.grasp_x.shape == (19,) and features.grasp_x[18] == opening
    s = features.taxels
    assert s[:9].sum() > 1000.0 and s[9:].sum() > 1000.0  # both 3x3 pads press on the object
    stab, pol, grasp = features_from_log(
        held, np.full(len(held), opening), np.tile(pose, (len(held), 1)), cal, layout=layout
    )
    assert np.array_equal(stab[-1], features.stability_x)
    assert np.array_equal(pol[-1], features.policy_x)
    assert np.array_equal(grasp[-1], features.grasp_x)


def test_a_40mm_stroke_gripper_in_the_simulator() -> None:
    short = GripperProfile("eg2-40", stroke_mm=40.0)
    world = SimWorld(PERFUME, seed=0, gripper=GripperConfig(profile=short))
    assert world.gripper.stroke_mm == 40.0 and world.gripper.max_force_n == EG2_SIM.max_force_n
    world.connect()
    world.step_until(0.1)
    assert world.gripper.read_state().opening == 1000  # open: the whole 40 mm
    _, held = _unloaded_then_closed(world)
    short_opening = world.gripper.read_state().opening

    wide = SimWorld(PERFUME, seed=0)  # the shipped 70 mm gripper
    _unloaded_then_closed(wide)
    wide_opening = wide.gripper.read_state().opening
    # The same 30 mm object (less the squeeze) is 30/40 of the short stroke, 30/70 of the wide.
    assert short_opening == pytest.approx(1000 * 30 / 40, abs=40)
    assert wide_opening == pytest.approx(1000 * 30 / 70, abs=25)
    assert world.truth().pad_contact[0] and world.truth().pad_contact[1]

    features = FeaturePipeline()
    features.update(held[-1], float(short_opening), world.arm.read_pose().as_vector(np.zeros(7)))
    assert features.stability_x[32] == short_opening  # theta, in the short gripper's units

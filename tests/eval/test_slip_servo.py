"""The rule-based baseline: it finds the hardness, loads, and tightens on a step pull."""

from __future__ import annotations

import numpy as np
import pytest

from agpt.control.backend import SimBackend
from agpt.control.config import ControllerConfig
from agpt.control.episode import load_engine
from agpt.control.states import STATE_CODES, State
from agpt.eval.slip_servo import SlipServoController, SlipServoParams
from agpt.sim.catalog import GRAVITY_M_S2, load_builtin_objects
from agpt.sim.disturbances import Push
from agpt.sim.world import SimWorld

pytestmark = pytest.mark.sim

PARAMS = SlipServoParams(slip_threshold=0.02, hold_gain_units=10.0)


def _servo(obj_name: str, disturbances: list[Push]) -> SlipServoController:
    obj = load_builtin_objects("train")[obj_name]
    world = SimWorld(obj, seed=0, approach_mm=10.0)
    return SlipServoController(
        SimBackend(world, disturbances),
        load_engine(),
        ControllerConfig(),
        params=PARAMS,
        object_width_mm=obj.width_mm,
        max_ticks=160 * 6,
    )


def test_step_pull_is_detected_and_tightened() -> None:
    # vitamin_bottle (training set): 25 g, mu 0.45. First the hold force the servo picks for
    # it; then a step pull from 0.5 s after the hold that needs 10 % more than that.
    name, onset_s = "vitamin_bottle", 0.5
    quiet = _servo(name, [])
    quiet.run(2.8)
    assert quiet.hold_force_n > 0.0 and quiet.slope_n_per_unit > 0.0
    obj = load_builtin_objects("train")[name]
    # 10 % more than the grip measured in the quiet hold holds (the servo's target can differ
    # from it by the whole-unit rounding of the opening).
    qc = quiet.log.columns()
    grip_n = float(qc["observation.force_n"][qc["fsm.state"] == STATE_CODES[State.HOLD]][-1])
    pull_n = 2.0 * obj.friction * 1.1 * grip_n - obj.mass_g / 1000.0 * GRAVITY_M_S2
    ctrl = _servo(name, [Push("pull", onset_s, 2.0, pull_n, profile="step")])
    ctrl.run(4.0)
    cols = ctrl.log.columns()
    t = cols["timestamp"]
    state = cols["fsm.state"]
    hold = np.flatnonzero(state == STATE_CODES[State.HOLD])
    assert hold.size, "never reached HOLD"
    t_on = t[hold[0]] + onset_s
    assert ctrl.hold_force_n == pytest.approx(quiet.hold_force_n)  # same until the pull
    # Detected: soon after the onset, and no detection while just holding before it.
    t_det = t[np.asarray(ctrl.detect_ticks, dtype=int)]
    assert np.any(t_det >= t_on), f"no detection after the pull at {t_on:.2f} s"
    assert not np.any((t_det > t[hold[0]] + 0.1) & (t_det < t_on))
    first = float(t_det[t_det >= t_on][0]) - t_on
    assert first < 0.3, f"detected {first:.2f} s after the onset"
    assert STATE_CODES[State.ADAPT] in set(state[t >= t_on].tolist())
    # Tightened: +8 % per detection on the target, a smaller opening, a larger grip force.
    assert ctrl.target_force_n >= ctrl.hold_force_n * PARAMS.raise_factor * 0.999
    before = t < t_on
    after = t >= t_on
    assert cols["action.opening"][after].min() < cols["action.opening"][before][-1]
    assert cols["observation.force_n"][after].max() > cols["observation.force_n"][before][-1]


def test_quiet_hold_does_not_ratchet() -> None:
    # No disturbance: the hold force is reached and left alone (no false detections).
    ctrl = _servo("jam_jar", [])
    ctrl.run(3.5)
    assert ctrl.hold_force_n > 0.0
    assert ctrl.detections <= 1
    assert ctrl.target_force_n <= ctrl.hold_force_n * PARAMS.raise_factor + 1e-9

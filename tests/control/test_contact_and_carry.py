"""Contact without crushing, and a hold that is no longer carrying: the three defects fixed with
the per-object squeeze limit in CLOSING, the floor from the contact onset, and the tactile shear
cue for an object that slid down onto the table with the pads still on it."""

from __future__ import annotations

import numpy as np
import pytest

from agpt.control.config import ControllerConfig
from agpt.control.episode import SimEpisode, load_engine, run_sim_episode
from agpt.control.fsm import GraspMachine
from agpt.control.states import STATE_CODES, State, TickInputs

pytest.importorskip("mujoco")

CFG = ControllerConfig()


def test_floor_is_measured_from_the_contact_onset() -> None:
    # Contact began at 610; the debounce ticks squeezed on to 600 before the touch fired.
    m = GraspMachine(CFG)
    m.machine.set_state(State.CLOSING)
    m.inputs = TickInputs(
        tick=100, state_tick=90, contact_run=CFG.contact_ticks, touch_opening=610.0
    )
    m.inputs.grasp_opening = 0.0
    m.measured_opening = 600.0
    assert m.evaluate() == "touch"
    squeeze = CFG.max_squeeze_mm * 1000 / 70.0
    assert m.opening_floor == pytest.approx(610.0 - squeeze)


def _peak_normal_before_lift(ctrl) -> float:  # type: ignore[no-untyped-def]
    c = ctrl.log.columns()
    pre = np.isin(c["fsm.state"], [STATE_CODES[State.CLOSING], STATE_CODES[State.INITIAL_GRASP]])
    n = np.maximum(c["sim.normal_force_n.0"], c["sim.normal_force_n.1"])
    return float(n[pre].max())


@pytest.mark.parametrize("seed", [0, 1])
def test_fast_closing_does_not_crush_the_tea_can(seed: int) -> None:
    # Before: at close_speed 1000 every seed crushed the can (1.15 N) at INITIAL_GRASP entry.
    engine = load_engine()
    ep = SimEpisode("tea_can", seed=seed, duration_s=2.0)
    ctrl, s = run_sim_episode(ep, CFG.replace(adapt=False, close_speed=1000), engine)
    assert s.outcome != "crushed", s.format()
    assert _peak_normal_before_lift(ctrl) < 1.15
    # ... and the final approach at contact_speed keeps the fast part fast.
    closing = [t.t_s for t in s.transitions if t.dest in (State.CLOSING, State.INITIAL_GRASP)]
    assert closing[1] - closing[0] < 0.5


def test_slide_down_onto_the_table_is_seen_by_the_pads() -> None:
    from agpt.sim.disturbances import Push

    engine = load_engine()
    if engine.stability.is_placeholder:
        pytest.skip("needs the shipped models (the grasp must hold until the pull)")
    pull = Push("pull", start_s=1.0, duration_s=3.0, force_n=12.0, profile="ramp", rise_s=2.0)
    ep = SimEpisode("wine_bottle", seed=0, duration_s=6.0, disturbances=[pull])
    ctrl, s = run_sim_episode(ep, CFG.replace(adapt=False, grounded_cue=True), engine)
    triggers = [t.trigger for t in s.transitions]
    # Before: the FSM stayed in HOLD with the bottle standing on the table (pads still on it).
    assert "grounded" in triggers and "lose" not in triggers, s.format()
    assert s.outcome == "dropped"
    assert any("stopped carrying" in w for w in s.warnings)
    c = ctrl.log.columns()
    assert c["sim.on_table"][-1] == 1.0  # truth agrees: it stands on the table

"""One test per transition of the table: from each source state, the guard false -> no change,
the guard true -> the target, with the set-points and deadlines the target's on_enter sets.
``test_every_transition_has_a_test`` fails when a transition is added without one."""

from __future__ import annotations

from collections.abc import Callable

import pytest

from agpt.control.config import ControllerConfig
from agpt.control.fsm import GraspMachine
from agpt.control.states import TRANSITIONS, State, TickInputs

CFG = ControllerConfig()
COVERED: dict[str, Callable[..., None]] = {}


def covers(trigger: str) -> Callable[[Callable[..., None]], Callable[..., None]]:
    def mark(fn: Callable[..., None]) -> Callable[..., None]:
        COVERED[trigger] = fn
        return fn

    return mark


def machine_in(state: State, **inputs: object) -> GraspMachine:
    m = GraspMachine(CFG)
    m.machine.set_state(state)
    m.inputs = TickInputs(tick=100, state_tick=100, **inputs)  # type: ignore[arg-type]
    return m


def sources(trigger: str) -> tuple[State, ...]:
    return next(t.source for t in TRANSITIONS if t.trigger == trigger)


def fire(m: GraspMachine, expect: State, trigger: str) -> None:
    assert m.evaluate() == trigger
    assert m.state is expect
    assert m.history[-1].trigger == trigger and m.history[-1].dest is expect
    assert m.inputs.state_tick == m.inputs.tick


def test_every_transition_has_a_test() -> None:
    missing = {t.trigger for t in TRANSITIONS} - set(COVERED)
    assert not missing, f"transitions without a test: {sorted(missing)}"


def test_table_is_consistent() -> None:
    from agpt.control.guards import GUARDS

    triggers = [t.trigger for t in TRANSITIONS]
    assert len(triggers) == len(set(triggers))
    assert all(t.guard in GUARDS for t in TRANSITIONS)
    reachable = {State.IDLE} | {t.dest for t in TRANSITIONS}
    assert reachable == set(State)


@covers("fault")
@pytest.mark.parametrize("src", sources("fault"))
def test_fault(src: State) -> None:
    m = machine_in(src)
    m.setpoint.adapting = True
    assert m.evaluate() != "fault"
    m = machine_in(src, fault_reason="tactile stream stale")
    m.setpoint.adapting = True
    fire(m, State.FAULT, "fault")
    assert m.setpoint.frozen and not m.setpoint.adapting  # default: keep the opening
    assert m.fault_reason == "tactile stream stale"
    assert m.history[-1].detail == "tactile stream stale"


def test_fault_open_when_configured() -> None:
    m = GraspMachine(CFG.replace(on_fault="open"))
    m.machine.set_state(State.HOLD)
    m.inputs.fault_reason = "gripper reports fault code 4"
    m.setpoint.opening = 300.0
    assert m.evaluate() == "fault"
    assert not m.setpoint.frozen and m.setpoint.opening == 1000.0


@covers("timeout")
@pytest.mark.parametrize("src", sources("timeout"))
def test_timeout(src: State) -> None:
    m = machine_in(src, deadline_tick=150)
    m.inputs.tick = 149
    # Other guards may hold in some states; keep them false.
    m.inputs.arm_moving = m.inputs.gripper_moving = True
    assert m.evaluate() is None
    m.inputs.tick = 150
    fire(m, State.FAULT, "timeout")
    assert "deadline" in m.history[-1].detail


def test_deadline_set_on_enter() -> None:
    m = machine_in(State.IDLE, start_requested=True)
    m.evaluate()
    assert m.state is State.APPROACH
    assert m.inputs.deadline_tick == 100 + CFG.ticks(CFG.approach_timeout_s)


@covers("start")
def test_start() -> None:
    m = machine_in(State.IDLE)
    assert m.evaluate() is None
    m.inputs.start_requested = True
    m.pregrasp_opening = 700.0
    fire(m, State.APPROACH, "start")
    sp = m.setpoint
    assert (sp.opening, sp.speed, sp.force) == (700.0, CFG.grasp_speed, CFG.close_force)
    assert sp.arm_target == "grasp" and sp.arm_version == 1


@covers("arrive")
def test_arrive() -> None:
    m = machine_in(State.APPROACH, arm_moving=True)
    m.inputs.tick = 110
    assert m.evaluate() is None
    m.inputs.arm_moving = False
    fire(m, State.CLOSING, "arrive")
    sp = m.setpoint
    assert (sp.opening, sp.speed, sp.force) == (0.0, CFG.close_speed, CFG.close_force)
    assert m.inputs.deadline_tick == 110 + CFG.ticks(CFG.close_timeout_s)


@covers("touch")
def test_touch() -> None:
    m = machine_in(State.CLOSING, contact_run=CFG.contact_ticks - 1, grasp_opening=520.0)
    assert m.evaluate() is None
    m.inputs.contact_run = CFG.contact_ticks
    m.measured_opening = 600.0
    fire(m, State.INITIAL_GRASP, "touch")
    squeeze = CFG.max_squeeze_mm * 1000 / 70.0
    assert m.opening_floor == pytest.approx(600.0 - squeeze)
    assert m.setpoint.opening == 520.0  # the generator's opening, above the floor
    assert m.setpoint.force == CFG.force_cap


def test_touch_clamps_generator_to_floor_and_contact() -> None:
    m = machine_in(State.CLOSING, contact_run=CFG.contact_ticks, grasp_opening=10.0)
    m.measured_opening = 600.0
    m.evaluate()
    assert m.setpoint.opening == pytest.approx(m.opening_floor)  # never crush
    m = machine_in(State.CLOSING, contact_run=CFG.contact_ticks, grasp_opening=900.0)
    m.measured_opening = 600.0
    m.evaluate()
    assert m.setpoint.opening == 600.0  # never open away from the object


@covers("settle")
def test_settle() -> None:
    m = machine_in(State.INITIAL_GRASP)
    m.inputs.tick = 100 + CFG.ticks(CFG.grasp_settle_s) - 1
    assert m.evaluate() is None
    m.inputs.tick += 1
    m.inputs.gripper_moving = True
    assert m.evaluate() is None
    m.inputs.gripper_moving = False
    fire(m, State.LIFT, "settle")
    assert m.setpoint.arm_target == "lift"


@covers("lifted")
def test_lifted() -> None:
    m = machine_in(State.LIFT, arm_moving=True)
    m.inputs.tick = 105
    assert m.evaluate() is None
    m.inputs.arm_moving = False
    fire(m, State.HOLD, "lifted")
    assert not m.setpoint.adapting and m.inputs.deadline_tick == -1


@covers("lose")
@pytest.mark.parametrize("src", sources("lose"))
def test_lose(src: State) -> None:
    m = machine_in(src, lost_run=CFG.lost_ticks - 1, arm_moving=True)
    assert m.evaluate() is None
    m.inputs.lost_run = CFG.lost_ticks
    fire(m, State.IDLE, "lose")
    assert not m.setpoint.adapting


@covers("grounded")
@pytest.mark.parametrize("src", sources("grounded"))
def test_grounded(src: State) -> None:
    need = CFG.ticks(CFG.unloaded_s)
    off = machine_in(src, unloaded_run=need * 10, stable_run=0)
    assert off.evaluate() is None  # the cue is opt-in (ControllerConfig.grounded_cue)
    m = machine_in(src, unloaded_run=need - 1, stable_run=0)
    m.cfg = CFG.replace(grounded_cue=True)
    m.setpoint.adapting = src is State.ADAPT
    assert m.evaluate() is None
    m.inputs.unloaded_run = need
    fire(m, State.IDLE, "grounded")
    assert not m.setpoint.adapting


@covers("release")
@pytest.mark.parametrize("src", sources("release"))
def test_release(src: State) -> None:
    m = machine_in(src)
    assert m.evaluate() is None
    m.inputs.release_requested = True
    fire(m, State.RELEASE, "release")
    assert m.setpoint.arm_target == "place" and not m.inputs.release_opened
    assert m.inputs.deadline_tick == 100 + CFG.ticks(CFG.release_timeout_s)


@covers("slip")
def test_slip() -> None:
    m = machine_in(State.HOLD, unstable_run=CFG.unstable_ticks - 1)
    assert m.evaluate() is None
    m.inputs.unstable_run = CFG.unstable_ticks
    fire(m, State.ADAPT, "slip")
    assert m.setpoint.adapting and m.adapt_count == 1


def test_slip_needs_adaptation_enabled() -> None:
    m = GraspMachine(CFG.replace(adapt=False))
    m.machine.set_state(State.HOLD)
    m.inputs.unstable_run = 1000
    assert m.evaluate() is None


@covers("recover")
def test_recover() -> None:
    m = machine_in(State.ADAPT, stable_run=CFG.ticks(CFG.stable_settle_s) - 1)
    m.setpoint.adapting = True
    assert m.evaluate() is None
    m.inputs.stable_run += 1
    fire(m, State.HOLD, "recover")
    assert not m.setpoint.adapting


@covers("calm")
def test_calm() -> None:
    q = CFG.ticks(CFG.quiet_s)
    m = machine_in(State.ADAPT, quiet_run=q)
    m.inputs.tick = 100 + q - 1  # not yet the quiet time in ADAPT itself
    assert m.evaluate() is None
    m.inputs.tick = 100 + q
    fire(m, State.HOLD, "calm")


@covers("released")
def test_released() -> None:
    m = machine_in(State.RELEASE)
    m.inputs.tick = 110
    assert m.evaluate() is None  # the open command has not gone out yet
    m.inputs.release_opened = True
    m.inputs.gripper_moving = True
    assert m.evaluate() is None
    m.inputs.gripper_moving = False
    assert m.evaluate() is None  # the fingers have not opened yet (the status lags)
    m.inputs.fingers_open = True
    fire(m, State.IDLE, "released")


@covers("reset")
def test_reset() -> None:
    m = machine_in(State.FAULT, fault_reason="still there", reset_requested=True)
    assert m.evaluate() is None
    m.inputs.fault_reason = ""
    fire(m, State.IDLE, "reset")
    assert not m.inputs.reset_requested


def test_fault_wins_over_everything() -> None:
    m = machine_in(State.HOLD, fault_reason="x", unstable_run=100, release_requested=True)
    assert m.evaluate() == "fault"


def test_at_most_one_transition_per_tick() -> None:
    # Every guard true at once: only the first of the table fires.
    m = machine_in(State.IDLE, start_requested=True, arm_moving=False)
    assert m.evaluate() == "start"
    assert m.state is State.APPROACH
    assert len(m.history) == 1


def test_docs_render_the_current_table() -> None:
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    proc = subprocess.run(
        [sys.executable, str(root / "tools" / "render_fsm.py"), "--check"],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0, proc.stderr

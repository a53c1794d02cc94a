"""The grasp state machine, built with ``transitions`` from the table in :mod:`agpt.control.states`.

``on_enter_<STATE>`` callbacks only set set-points and deadlines (:class:`Setpoint`,
``TickInputs.deadline_tick``); the control law and the safety layer turn set-points into commands.
Timeouts are tick deadlines compared every tick, never threading timers.

Per tick, :meth:`GraspMachine.evaluate` calls the guards of the transitions out of the current
state, in table order, and fires the first that holds through ``transitions`` (which checks the
same guard again as the transition's condition). Only a firing transition touches
``transitions``' machinery, so a tick without a state change allocates nothing.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from transitions import Machine

from agpt.control.config import ControllerConfig
from agpt.control.guards import GUARDS, Guard
from agpt.control.states import TRANSITIONS, State, TickInputs, Transition
from agpt.hardware.base import UNITS_MAX
from agpt.profiles import EG2_SIM


@dataclass(slots=True)
class Setpoint:
    """What the current state asks for; the safety layer clamps it before it is sent."""

    opening: float = float(UNITS_MAX)  # device units
    speed: int = 500
    force: int = 100
    adapting: bool = False  # ADAPT applies the policy's corrections every tick
    frozen: bool = False  # FAULT with on_fault="hold": send nothing new
    arm_target: str = ""  # "", "grasp", "lift", "place": where the arm should go
    arm_version: int = 0  # bumped when the arm target changes (the loop sends it once)


@dataclass(slots=True)
class TransitionRecord:
    tick: int
    t_s: float
    trigger: str
    source: State
    dest: State
    detail: str = ""


@dataclass
class GraspMachine:
    """The model object that ``transitions`` drives: state, set-points, history."""

    cfg: ControllerConfig
    inputs: TickInputs = field(default_factory=TickInputs)
    setpoint: Setpoint = field(default_factory=Setpoint)
    #: Opening at contact and the floor derived from it (device units).
    pregrasp_opening: float = float(UNITS_MAX)
    opening_floor: float = 0.0
    measured_opening: float = float(UNITS_MAX)
    stroke_mm: float = EG2_SIM.stroke_mm  # the gripper's stroke (the loop sets the backend's)
    #: CLOSING moves at ``contact_speed`` below this opening (the object's width plus
    #: ``contact_zone_mm``); -1 = width unknown: slow down at the first touch only.
    slow_opening: float = -1.0
    history: list[TransitionRecord] = field(default_factory=list)
    adapt_count: int = 0
    fault_reason: str = ""
    state: State = State.IDLE

    def __post_init__(self) -> None:
        self.machine = Machine(
            model=self,
            states=State,
            transitions=[self._as_dict(t) for t in TRANSITIONS],
            initial=State.IDLE,
            auto_transitions=False,
            ignore_invalid_triggers=False,
            after_state_change="_after_state_change",
        )
        self._candidates: dict[State, tuple[tuple[str, Guard], ...]] = {
            s: tuple((t.trigger, GUARDS[t.guard]) for t in TRANSITIONS if s in t.source)
            for s in State
        }
        self._pending: tuple[str, State] | None = None

    def _as_dict(self, t: Transition) -> dict[str, Any]:
        guard = GUARDS[t.guard]

        def condition() -> bool:
            return guard(self.inputs, self.cfg)

        return {
            "trigger": t.trigger,
            "source": list(t.source),
            "dest": t.dest,
            "conditions": [condition],
            "before": lambda: self._note(t.trigger),
        }

    # -- per tick --------------------------------------------------------------------------------
    def evaluate(self) -> str | None:
        """Real-time. Fire at most one transition (the first whose guard holds); its trigger."""
        i = self.inputs
        for trigger, guard in self._candidates[self.state]:
            if guard(i, self.cfg):
                getattr(self, trigger)()
                return trigger
        return None

    # -- callbacks -----------------------------------------------------------------------------
    def _note(self, trigger: str) -> None:
        self._pending = (trigger, self.state)

    def _after_state_change(self) -> None:
        trigger, source = self._pending or ("?", self.state)
        i = self.inputs
        detail = i.fault_reason if self.state is State.FAULT else ""
        if trigger == "timeout":
            detail = f"{source.value} deadline passed"
        self.history.append(TransitionRecord(i.tick, i.t_s, trigger, source, self.state, detail))
        i.state_tick = i.tick
        self._pending = None

    def _deadline(self, seconds: float | None) -> None:
        i = self.inputs
        i.deadline_tick = -1 if seconds is None else i.tick + self.cfg.ticks(seconds)

    def on_enter_IDLE(self) -> None:
        self._deadline(None)
        self.setpoint.adapting = False
        self.inputs.start_requested = False
        self.inputs.reset_requested = False

    def on_enter_APPROACH(self) -> None:
        sp = self.setpoint
        sp.opening, sp.speed, sp.force = (
            self.pregrasp_opening,
            self.cfg.grasp_speed,
            self.cfg.close_force,
        )
        sp.frozen = False
        self._arm("grasp")
        self._deadline(self.cfg.approach_timeout_s)

    def on_enter_CLOSING(self) -> None:
        sp = self.setpoint
        sp.opening, sp.speed, sp.force = 0.0, self.cfg.close_speed, self.cfg.close_force
        self._deadline(self.cfg.close_timeout_s)

    def on_enter_INITIAL_GRASP(self) -> None:
        # The floor comes from where the fingers touched: no crushing below contact - max_squeeze.
        # "Where they touched" is the start of the contact run, not this tick: the debounce ticks
        # in between already squeezed the object, and a floor measured from the squeezed
        # opening would allow that squeeze twice.
        c = self.cfg
        squeeze_mm = c.max_squeeze_mm  # the same for every object: no object fact but width
        squeeze = squeeze_mm * UNITS_MAX / self.stroke_mm
        contact = max(self.measured_opening, self.inputs.touch_opening)
        self.opening_floor = max(0.0, contact - squeeze)
        sp = self.setpoint
        sp.opening = min(self.measured_opening, max(self.opening_floor, self.inputs.grasp_opening))
        sp.speed, sp.force = c.grasp_speed, c.force_cap
        self._deadline(c.grasp_timeout_s)

    def on_enter_LIFT(self) -> None:
        self._arm("lift")
        self._deadline(self.cfg.lift_timeout_s)

    def on_enter_HOLD(self) -> None:
        self.setpoint.adapting = False
        self._deadline(None)

    def on_enter_ADAPT(self) -> None:
        self.setpoint.adapting = True
        self.adapt_count += 1
        self._deadline(None)

    def on_enter_RELEASE(self) -> None:
        self.setpoint.adapting = False
        self.inputs.release_opened = False
        self._arm("place")
        self._deadline(self.cfg.release_timeout_s)

    def on_enter_FAULT(self) -> None:
        sp = self.setpoint
        sp.adapting = False
        self.fault_reason = self.inputs.fault_reason or self.fault_reason
        self._deadline(None)
        if self.cfg.on_fault == "open":
            sp.opening, sp.frozen = float(UNITS_MAX), False
        else:
            sp.frozen = True  # keep the current opening: never drop what is held

    def _arm(self, target: str) -> None:
        self.setpoint.arm_target = target
        self.setpoint.arm_version += 1

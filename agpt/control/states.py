"""The grasp state machine as data: states, the inputs its guards read, and the transition table.

Read top to bottom, the table is the controller's behaviour; ``docs/controller.md`` renders it
(``python tools/render_fsm.py``). Per tick the machine evaluates the transitions out of the current
state in table order and fires the first whose guard holds, so at most one transition per tick and
fault handling always wins.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass


class State(enum.Enum):
    IDLE = "idle"
    APPROACH = "approach"
    CLOSING = "closing"
    INITIAL_GRASP = "initial_grasp"
    LIFT = "lift"
    HOLD = "hold"
    ADAPT = "adapt"
    RELEASE = "release"
    FAULT = "fault"


#: Stable small integers for the run log (``fsm.state`` column).
STATE_CODES: dict[State, int] = {s: i for i, s in enumerate(State)}


@dataclass(slots=True)
class TickInputs:
    """What the guards see this tick: numbers and flags the loop updates in place, no history
    beyond the run counters it maintains (consecutive ticks a condition has held)."""

    tick: int = 0
    t_s: float = 0.0
    state_tick: int = 0  # tick the current state was entered
    deadline_tick: int = -1  # the current state faults at this tick; -1 = none
    pad_counts: tuple[float, float] = (0.0, 0.0)  # calibrated counts summed per pad
    contact_run: int = 0  # ticks both pads have been above contact_counts
    #: Measured opening at the first tick of the present contact run: where the fingers met the
    #: object, before the debounce ticks squeezed it further (-1 = no contact yet).
    touch_opening: float = -1.0
    touched: bool = False  # a pad feels something (either pad above contact_counts)
    lost_run: int = 0  # ticks both pads have been below lost_counts (while holding)
    #: Mean pad pressure-centroid shift down the rows (mm) from its place before the lift:
    #: > 0 the pads carry the object's weight, < 0 they push it down onto a support.
    load_shift_mm: float = 0.0
    unloaded_run: int = 0  # ticks held still (HOLD / ADAPT) with load_shift_mm <= -unloaded_shift
    margin: float = 0.0  # stability score minus threshold (> 0 = stable)
    unstable_run: int = 0
    stable_run: int = 0
    quiet_run: int = 0  # ticks with max |dS| below quiet_ds_counts
    grasp_opening: float = 0.0  # the initial grasp generator's output this tick
    gripper_moving: bool = False
    arm_moving: bool = False
    release_opened: bool = False  # the release has sent its open command
    #: The measured opening is back near the pre-grasp opening (the fingers let go): a status
    #: that has not caught up with the open command yet (a slow link) cannot end the release.
    fingers_open: bool = False
    fault_reason: str = ""  # non-empty = a fault is present (watchdog, device, bad frame)
    start_requested: bool = False
    release_requested: bool = False
    reset_requested: bool = False

    @property
    def ticks_in_state(self) -> int:
        return self.tick - self.state_tick

    def count_contact(
        self,
        p0: float,
        p1: float,
        opening: float,
        holding: bool,
        contact_counts: float,
        lost_counts: float,
    ) -> None:
        """Real-time. The pad runs from this tick's pad sums ``p0``, ``p1`` (calibrated counts)
        at the measured ``opening``; ``holding``: the object should be in the fingers."""
        self.pad_counts = (p0, p1)
        if min(p0, p1) > contact_counts:
            if self.contact_run == 0:
                self.touch_opening = opening  # where this contact run began
            self.contact_run += 1
        else:
            self.contact_run = 0
        self.touched = max(p0, p1) > contact_counts
        self.lost_run = self.lost_run + 1 if holding and max(p0, p1) < lost_counts else 0

    def count_margin(self, margin: float, max_ds: float, quiet_ds_counts: float) -> None:
        """Real-time. The stability runs from this tick's ``margin``, the quiet run from its
        largest taxel change ``max_ds`` (counts)."""
        self.margin = margin
        if margin < 0.0:
            self.unstable_run += 1
            self.stable_run = 0
        else:
            self.stable_run += 1
            self.unstable_run = 0
        self.quiet_run = self.quiet_run + 1 if max_ds < quiet_ds_counts else 0


@dataclass(frozen=True, slots=True)
class Transition:
    trigger: str
    source: tuple[State, ...]
    dest: State
    guard: str  # name of a predicate in agpt.control.guards
    why: str


_ALL_BUT_FAULT = tuple(s for s in State if s is not State.FAULT)
_WITH_DEADLINE = (State.APPROACH, State.CLOSING, State.INITIAL_GRASP, State.LIFT, State.RELEASE)

TRANSITIONS: tuple[Transition, ...] = (
    Transition(
        "fault",
        _ALL_BUT_FAULT,
        State.FAULT,
        "fault",
        "watchdog, device fault code, driver error or a non-finite frame",
    ),
    Transition(
        "timeout", _WITH_DEADLINE, State.FAULT, "deadline_passed", "the state outlived its deadline"
    ),
    Transition("start", (State.IDLE,), State.APPROACH, "start_requested", "a grasp is requested"),
    Transition(
        "arrive", (State.APPROACH,), State.CLOSING, "arrived", "arm at the grasp pose, fingers open"
    ),
    Transition(
        "touch", (State.CLOSING,), State.INITIAL_GRASP, "contact", "both pads feel the object"
    ),
    Transition(
        "settle",
        (State.INITIAL_GRASP,),
        State.LIFT,
        "grasp_settled",
        "fingers at the generator's opening and settled",
    ),
    Transition("lifted", (State.LIFT,), State.HOLD, "lifted", "arm at the lift pose"),
    Transition(
        "lose",
        (State.LIFT, State.HOLD, State.ADAPT),
        State.IDLE,
        "object_lost",
        "contact lost: the object dropped",
    ),
    Transition(
        "grounded",
        (State.HOLD, State.ADAPT),
        State.IDLE,
        "object_unloaded",
        "pads push the object down instead of carrying it (shear reversed): it slid onto a support",
    ),
    Transition(
        "release",
        (State.HOLD, State.ADAPT),
        State.RELEASE,
        "release_requested",
        "the task asks to place the object",
    ),
    Transition(
        "slip",
        (State.HOLD,),
        State.ADAPT,
        "unstable",
        "stability score below threshold (debounced), adaptation enabled",
    ),
    Transition(
        "recover", (State.ADAPT,), State.HOLD, "stable_settled", "stable again for the settle time"
    ),
    Transition(
        "calm",
        (State.ADAPT,),
        State.HOLD,
        "disturbance_over",
        "no tactile change for the quiet time",
    ),
    Transition(
        "released", (State.RELEASE,), State.IDLE, "released", "object placed and fingers open"
    ),
    Transition(
        "reset", (State.FAULT,), State.IDLE, "fault_cleared", "fault gone and a reset requested"
    ),
)

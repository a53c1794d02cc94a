"""The controllers the evaluation compares, in one place: name, label, plot colour and how a run
builds it. A new baseline is one more :class:`Entry` here (docs/architecture.md, "Where to add
things"); the protocol, the command line and the report read this table.

``kind`` says what drives the gripper:

* ``"controller"`` -- the agpt controller (:class:`agpt.control.loop.Controller`) on the
  simulator backend, with ``adapt`` and ``grip_mode`` as given and the models in
  ``models_subdir`` of the models directory;
* ``"slip_servo"`` -- :class:`agpt.eval.slip_servo.SlipServoController` with the tuned
  parameters;
* ``"expert"`` -- :class:`agpt.demo.expert.ScriptedExpert` on the simulator truth, with
  ``operator`` (None: the scripted human expert's own settings).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from agpt.control.config import GripMode
from agpt.control.episode import LEARNED_GRIP_FILE
from agpt.demo.expert import OperatorConfig

Kind = Literal["controller", "slip_servo", "expert"]

#: The models of the paper's literal law live in this subdirectory of the models directory.
PAPER_MODELS_SUBDIR = "paper"

#: The truth bound's ceiling: this fraction of the object's force cap (the crush force of a thin
#: wall, else the gripper's 20 N), applied once. The crush latch fires at the cap; the 4 % leave
#: room for the pad springs' overshoot when the set-point steps (docs/evaluation.md).
TRUTH_BOUND_CEILING = 0.96

#: The best a truth-driven grip reaches on this simulator and gripper: the scripted expert with
#: the least human margin, no reaction delay beyond one frame, no perception noise, a fast
#: force loop both ways, no force floor of its own and the ceiling above. It sees the load
#: (weight, pulls, presses) one frame late and, what a force loop cannot follow, the peak load
#: of the scenario over the next ``preview_s`` (a vibration's or a shake's cycle, a tug's
#: rise): a grip that tracks the mean need of a vibration lets a light object fall, so that is
#: not a bound (docs/evaluation.md, "Controllers").
TRUTH_BOUND = OperatorConfig(
    reaction_delay_s=(0.0, 0.0),
    margin=(1.1, 1.1),
    noise_rel=0.0,
    disturbance_clamp=(0.0, 0.0),
    tighten_tau_s=0.02,
    loosen_tau_s=0.05,
    loosen_hold_tau_s=0.05,
    force_limit_fraction=TRUTH_BOUND_CEILING,
    force_floor_n=0.02,  # one force unit: no floor of its own
    lookahead_s=0.0,  # the preview sees the load ahead; no extrapolation on top
    preview_s=0.1,
    # It feels a slip as soon as the object moves: under a vertical shake the fingers' servo
    # rings and the pads' normal force swings about the set-point, and a heavy stiff bottle
    # crept 10 mm at 3 mm/s without it (the sauce bottle's shake_vertical_3hz).
    slip_seen_mm_s=0.5,
)


@dataclass(frozen=True, slots=True)
class Entry:
    """One compared controller."""

    name: str
    label: str
    colour: str
    kind: Kind
    adapt: bool = True
    grip_mode: GripMode = "opening"
    models_subdir: str = ""
    operator: OperatorConfig | None = None
    #: Another adaptation policy file in the models directory (the learned grip's).
    policy_file: str = ""
    #: ``agpt-eval run --set`` changes its ControllerConfig (the shipped controller; the
    #: baselines keep their fixed definitions).
    configurable: bool = False


REGISTRY: tuple[Entry, ...] = (
    # Without adaptation the hold keeps the initial grasp (the paper's "without").
    Entry("no_adapt", "no adaptation", "#9e9e9e", "controller", adapt=False),
    # The hand-written grip law (agpt.control.grip): the shipped controller until the learned
    # grip holds as well, then the baseline it is measured against.
    Entry("grip_law", "grip law", "#1f77b4", "controller", grip_mode="force", configurable=True),
    Entry(
        "he_agpt_paper",
        "he-AGPT (paper's law)",
        "#9467bd",
        "controller",
        models_subdir=PAPER_MODELS_SUBDIR,
    ),
    # The learned grip: the policy's grip-force set-point inside the safety shell, trained by
    # DAgger with the truth bound as teacher (agpt-train dagger, docs/controller.md).
    Entry(
        "learned_grip",
        "learned grip (DAgger)",
        "#17becf",
        "controller",
        grip_mode="policy",
        policy_file=LEARNED_GRIP_FILE,
    ),
    Entry("slip_servo", "slip servo (Romano 2011)", "#ff7f0e", "slip_servo"),
    Entry("expert", "scripted expert (truth)", "#2ca02c", "expert"),
    Entry("truth_bound", "truth bound", "#8c564b", "expert", operator=TRUTH_BOUND),
)

BY_NAME: dict[str, Entry] = {e.name: e for e in REGISTRY}
#: The controller ``agpt-controller`` runs with no arguments: the one the acceptance checks, the
#: gain over no adaptation and ``--set`` speak of.
SHIPPED = "grip_law"
CONTROLLERS: tuple[str, ...] = tuple(e.name for e in REGISTRY)
LABELS: dict[str, str] = {e.name: e.label for e in REGISTRY}
COLOURS: dict[str, str] = {e.name: e.colour for e in REGISTRY}

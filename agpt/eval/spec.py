"""What one evaluation run is and what it leaves: the picklable :class:`RunSpec` a worker gets and
the per-tick :class:`Series` the metrics read, whoever drove the gripper (agpt.eval.protocol
runs them, agpt.eval.metrics scores them)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from agpt.eval.slip_servo import SlipServoParams
from agpt.sim.catalog import ObjectSpec
from agpt.sim.disturbances import Disturbance, Pour
from agpt.sim.truth import TruthConfig

F64 = npt.NDArray[np.float64]
BOOL = npt.NDArray[np.bool_]

#: No contact this many ticks (0.1 s) after the object was held = lost (the stop rule and the
#: metrics use the same): the simulator's own drop latch, one frame per control tick.
LOST_TICKS = TruthConfig().contact_lost_frames


@dataclass(frozen=True, slots=True)
class RunSpec:
    """Everything that defines one run; picklable (frozen dataclasses all the way down)."""

    protocol: str  # "table1" | "suite" | "tune"
    case: str  # "pour" or a suite case name
    controller: str  # one of CONTROLLERS
    obj: ObjectSpec
    seed: int
    #: Timed from the first hold after the lift.
    disturbances: tuple[Disturbance, ...] = ()
    #: Metrics window (onset, end), seconds after the first hold.
    window_s: tuple[float, float] = (0.0, 0.0)
    settle_s: float = 0.5  # suite: run on this long after the window
    full_hold_s: float = 1.0  # pour: stop this long after the object is full
    max_duration_s: float = 30.0
    models_dir: str = ""  # "" = the shipped models
    servo: SlipServoParams = field(default_factory=SlipServoParams)
    keep_series: bool = False
    #: Suite: the largest load the case puts on the grasp (N) and whether it is physically
    #: holdable (at most 2 mu F_cap).
    peak_load_n: float = 0.0
    below_limit: bool = True
    #: Suite: the peak load over the physical limit (peak_load_n / 2 mu F_cap; 0 = not known).
    load_fraction: float = 0.0
    #: Suite, periodic cases (vibration, shake): the disturbance's frequency, for the need's
    #: per-cycle peak (0 = not periodic).
    period_hz: float = 0.0
    #: grip_law only: ControllerConfig fields changed from their defaults (``agpt-eval run --set``),
    #: as (name, value) pairs; the baselines keep their fixed definitions.
    law_config: tuple[tuple[str, Any], ...] = ()
    #: Scripted-expert runs only: OperatorConfig fields changed from the entry's operator, as
    #: (name, value) pairs (tools/reaction_bound.py: the truth bound with a reaction delay).
    operator_config: tuple[tuple[str, Any], ...] = ()
    #: The simulated sensor (agpt.sim.sensors.VARIANTS): the nominal one or a variant.
    sensor: str = "nominal"

    @property
    def pour(self) -> bool:
        return any(isinstance(d, Pour) for d in self.disturbances)

    def key(self) -> str:
        return f"{self.protocol}/{self.case}/{self.controller}/{self.obj.name}/{self.seed}"

    def row_head(self) -> dict[str, Any]:
        """The fields every result row of this run starts with, an error row's too."""
        return {
            "key": self.key(),
            "protocol": self.protocol,
            "case": self.case,
            "controller": self.controller,
            "object": self.obj.name,
            "seed": self.seed,
        }


@dataclass
class Series:
    """Per-tick arrays of one run, whoever drove the gripper."""

    t_s: F64
    holding: BOOL  # the controller considers the object grasped (LIFT, HOLD, ADAPT / expert)
    adapting: BOOL  # ADAPT (controllers); False for the expert
    command: F64  # the opening command in force this tick (device units)
    opening: F64  # measured opening
    force_n: F64  # the gripper's force reading
    normal_n: F64  # sim truth: mean pad normal force
    load_n: F64  # sim truth: tangential load the pads carry
    mass_g: F64
    water_g: F64
    contact: BOOL
    on_table: BOOL  # sim truth: the object touches the table (the pads do not carry it all)
    dropped: BOOL
    crushed: BOOL
    slip_mm: F64
    t_hold_s: float | None  # first hold after the lift (disturbances are timed from here)
    #: The force set-point in force this tick (device units); None where not recorded.
    command_force: F64 | None = None
    #: The grip is held on the force channel (the opening command only follows the fingers).
    force_channel: bool = False

    def downsample(self, every: int) -> dict[str, list[float]]:
        """Plot-sized lists (every n-th tick)."""
        out: dict[str, list[float]] = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if isinstance(v, np.ndarray):
                out[f.name] = [round(float(x), 4) for x in v[::every]]
        return out

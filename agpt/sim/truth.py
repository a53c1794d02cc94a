"""Simulator truth: what the physics knows and a controller never sees (``sim.*`` log columns).

:class:`SimTruth` is one instant's truth; :class:`TruthState` the world's running bookkeeping
behind it (grasp established, slip reference, drop and crush latches); :class:`TruthConfig` the
thresholds that decide contact, grasp and drop.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

F64 = npt.NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class TruthConfig:
    contact_threshold_n: float = 0.05  # pad "in contact" above this total normal force
    grasp_settle_frames: int = 10  # both pads in contact this long = grasp established
    #: No contact this long (off the table) = dropped: 0.1 s, a fall of 49 mm, past any pad.
    #: Not shorter: while a held object slides, MuJoCo's soft contact pushes the pads back and
    #: the contact list empties for a few frames although the fingers press on (docs/simulator.md,
    #: "Known limits"); a latch at 3 frames counted objects the pads caught again a few mm lower
    #: as drops. The evaluation's lost rule reads this value (``agpt.eval.spec.LOST_TICKS``).
    contact_lost_frames: int = 16
    drop_slip_mm: float = 15.0  # or the object slid this far out of the fingers


@dataclass(frozen=True, slots=True)
class SimTruth:
    """Simulator-only truth at one instant (log as ``sim.*`` columns, never a policy input)."""

    t_s: float
    mass_g: float  # true total mass (object + water)
    water_g: float
    slip_mm: float  # tangential displacement of the object relative to the fingers
    slip_velocity_mm_s: float
    slip_rotation_deg: float
    pad_contact: tuple[bool, bool]
    normal_force_n: tuple[float, float]  # per pad, from the contacts
    tangential_force_n: tuple[float, float]  # per pad, magnitude
    load_force_n: float  # magnitude of the total tangential force carried by the pads
    external_force_n: tuple[float, float, float]  # applied disturbance force (world)
    grasped: bool  # a grasp was established and is holding
    contact_lost: bool  # grasp was established, now neither pad touches the object
    on_table: bool
    dropped: bool  # latched
    drop_t_s: float | None
    crushed: bool  # latched: the wall was squeezed past its limit load (crush_force_n)
    object_pos_m: tuple[float, float, float]
    #: Latched: when MuJoCo found NaN/huge accelerations or velocities and reset its state (the
    #: frame after it, at most 6.25 ms late); nothing after it is physics
    #: (seen after drops: a falling object wedged by the fingers). None: never.
    unstable_t_s: float | None = None

    @property
    def unstable(self) -> bool:
        # A property, not a 20th field: on CPython 3.11 a 20-field frozen dataclass made every
        # truth() call keep about 200 B until the next full GC (the tick-memory test caught it).
        return self.unstable_t_s is not None

    def as_columns(self) -> dict[str, float]:
        """Flat ``sim.``-prefixed columns for a run log."""
        return {
            "sim.mass_g": self.mass_g,
            "sim.water_g": self.water_g,
            "sim.slip_mm": self.slip_mm,
            "sim.slip_velocity_mm_s": self.slip_velocity_mm_s,
            "sim.slip_rotation_deg": self.slip_rotation_deg,
            "sim.normal_force_n.0": self.normal_force_n[0],
            "sim.normal_force_n.1": self.normal_force_n[1],
            "sim.load_force_n": self.load_force_n,
            "sim.contact": float(self.pad_contact[0] and self.pad_contact[1]),
            "sim.contact_lost": float(self.contact_lost),
            # The object touches the table: with a pad still on it, "held" is not "carried".
            "sim.on_table": float(self.on_table),
            "sim.dropped": float(self.dropped),
            "sim.crushed": float(self.crushed),
            "sim.unstable": float(self.unstable),
        }


@dataclass(slots=True)
class TruthState:
    was_grasped: bool = False
    settle: int = 0
    lost: int = 0
    ref_pos: F64 | None = None
    ref_mat: F64 | None = None
    prev_rel: F64 | None = None
    slip_mm: float = 0.0
    slip_v: float = 0.0
    slip_rot_deg: float = 0.0
    dropped: bool = False
    drop_t_s: float | None = None
    crushed: bool = False
    lost_off_table: bool = False  # the present loss of contact began off the table
    lifted: bool = False  # the grasped object has been off the table
    on_table: bool = True
    unstable_t_s: float | None = None
    normal: F64 = field(default_factory=lambda: np.zeros(2))
    tangential: F64 = field(default_factory=lambda: np.zeros((2, 2)))
    tangential_world: F64 = field(default_factory=lambda: np.zeros((2, 3)))

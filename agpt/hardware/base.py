"""Device contracts shared by the simulator, the real drivers and the emulated devices.

The controller only ever talks to these three interfaces (LeRobot / ros2_control style):

* :class:`Gripper` -- an EG2-class two-finger electric gripper: opening, speed and force set-points
  in device units (0..1000 each), state read back as one block.
* :class:`TactileSensor` -- two taxel pads (our 4x4: :data:`agpt.profiles.PAD_4X4`), 32 raw ADC
  counts per frame, finger 0 taxels 0..15 row-major, then finger 1.
* :class:`ArmPose` -- the arm that carries the gripper; gives the end-effector pose P and, where the
  backend can move the arm, accepts pose targets.

Lifecycle (ros2_control's meaning): ``connect()`` opens ports and checks the device answers
(configured); commands move hardware only after ``connect()`` (active); ``disconnect()`` leaves the
device safe and releases the ports. Every method that talks to a device raises a subclass of
:class:`agpt.hardware.errors.HardwareError` on failure, never a bare ``OSError`` or ``ValueError``.
"""

from __future__ import annotations

import abc
import enum
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from agpt.profiles import PAD_4X4
from agpt.profiles import UNITS_MAX as UNITS_MAX  # device units of the set-points: 0..1000

#: Taxels per pad and pads per gripper of our pad (agpt.profiles.PAD_4X4); the frame layout is
#: (finger, row, column).
TAXEL_ROWS = PAD_4X4.rows
TAXEL_COLS = PAD_4X4.cols
N_FINGERS = PAD_4X4.pads
N_TAXELS = PAD_4X4.n_taxels
#: Full scale of the tactile board's 12-bit ADC.
ADC_MAX_COUNTS = PAD_4X4.adc_max_counts


class GripperStatus(enum.IntEnum):
    """Motion status as the EG2 family reports it (status register)."""

    UNKNOWN = 0
    OPEN = 1
    CLOSED = 2
    STOPPED = 3
    CLOSING = 4
    OPENING = 5
    STOPPED_ON_OBJECT = 6


@dataclass(frozen=True, slots=True)
class GripperCommand:
    """One motion command in device units, as sent to the device (after any clamping)."""

    opening: int  # 0 = closed .. 1000 = fully open
    speed: int  # 0..1000 of the maximum finger speed
    force: int  # 0..1000 of the maximum grip force (the device's force limit)

    def __post_init__(self) -> None:
        for name in ("opening", "speed", "force"):
            value = getattr(self, name)
            if not 0 <= value <= UNITS_MAX:
                raise ValueError(f"GripperCommand.{name}={value} outside 0..{UNITS_MAX}")


@dataclass(slots=True)
class GripperState:
    """One block read of the gripper state."""

    t_s: float  # host time of the read (backend clock: wall time on hardware, sim time in sim)
    opening: int  # measured opening, 0..1000
    force: int  # measured grip force, device units 0..1000
    force_n: float  # the same in newtons, through the profile's maximum force
    current_ma: int = 0
    temperature_c: int = 0
    status: GripperStatus = GripperStatus.UNKNOWN
    error_code: int = 0  # 0 = no fault; anything else is a device fault code

    @property
    def faulted(self) -> bool:
        return self.error_code != 0


@dataclass(slots=True)
class TactileFrame:
    """One frame of the tactile board: 32 raw counts, finger 0 row-major then finger 1."""

    seq: int  # board sequence number, u16, wraps
    t_us: int  # board timestamp in microseconds, u32, wraps
    counts: npt.NDArray[np.uint16]  # shape (32,)
    t_s: float = 0.0  # host receive time (backend clock)

    def pads(self) -> npt.NDArray[np.uint16]:
        """The counts as (finger, row, column) = (2, 4, 4), a view, no copy."""
        return self.counts.reshape(N_FINGERS, TAXEL_ROWS, TAXEL_COLS)


@dataclass(slots=True)
class Pose:
    """End-effector pose P: position in metres, orientation as a unit quaternion (w, x, y, z)."""

    t_s: float
    position_m: npt.NDArray[np.float64] = field(default_factory=lambda: np.zeros(3))
    quat_wxyz: npt.NDArray[np.float64] = field(
        default_factory=lambda: np.array([1.0, 0.0, 0.0, 0.0])
    )

    def as_vector(self, out: npt.NDArray[np.float64] | None = None) -> npt.NDArray[np.float64]:
        """P as the 7-vector (x, y, z, qw, qx, qy, qz); writes into ``out`` when given."""
        if out is None:
            out = np.empty(7)
        out[:3] = self.position_m
        out[3:] = self.quat_wxyz
        return out


class Gripper(abc.ABC):
    """A two-finger electric gripper driven by opening / speed / force set-points."""

    #: Grip force in newtons that the force set-point 1000 stands for.
    max_force_n: float
    #: Finger stroke in millimetres that opening 0..1000 spans.
    stroke_mm: float

    @abc.abstractmethod
    def connect(self) -> None:
        """Open the port and check that the device answers."""

    @abc.abstractmethod
    def disconnect(self) -> None:
        """Leave the device safe (no new motion) and release the port."""

    @abc.abstractmethod
    def read_state(self) -> GripperState:
        """Read opening, force, current, temperature, error code and status in one go."""

    @abc.abstractmethod
    def command(self, opening: int, speed: int, force: int) -> GripperCommand:
        """Start a motion to ``opening`` with the speed and force limits; returns what was sent."""

    @abc.abstractmethod
    def stop(self) -> None:
        """Stop the fingers where they are."""

    @abc.abstractmethod
    def clear_error(self) -> None:
        """Clear a latched device fault."""

    def state_age_s(self) -> float:
        """How long before the last :meth:`read_state` returned the device sampled that state
        (s). A serial device's state is at least part of a round trip old by the time it is
        read; 0 for a device read in the instant (the simulator)."""
        return 0.0

    def opening_to_mm(self, opening: float) -> float:
        """Finger gap in millimetres for an opening in device units."""
        return float(opening) * self.stroke_mm / UNITS_MAX

    def mm_to_opening(self, width_mm: float) -> float:
        """Opening in device units for a finger gap in millimetres."""
        return float(width_mm) * UNITS_MAX / self.stroke_mm


class TactileSensor(abc.ABC):
    """Two 4x4 taxel pads streaming raw counts."""

    n_taxels: int = N_TAXELS
    rate_hz: float = 160.0

    @abc.abstractmethod
    def connect(self) -> None:
        """Open the stream."""

    @abc.abstractmethod
    def disconnect(self) -> None:
        """Close the stream."""

    @abc.abstractmethod
    def latest(self) -> TactileFrame | None:
        """The newest frame, without blocking; None before the first frame arrives."""

    @abc.abstractmethod
    def drain(self) -> list[TactileFrame]:
        """Every frame received since the previous call, oldest first (for the recorder)."""


class ArmPose(abc.ABC):
    """The arm carrying the gripper: its end-effector pose, and pose targets where supported."""

    @abc.abstractmethod
    def read_pose(self) -> Pose:
        """The current end-effector pose."""

    def move_to(self, target: Pose, speed_m_s: float) -> None:
        """Start moving the end effector to ``target``. Read-only arms raise NotImplementedError."""
        raise NotImplementedError(f"{type(self).__name__} cannot be commanded")

    def is_moving(self) -> bool:
        """True while a ``move_to`` is in progress."""
        return False

"""Replay a recorded run as a read-only backend, tick by tick, deterministically.

The controller talks to devices only through :mod:`agpt.hardware.base`; :class:`ReplayBackend`
serves one episode of a log through the same three interfaces and is a
:class:`~agpt.hardware.backend.Backend` (lock-step: one recorded row per tick), so the feature
pipeline and the decision logic run offline on a recorded sim or hardware run::

    backend = ReplayBackend.open("runs/hw-2025-01-10", episode=0)
    backend.connect()                          # serves the first recorded row
    while not backend.done:
        frame = backend.tactile.latest()       # the recorded TactileFrame (or None)
        state = backend.gripper.read_state()   # the recorded GripperState
        pose = backend.arm.read_pose()         # the recorded Pose
        opening, speed, force = decide(frame, state, pose)   # any decision logic
        backend.gripper.command(opening, speed, force)  # recorded for comparison, never executed
        backend.advance(period_s)              # the next row; done after the last one
    diff = backend.compare_commands()          # what was sent then vs now

The controller itself is replayed this way by :mod:`agpt.control.replay` (``agpt-replay``): it
runs ``Controller.step()`` on this backend once per row. Nothing here moves hardware or
integrates physics: the log is the world.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import numpy.typing as npt
import pyarrow as pa

from agpt.data.reader import read_log
from agpt.data.schema import N_POSE, N_TACTILE
from agpt.hardware.backend import Backend
from agpt.hardware.base import (
    UNITS_MAX,
    ArmPose,
    Gripper,
    GripperCommand,
    GripperState,
    GripperStatus,
    Pose,
    TactileFrame,
    TactileSensor,
)
from agpt.hardware.errors import HardwareError
from agpt.profiles import EG2_SIM, GripperProfile


class ReplayError(HardwareError):
    """Replay misuse: reading before connect() served a row, not connected, no such episode."""


class RecordedReadFailure(HardwareError):
    """The recorded run's gripper read failed at this row; the replay fails it too."""


#: ``observation.gripper_status`` of a row whose gripper read failed (agpt.control.runlog).
READ_FAILED = -1


@dataclass(frozen=True, slots=True)
class CommandRecord:
    """A command given during replay, next to what the recorded run sent at that tick."""

    frame_index: int
    given: GripperCommand
    recorded: GripperCommand
    recorded_sent: bool


class _Episode:
    """Columns of one episode as numpy arrays (decoded once, indexed per tick)."""

    def __init__(self, table: pa.Table) -> None:
        def col(name: str) -> npt.NDArray[np.generic]:
            return np.asarray(table.column(name).to_numpy())

        def fixed(name: str, width: int) -> npt.NDArray[np.generic]:
            arr = table.column(name).combine_chunks()
            return np.asarray(arr.flatten().to_numpy()).reshape(-1, width)

        self.n: int = table.num_rows
        self.frame_index = col("frame_index").astype(np.int64)
        self.timestamp = col("timestamp").astype(np.float64)
        self.tactile = fixed("observation.tactile", N_TACTILE).astype(np.uint16)
        self.seq = col("observation.tactile_seq").astype(np.int64)
        self.t_us = col("observation.tactile_t_us").astype(np.int64)
        self.opening = col("observation.opening").astype(np.int64)
        self.force = col("observation.force").astype(np.int64)
        self.force_n = col("observation.force_n").astype(np.float64)
        self.status = col("observation.gripper_status").astype(np.int64)
        self.error = col("observation.error_code").astype(np.int64)
        self.pose = fixed("observation.pose", N_POSE).astype(np.float64)
        self.a_opening = col("action.opening").astype(np.int64)
        self.a_speed = col("action.speed").astype(np.int64)
        self.a_force = col("action.force").astype(np.int64)
        self.a_sent = col("action.sent").astype(bool)
        # Whether the arm was moving (the guards read it); logs before the column: never.
        if "arm.moving" in table.column_names:
            self.arm_moving = col("arm.moving").astype(bool)
        else:
            self.arm_moving = np.zeros(self.n, dtype=bool)
        self.phase = table.column("phase").to_pylist()
        # What the controller read at full precision (its run logs have these columns): the
        # backend's clock, the frame's receive time, the grip force, the gripper state's age.
        # Without them: the episode's time, the frame as of its tick, float32 force, age 0.
        names = table.column_names
        exact = "replay.clock_s" in names
        self.exact = exact
        self.clock = col("replay.clock_s").astype(np.float64) if exact else self.timestamp
        self.frame_t_s = col("replay.tactile_t_s").astype(np.float64) if exact else self.timestamp
        self.force_n_exact = col("replay.force_n").astype(np.float64) if exact else self.force_n
        self.age_s = (
            col("replay.gripper_age_s").astype(np.float64)
            if "replay.gripper_age_s" in names
            else np.zeros(self.n)
        )


class ReplayBackend(Backend):
    """One episode of a log behind ``.tactile``, ``.gripper`` and ``.arm`` (see module doc)."""

    lockstep = True
    gripper: ReplayGripper
    tactile: ReplayTactile
    arm: ReplayArm

    def __init__(
        self,
        table: pa.Table,
        *,
        gripper: GripperProfile = EG2_SIM,
        meta: dict[str, Any] | None = None,
    ) -> None:
        """``gripper``: the recorded gripper's mechanics (the log holds device units); a
        controller log's ``meta`` (its ``controller`` key) overrides it with the recorded one."""
        self.meta: dict[str, Any] = dict(meta or {})
        recorded = (self.meta.get("controller") or {}).get("gripper")
        if recorded:
            gripper = replace(
                gripper,
                max_force_n=float(recorded["max_force_n"]),
                stroke_mm=float(recorded["stroke_mm"]),
            )
        order = np.argsort(np.asarray(table.column("frame_index").to_numpy()), kind="stable")
        #: The episode's rows in frame order, as recorded.
        self.table = table.take(pa.array(order))
        self._ep = _Episode(self.table)
        self._i = -1
        self._finished = False
        self.tactile = ReplayTactile(self)
        self.gripper = ReplayGripper(
            self, max_force_n=gripper.max_force_n, stroke_mm=gripper.stroke_mm
        )
        self.arm = ReplayArm(self)

    @classmethod
    def open(cls, path: str | os.PathLike[str], episode: int | None = None) -> ReplayBackend:
        """Replay ``episode`` of the log at ``path`` (the first one when None)."""
        log = read_log(path)
        eps = log.episodes()
        if not eps:
            raise ReplayError(f"{path}: log has no rows")
        ep = eps[0] if episode is None else episode
        if ep not in eps:
            raise ReplayError(f"{path}: no episode {ep} (have {eps[0]}..{eps[-1]})")
        return cls(log.episode(ep), meta=log.meta)

    # -- time ----------------------------------------------------------------------------------
    def __len__(self) -> int:
        return self._ep.n

    @property
    def index(self) -> int:
        """Row being served (-1 before connect())."""
        return self._i

    @property
    def done(self) -> bool:
        """The last row has been served and its tick ended (:meth:`advance` on it)."""
        return self._finished

    @property
    def t_s(self) -> float:
        """The recorded clock of the row being served (the backend's, as the run read it)."""
        self._require_row()
        return float(self._ep.clock[self._i])

    @property
    def phase(self) -> str:
        self._require_row()
        return str(self._ep.phase[self._i])

    def connect(self) -> None:
        """Connect the devices and serve the first recorded row (a connected device has a
        state)."""
        self.gripper.connect()
        self.tactile.connect()
        if self._i < 0 and self._ep.n > 0:
            self._i = 0

    def disconnect(self) -> None:
        self.gripper.disconnect()
        self.tactile.disconnect()

    def now_s(self) -> float:
        """The recorded time of the row being served."""
        return self.t_s

    def advance(self, period_s: float) -> None:
        """End the tick: serve the next recorded row (the log keeps its own time, so
        ``period_s`` is not used); after the last one, :attr:`done`."""
        if self._i + 1 >= self._ep.n:
            self._finished = True
        else:
            self._i += 1

    def rewind(self) -> None:
        """Back to the first row, the commands given so far forgotten."""
        self._i = 0 if self._ep.n > 0 else -1
        self._finished = False
        self.tactile._drained_to = -1
        self.gripper.commands.clear()

    def _require_row(self) -> int:
        if self._i < 0:
            raise ReplayError("replay: call connect() before reading (no row served yet)")
        return self._i

    # -- the recorded run ----------------------------------------------------------------------
    def recorded_command(self) -> tuple[GripperCommand, bool]:
        """The command the recorded run had sent as of this row, and whether it sent it now."""
        i = self._require_row()
        e = self._ep
        cmd = GripperCommand(int(e.a_opening[i]), int(e.a_speed[i]), int(e.a_force[i]))
        return cmd, bool(e.a_sent[i])

    def compare_commands(self) -> list[CommandRecord]:
        """Every command given during replay, next to the recorded one at the same row."""
        return list(self.gripper.commands)

    def _frame(self, i: int) -> TactileFrame | None:
        e = self._ep
        if e.seq[i] < 0:
            return None
        return TactileFrame(
            seq=int(e.seq[i]),
            t_us=int(e.t_us[i]),
            counts=e.tactile[i].copy(),
            t_s=float(e.frame_t_s[i]),
        )


class ReplayTactile(TactileSensor):
    """Serves the recorded tactile column; ``drain()`` returns each new recorded frame once."""

    def __init__(self, backend: ReplayBackend) -> None:
        self._b = backend
        self._connected = False
        self._drained_to = -1

    def connect(self) -> None:
        self._connected = True

    def disconnect(self) -> None:
        self._connected = False

    def latest(self) -> TactileFrame | None:
        if not self._connected:
            raise ReplayError("ReplayTactile is not connected: call connect() first")
        return self._b._frame(self._b._require_row())

    def drain(self) -> list[TactileFrame]:
        if not self._connected:
            raise ReplayError("ReplayTactile is not connected: call connect() first")
        i = self._b._require_row()
        out: list[TactileFrame] = []
        last_seq: int | None = None
        for j in range(self._drained_to + 1, i + 1):
            f = self._b._frame(j)
            # The log holds the newest frame per tick: a repeated seq is the same frame.
            if f is not None and f.seq != last_seq:
                out.append(f)
                last_seq = f.seq
        self._drained_to = i
        return out


class ReplayGripper(Gripper):
    """Read side of the recorded gripper; commands are recorded for comparison, not executed."""

    def __init__(self, backend: ReplayBackend, *, max_force_n: float, stroke_mm: float) -> None:
        self._b = backend
        self.max_force_n = max_force_n
        self.stroke_mm = stroke_mm
        self._connected = False
        self.commands: list[CommandRecord] = []

    def connect(self) -> None:
        self._connected = True

    def disconnect(self) -> None:
        self._connected = False

    def _check(self) -> int:
        if not self._connected:
            raise ReplayError("ReplayGripper is not connected: call connect() first")
        return self._b._require_row()

    def read_state(self) -> GripperState:
        i = self._check()
        e = self._b._ep
        status = int(e.status[i])
        if status == READ_FAILED:
            raise RecordedReadFailure(f"the recorded run's gripper read failed at row {i}")
        return GripperState(
            t_s=float(e.clock[i]),
            opening=int(e.opening[i]),
            force=int(e.force[i]),
            force_n=float(e.force_n_exact[i]),
            status=GripperStatus(status)
            if status in GripperStatus._value2member_map_
            else GripperStatus.UNKNOWN,
            error_code=int(e.error[i]),
        )

    def command(self, opening: int, speed: int, force: int) -> GripperCommand:
        i = self._check()
        given = GripperCommand(
            opening=int(np.clip(opening, 0, UNITS_MAX)),
            speed=int(np.clip(speed, 0, UNITS_MAX)),
            force=int(np.clip(force, 0, UNITS_MAX)),
        )
        recorded, sent = self._b.recorded_command()
        self.commands.append(CommandRecord(int(self._b._ep.frame_index[i]), given, recorded, sent))
        return given

    def state_age_s(self) -> float:
        """The recorded state's age at the device, as the run's loop read it."""
        return float(self._b._ep.age_s[self._check()])

    def stop(self) -> None:
        self._check()

    def clear_error(self) -> None:
        self._check()


class ReplayArm(ArmPose):
    """The recorded end-effector pose and whether the arm was moving (read-only: ``move_to``
    raises NotImplementedError)."""

    def __init__(self, backend: ReplayBackend) -> None:
        self._b = backend

    def read_pose(self) -> Pose:
        i = self._b._require_row()
        p = self._b._ep.pose[i]
        return Pose(
            t_s=float(self._b._ep.clock[i]), position_m=p[:3].copy(), quat_wxyz=p[3:].copy()
        )

    def is_moving(self) -> bool:
        return bool(self._b._ep.arm_moving[self._b._require_row()])

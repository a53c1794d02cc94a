"""The controller's per-tick record: preallocated columns, filled in place every tick.

Column names follow the run-log schema of ``agpt.data`` (``observation.*``, ``action.*`` = the
command as sent, ``fsm.*``, ``core.*``, ``timing.*``, ``sim.*``). The loop writes numbers into
arrays sized at start (no allocation, no formatting per tick); :meth:`TickLog.columns` hands the
filled part to a writer.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np
import numpy.typing as npt

from agpt.control.safety import Command
from agpt.data.schema import Column
from agpt.hardware.base import N_TAXELS, GripperState, TactileFrame

TIMING_STAGES = ("read", "features", "core", "fsm", "safety", "write")
#: ``observation.gripper_status`` of a tick whose gripper read failed (no GripperStatus code).
READ_FAILED = -1

#: The controller's own columns, beyond the standard run-log ones: named, typed and described
#: here once; the tick log stores them (floats as float64, the rest as int64) and the run-log
#: writer (:mod:`agpt.control.runlog_io`) declares them to the recorder.
CONTROLLER_COLUMNS: tuple[Column, ...] = (
    Column("core.score", "float64", "", "stability score (higher = stabler)"),
    Column("core.margin", "float64", "", "stability score minus threshold"),
    Column("core.policy_dtheta", "float64", "0..1000", "adaptation policy output"),
    Column("core.grasp_opening", "float64", "0..1000", "initial grasp generator output"),
    Column("setpoint.opening", "float64", "0..1000", "set-point after the safety layer"),
    Column("safety.clamped", "int32", "", "bits: 1 force cap, 2 opening floor, 4 rate limit"),
    Column("fsm.state", "int8", "", "state code (agpt.control.states.STATE_CODES)"),
    Column("arm.moving", "bool", "", "the arm reported a move in progress (for exact replay)"),
    # What the loop read at full precision, so that a replay serves the very same numbers
    # (timestamp is shifted to the episode's start, observation.force_n is float32).
    Column("replay.clock_s", "float64", "s", "the backend's clock at the tick (sim or monotonic)"),
    Column("replay.tactile_t_s", "float64", "s", "host receive time of the frame, NaN = none"),
    Column("replay.force_n", "float64", "N", "measured grip force as the loop read it"),
    Column("replay.gripper_age_s", "float64", "s", "the gripper state's age at the device"),
    Column("load.shift_mm", "float64", "mm", "carried-load cue: pad centroid shift, NaN = unseen"),
    Column("load.raw_shift_mm", "float64", "mm", "the cue unfiltered (the learned grip's input)"),
    # The lift probe's result as the learned grip read it (agpt.control.shell): with the skin
    # and the raw cue, what rebuilds its inputs offline (agpt.features.features_from_log).
    Column("shell.anchor_n", "float64", "N", "the learned grip's anchor force, NaN = not used"),
    Column("shell.anchor_shift_mm", "float64", "mm", "the load cue at the anchor, NaN = not used"),
    # A person's ask over the learned grip (agpt.demo.takeover): the label of a correction.
    Column("shell.teacher_n", "float64", "N", "an operator's or teacher's ask, NaN = the policy's"),
    *(
        Column(f"timing.{s}_us", "float32", "us", f"time of the {s} stage of the tick")
        for s in (*TIMING_STAGES, "compute")
    ),
)
_OWN_F64 = tuple(c.name for c in CONTROLLER_COLUMNS if c.type.startswith("float"))
_OWN_I64 = tuple(c.name for c in CONTROLLER_COLUMNS if not c.type.startswith("float"))

#: The standard run-log columns (agpt.data.schema) the tick log fills, by how it stores them.
SCALARS_F64 = (
    "timestamp",
    "observation.opening",
    "observation.force",
    "observation.force_n",
    *_OWN_F64,
)
SCALARS_I64 = (
    "frame_index",
    "action.opening",
    "action.speed",
    "action.force",
    "action.sent",
    "observation.gripper_status",
    "observation.error_code",
    "observation.tactile_seq",
    "observation.tactile_t_us",
    *_OWN_I64,
)


class TickLog:
    def __init__(self, capacity: int, sim_columns: tuple[str, ...] = ()) -> None:
        self.capacity = int(capacity)
        self.n = 0
        self.f64: dict[str, npt.NDArray[np.float64]] = {
            k: np.zeros(self.capacity) for k in (*SCALARS_F64, *sim_columns)
        }
        self.i64: dict[str, npt.NDArray[np.int64]] = {
            k: np.zeros(self.capacity, dtype=np.int64) for k in SCALARS_I64
        }
        for k in ("observation.tactile_seq", "observation.tactile_t_us"):
            self.i64[k].fill(-1)  # -1 = no frame yet, as the run-log schema says
        # Filled after each tick by the run-log writer's hook (RunLogWriter): NaN = not seen.
        self.f64["load.shift_mm"].fill(np.nan)
        self.f64["load.raw_shift_mm"].fill(np.nan)
        self.f64["shell.anchor_n"].fill(np.nan)
        self.f64["shell.anchor_shift_mm"].fill(np.nan)
        self.f64["shell.teacher_n"].fill(np.nan)
        self.tactile = np.zeros((self.capacity, N_TAXELS), dtype=np.uint16)
        self.pose = np.zeros((self.capacity, 7))
        self.sim_columns = sim_columns
        # Touch every page now: np.zeros maps memory lazily, so an untouched log would grow the
        # process while the run fills it (and page faults would land in the tick).
        arrays: list[np.ndarray] = [*self.f64.values(), *self.i64.values(), self.tactile, self.pose]
        for arr in arrays:
            arr.fill(arr.flat[0] if arr.size else 0)

    @property
    def full(self) -> bool:
        return self.n >= self.capacity

    def record(
        self,
        t_s: float,
        tick: int,
        frame: TactileFrame | None,
        gs: GripperState | None,
        pose: npt.NDArray[np.float64],
        out: npt.NDArray[np.float64],
        setpoint_opening: float,
        cmd: Command,
        sent: int,
        state_code: int,
        arm_moving: bool,
        stamps_ns: tuple[int, int, int, int, int, int, int],
        truth: Mapping[str, float] | None = None,
    ) -> None:
        """Real-time. Fill row ``n`` (the caller checks :attr:`full`): what was read (``frame``,
        ``gs``: None when a read failed), the core's ``out``, the command as sent, the stage
        clock readings ``stamps_ns`` (before reading, then after each of the six stages) and,
        with sim columns, this tick's ``truth``."""
        k = self.n
        f, n = self.f64, self.i64
        f["timestamp"][k] = t_s
        f["replay.clock_s"][k] = t_s
        n["frame_index"][k] = tick
        if frame is not None:
            self.tactile[k] = frame.counts
            n["observation.tactile_seq"][k] = frame.seq
            n["observation.tactile_t_us"][k] = frame.t_us
            f["replay.tactile_t_s"][k] = frame.t_s
        else:
            f["replay.tactile_t_s"][k] = math.nan
        if gs is not None:
            f["observation.opening"][k] = gs.opening
            f["observation.force"][k] = gs.force
            f["observation.force_n"][k] = gs.force_n
            f["replay.force_n"][k] = gs.force_n
            n["observation.gripper_status"][k] = int(gs.status)
            n["observation.error_code"][k] = gs.error_code
        else:
            # A failed read: the replay fails it too (the row's other readings are zeros).
            n["observation.gripper_status"][k] = READ_FAILED
        self.pose[k] = pose
        f["core.score"][k] = out[0]
        f["core.margin"][k] = out[1]
        f["core.policy_dtheta"][k] = out[2]
        f["core.grasp_opening"][k] = out[3]
        f["setpoint.opening"][k] = setpoint_opening
        n["action.opening"][k] = cmd.opening
        n["action.speed"][k] = cmd.speed
        n["action.force"][k] = cmd.force
        n["action.sent"][k] = sent
        n["safety.clamped"][k] = cmd.clamped
        n["fsm.state"][k] = state_code
        n["arm.moving"][k] = int(arm_moving)
        t0, t1, t2, t3, t4, t5, t6 = stamps_ns
        f["timing.read_us"][k] = (t1 - t0) / 1e3
        f["timing.features_us"][k] = (t2 - t1) / 1e3
        f["timing.core_us"][k] = (t3 - t2) / 1e3
        f["timing.fsm_us"][k] = (t4 - t3) / 1e3
        f["timing.safety_us"][k] = (t5 - t4) / 1e3
        f["timing.write_us"][k] = (t6 - t5) / 1e3
        f["timing.compute_us"][k] = (t5 - t1) / 1e3
        if truth is not None:
            for name in self.sim_columns:
                f[name][k] = truth[name]
        self.n = k + 1

    def columns(self, start: int = 0, stop: int | None = None) -> dict[str, np.ndarray]:
        """Views of rows [start, stop) of every column (no copies)."""
        stop = self.n if stop is None else stop
        out: dict[str, np.ndarray] = {k: v[start:stop] for k, v in self.f64.items()}
        out.update({k: v[start:stop] for k, v in self.i64.items()})
        out["observation.tactile"] = self.tactile[start:stop]
        out["observation.pose"] = self.pose[start:stop]
        return out

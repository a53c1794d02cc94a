"""Rows of a run log: the standard columns from the device dataclasses, the ``sim.*`` columns
from simulator truth, and a column-wise buffer that turns rows into an Arrow table.

:func:`tick_row` builds the standard part from :mod:`agpt.hardware.base`'s dataclasses,
:func:`sim_row` the ``sim.*`` part; :class:`RowBuffer` is what the recorder flushes to disk and
what a simulator worker fills per trial.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
import numpy.typing as npt
import pyarrow as pa

from agpt.data.schema import (
    N_TACTILE,
    Column,
    Schema,
)
from agpt.hardware.base import GripperCommand, GripperState, Pose, TactileFrame

_ZERO_TACTILE = np.zeros(N_TACTILE, dtype=np.uint16)


class RecorderError(RuntimeError):
    """Misuse of a recorder (unknown column, missing required value, closed recorder)."""


def tick_row(
    *,
    frame: TactileFrame | None,
    state: GripperState,
    pose: Pose,
    command: GripperCommand,
    sent: bool,
    phase: str,
) -> dict[str, Any]:
    """The standard observation/action columns of one tick from the device dataclasses.

    ``command`` is what the device was last sent (``Gripper.command`` return value); ``sent``
    says whether it was written during this tick.
    """
    return {
        "observation.tactile": frame.counts if frame is not None else _ZERO_TACTILE,
        "observation.tactile_seq": frame.seq if frame is not None else -1,
        "observation.tactile_t_us": frame.t_us if frame is not None else -1,
        "observation.opening": state.opening,
        "observation.force": state.force,
        "observation.force_n": state.force_n,
        "observation.gripper_status": int(state.status),
        "observation.error_code": state.error_code,
        "observation.pose": pose.as_vector(),
        "action.opening": command.opening,
        "action.speed": command.speed,
        "action.force": command.force,
        "action.sent": sent,
        "phase": phase,
    }


def sim_row(truth: Any) -> dict[str, float]:
    """``sim.*`` columns from an :class:`agpt.sim.SimTruth` (typed loosely: no mujoco import)."""
    cols: dict[str, float] = dict(truth.as_columns())
    cols["sim.external_force_z_n"] = float(truth.external_force_n[2])
    return cols


def _column_array(col: Column, values: list[Any]) -> pa.Array:
    """One Arrow array from buffered Python / numpy values of one column."""
    t = col.arrow
    if pa.types.is_fixed_size_list(t):
        width = col.width
        flat = np.asarray(np.concatenate([np.asarray(v).reshape(-1) for v in values]))
        if flat.size != width * len(values):
            raise RecorderError(f"column {col.name!r}: every value must have {width} elements")
        vt = t.value_type
        return pa.FixedSizeListArray.from_arrays(pa.array(flat.astype(vt.to_pandas_dtype())), width)
    if pa.types.is_string(t):
        return pa.array([str(v) for v in values], type=t)
    if pa.types.is_boolean(t):
        return pa.array([bool(v) for v in values], type=t)
    arr = np.asarray(values, dtype=t.to_pandas_dtype())
    return pa.array(arr, type=t)


class RowBuffer:
    """Rows of one schema buffered column-wise in memory; ``take()`` turns them into a table.

    The recorder flushes one of these to disk; a simulator worker process fills one per trial
    and sends the table to the process that writes the dataset.
    """

    def __init__(self, schema: Schema, *, where: str = "<buffer>") -> None:
        self.schema = schema
        self.arrow_schema = schema.arrow()
        self.where = where
        self.columns: dict[str, list[Any]] = {c.name: [] for c in schema.columns}
        self.n = 0

    def append(self, row: Mapping[str, Any], auto: Mapping[str, Any]) -> None:
        """Buffer one row; ``auto`` supplies index values the row leaves out."""
        buf = self.columns
        for name in row:
            if name not in buf:
                raise RecorderError(
                    f"{self.where}: column {name!r} is not in the log schema; declare it with "
                    "Column(...) in extra_columns when opening the recorder"
                )
        done: list[str] = []
        for col in self.schema.columns:
            name = col.name
            if name in row:
                value = row[name]
            elif name in auto:
                value = auto[name]
            elif col.default is not None:
                value = col.default
            else:
                for d in done:  # undo the partial row so the columns stay rectangular
                    buf[d].pop()
                raise RecorderError(f"{self.where}: row misses required column {name!r}")
            buf[name].append(value)
            done.append(name)
        self.n += 1

    def take(self, arrow_schema: pa.Schema | None = None) -> pa.Table:
        """The buffered rows as a table (then empty). Only the first ``n`` values of each column
        count: ``n`` grows once a whole row is in, so a row cut short by a Ctrl-C landing inside
        :meth:`append` (KeyboardInterrupt is no RecorderError: nothing undoes it) is left out
        instead of making the columns ragged and losing every buffered row at close."""
        n = self.n
        arrays = [_column_array(c, self.columns[c.name][:n]) for c in self.schema.columns]
        for v in self.columns.values():
            v.clear()
        self.n = 0
        return pa.Table.from_arrays(arrays, schema=arrow_schema or self.arrow_schema)


def tactile_counts(frame: TactileFrame | None) -> npt.NDArray[np.uint16]:
    """The frame's counts, or zeros before the first frame (what the log stores)."""
    return frame.counts if frame is not None else _ZERO_TACTILE

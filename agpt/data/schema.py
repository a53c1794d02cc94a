"""The run-log schema: one row per 160 Hz tick, LeRobot-style column names (docs/data.md).

Every run -- a demonstration or a controller run, on the simulator or on hardware -- is written
with the same base columns (:data:`BASE_COLUMNS`). Callers add their own columns at open time
through :class:`Column` entries (``core.score``, ``timing.tick_us`` ...); free-form dictionaries
are refused so that every log describes itself: name, Arrow type, unit, meaning.

Type specs are short strings so that a schema can be written into ``meta.json`` and compared:
``int8 int16 int32 int64 uint16 float32 float64 bool string`` and fixed-size lists
``list<uint16>[32]`` / ``list<float64>[7]``.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt
import pyarrow as pa

from agpt.profiles import PAD_4X4

#: Bump when a column changes name, type or meaning; readers refuse other versions.
SCHEMA_VERSION = 1
#: Tick rate of every log (the tactile board's frame rate).
FPS = 160
#: Taxel order of ``observation.tactile`` (docs/architecture.md#units).
TACTILE_LAYOUT = (
    f"finger0 taxels 0..{PAD_4X4.taxels_per_pad - 1} row-major ({PAD_4X4.rows}x{PAD_4X4.cols}, "
    "rows top->bottom), then finger1"
)
POSE_LAYOUT = ("x", "y", "z", "qw", "qx", "qy", "qz")
N_TACTILE = PAD_4X4.n_taxels  # a log holds our pads' frames
N_POSE = 7

_SCALARS: dict[str, pa.DataType] = {
    "bool": pa.bool_(),
    "int8": pa.int8(),
    "int16": pa.int16(),
    "int32": pa.int32(),
    "int64": pa.int64(),
    "uint16": pa.uint16(),
    "float32": pa.float32(),
    "float64": pa.float64(),
    "string": pa.string(),
}
_LIST = re.compile(r"^list<(\w+)>\[(\d+)\]$")


def arrow_type(spec: str) -> pa.DataType:
    """The Arrow type for a type spec (see module doc); ValueError names the bad spec."""
    if spec in _SCALARS:
        return _SCALARS[spec]
    m = _LIST.match(spec)
    if m and m.group(1) in _SCALARS and m.group(1) != "string":
        return pa.list_(_SCALARS[m.group(1)], int(m.group(2)))
    allowed = ", ".join(_SCALARS) + ", list<T>[N]"
    raise ValueError(f"unknown column type {spec!r} (allowed: {allowed})")


@dataclass(frozen=True, slots=True)
class Column:
    """One log column: name (unit in the name where it has one), type spec, unit, meaning."""

    name: str
    type: str
    unit: str = ""
    description: str = ""
    #: Value written when a row does not give this column (None: the column is required).
    default: Any = None

    def __post_init__(self) -> None:
        arrow_type(self.type)  # validate early, at declaration
        if not re.fullmatch(r"[a-z][a-z0-9_]*(\.[a-z0-9_]+)*", self.name):
            raise ValueError(
                f"column name {self.name!r}: use lower-case dotted names like 'core.score'"
            )

    @property
    def arrow(self) -> pa.DataType:
        return arrow_type(self.type)

    @property
    def required(self) -> bool:
        return self.default is None

    @property
    def width(self) -> int:
        """Elements per row: 1 for scalars, N for ``list<T>[N]``."""
        m = _LIST.match(self.type)
        return int(m.group(2)) if m else 1

    def as_json(self) -> dict[str, Any]:
        d: dict[str, Any] = {"name": self.name, "type": self.type, "unit": self.unit}
        if self.description:
            d["description"] = self.description
        return d


def _c(name: str, type_: str, unit: str, description: str, default: Any = None) -> Column:
    return Column(name, type_, unit, description, default)


NAN = math.nan

#: Columns every log has, in this order.
BASE_COLUMNS: tuple[Column, ...] = (
    _c("episode_index", "int64", "", "episode number within the log (or dataset)"),
    _c("frame_index", "int64", "", "tick number within the episode, from 0"),
    _c("timestamp", "float64", "s", "seconds since the episode started"),
    _c("observation.tactile", f"list<uint16>[{N_TACTILE}]", "counts", TACTILE_LAYOUT),
    _c("observation.tactile_seq", "int32", "", "board sequence number, -1 = no frame yet", -1),
    _c("observation.tactile_t_us", "int64", "us", "board timestamp of the frame, -1 = none", -1),
    _c("observation.opening", "int16", "0..1000", "measured opening, 0 closed, 1000 open"),
    _c("observation.force", "int16", "0..1000", "measured grip force, device units"),
    _c("observation.force_n", "float32", "N", "measured grip force in newtons"),
    _c("observation.gripper_status", "int8", "", "GripperStatus code", 0),
    _c("observation.error_code", "int32", "", "device error code, 0 = none", 0),
    _c("observation.pose", f"list<float64>[{N_POSE}]", "m, quat", "x, y, z, qw, qx, qy, qz"),
    _c("action.opening", "int16", "0..1000", "opening set-point as actually sent"),
    _c("action.speed", "int16", "0..1000", "speed set-point as actually sent"),
    _c("action.force", "int16", "0..1000", "force limit as actually sent"),
    _c("action.sent", "bool", "", "a command was written this tick (else: previous one holds)"),
    _c("phase", "string", "", "demonstrator phase or controller FSM state"),
)

#: Mark kinds that cover ticks ``frame`` .. ``end_frame`` (agpt.demo.labels; a LeRobot export
#: writes them as a ``mark.*`` column over every tick of the span).
SPAN_MARKS = ("unstable", "takeover")

#: Labels known to demonstrators and the dataset builder (defaults = unknown).
LABEL_COLUMNS: tuple[Column, ...] = (
    _c("label.stable", "int8", "", "1 stable, 0 unstable (to drop), -1 unknown", -1),
    _c(
        "label.segment",
        "string",
        "",
        "grasp | drop | hold | adapt | takeover | '' (docs/data.md)",
        "",
    ),
    _c("label.target_opening", "int16", "0..1000", "opening of the stable hold, -1 unknown", -1),
    _c("label.dtheta", "float32", "0..1000", "expert correction: action - measured opening", NAN),
    _c(
        "label.dforce_n",
        "float32",
        "N",
        "expert's grip decision: its force set-point DFORCE_HORIZON_S ahead - the measured grip",
        NAN,
    ),
)
#: The horizon of ``label.dforce_n``: about a person's grip reaction to a slip (74 ms) plus the
#: time the grip takes to get there.
DFORCE_HORIZON_S = 0.25

#: Simulator truth (``SimTruth.as_columns()``): never a policy input.
SIM_COLUMNS: tuple[Column, ...] = tuple(
    _c(name, "float32", unit, "simulator truth", NAN)
    for name, unit in (
        ("sim.mass_g", "g"),
        ("sim.water_g", "g"),
        ("sim.slip_mm", "mm"),
        ("sim.slip_velocity_mm_s", "mm/s"),
        ("sim.slip_rotation_deg", "deg"),
        ("sim.normal_force_n.0", "N"),
        ("sim.normal_force_n.1", "N"),
        ("sim.load_force_n", "N"),
        ("sim.contact", "0/1"),
        ("sim.contact_lost", "0/1"),
        # Added after logs were first written: optional like every sim.* column (default NaN),
        # so older logs without it still read; a reader must treat a missing column as unknown.
        ("sim.on_table", "0/1"),
        ("sim.dropped", "0/1"),
        ("sim.crushed", "0/1"),
        ("sim.external_force_z_n", "N"),
        ("sim.unstable", "0/1"),  # latched: MuJoCo reset an unstable state (optional, NaN)
    )
)

_RESERVED_PREFIXES = ("observation.", "action.", "label.", "sim.")

#: How to read ``sim.crushed``: a flag raised this close before a drop, while the object is
#: already sliding out (it moved ``SLIP_OUT_MM`` in the fingers over the ``SLIP_OUT_S`` before
#: the flag), is the slip-out transient (the pad springs snap in as the object leaves, a force
#: spike), not a squeeze that crushed it. A flag on an object still at rest in the fingers is a
#: crush even when the drop follows: a wall pressed past its limit load carries less, and the
#: object slides out of the dent (the paperboard can's pours, dropped 0.07-0.11 s after the
#: flag: docs/evaluation.md). A flag raised after the drop is no crush of a held object.
CRUSH_AT_DROP_S = 0.25
#: ... the object's travel in the fingers that makes it "already sliding out" (mm) ...
SLIP_OUT_MM = 0.5
#: ... over this long before the flag (s).
SLIP_OUT_S = 0.1

_F64 = npt.NDArray[np.float64]


def is_slip_out_crush(t_s: _F64, slip_mm: _F64, k_crush: int, drop_t_s: float | None) -> bool:
    """Is the crush flag first raised at tick ``k_crush`` the slip-out transient, or raised
    after the drop (see ``CRUSH_AT_DROP_S``)? ``t_s`` and ``slip_mm`` (the object's travel in
    the fingers, truth) are per tick; ``drop_t_s``: when the object was dropped (None: never)."""
    t = float(t_s[k_crush])
    if drop_t_s is None or t < drop_t_s - CRUSH_AT_DROP_S:
        return False
    if t >= drop_t_s:
        return True
    k0 = int(np.searchsorted(t_s, t - SLIP_OUT_S))
    return bool(slip_mm[k_crush] - slip_mm[min(k0, k_crush)] >= SLIP_OUT_MM)


@dataclass(frozen=True, slots=True)
class Schema:
    """An ordered list of columns plus the version; build with :func:`make_schema`."""

    columns: tuple[Column, ...]
    version: int = SCHEMA_VERSION
    _index: dict[str, Column] = field(default_factory=dict, compare=False, repr=False)

    def __post_init__(self) -> None:
        seen: dict[str, Column] = {}
        for c in self.columns:
            if c.name in seen:
                raise ValueError(f"duplicate column {c.name!r} in schema")
            seen[c.name] = c
        self._index.update(seen)

    @property
    def names(self) -> list[str]:
        return [c.name for c in self.columns]

    def __contains__(self, name: object) -> bool:
        return name in self._index

    def __getitem__(self, name: str) -> Column:
        return self._index[name]

    def arrow(self, metadata: dict[str, str] | None = None) -> pa.Schema:
        md = {"agpt.schema_version": str(self.version)}
        md.update(metadata or {})
        return pa.schema(
            [pa.field(c.name, c.arrow, nullable=not c.required) for c in self.columns],
            metadata=md,
        )

    def as_json(self) -> list[dict[str, Any]]:
        return [c.as_json() for c in self.columns]


def make_schema(extra: Sequence[Column] = (), *, labels: bool = True, sim: bool = False) -> Schema:
    """Base columns, then labels, ``sim.*`` truth (simulator runs) and the caller's columns.

    Extra columns may not use the reserved prefixes unless they add a new name there (e.g. a
    controller's ``label.*`` is fine); a clash with a standard name is an error.
    """
    cols: list[Column] = list(BASE_COLUMNS)
    if labels:
        cols.extend(LABEL_COLUMNS)
    if sim:
        cols.extend(SIM_COLUMNS)
    return Schema(tuple(cols) + tuple(extra))


def required_names(schema_cols: Iterable[Column]) -> list[str]:
    return [c.name for c in schema_cols if c.required]


def is_reserved(name: str) -> bool:
    return name.startswith(_RESERVED_PREFIXES)

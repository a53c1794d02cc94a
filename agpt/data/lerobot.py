"""LeRobot datasets (``codebase_version`` "v3.0"): run-log episodes written in LeRobot's layout,
and a LeRobot dataset read back as a run log (docs/data.md#lerobot-datasets).

The layout and the field names are LeRobot's own (its ``LeRobotDatasetMetadata`` and
``LeRobotDataset`` read them; ``/work/shared``'s sample was written by its writer)::

    root/meta/info.json                           codebase_version, fps, features, chunking,
                                                  data_path, robot_type; ``agpt``: profiles,
                                                  calibration, the log columns
    root/meta/stats.json                          min max mean std count q01..q99 per feature
    root/meta/tasks.parquet                       task_index, indexed by the task string
    root/meta/episodes/chunk-000/file-000.parquet one row per episode: tasks, length, data file,
                                                  dataset_from/to_index, stats/*, agpt/*
    root/data/chunk-000/file-000.parquet          one row per tick: the features, then
                                                  timestamp frame_index episode_index index
                                                  task_index

Written with pyarrow and json only. Features (``FEATURES`` below): LeRobot's
``observation.state`` (opening, force [, arm height]), ``observation.tactile`` (the pads'
calibrated counts, pads x rows x cols) and ``action`` (the command as sent); beside them every
column of the log under its own name (``observation.tactile_counts`` holds the raw counts), the
marks as ``mark.<kind>`` columns and the labels as ``label.*``, so that reading an export gives
back the log's rows exactly. :func:`read_lerobot` reads an export, or a dataset recorded
elsewhere that has the features agpt needs, and refuses anything else with one line naming the
file and the field.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import re
import shutil
import time
import warnings
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

import agpt
from agpt.data.reader import LogSchemaError, RunLog
from agpt.data.schema import (
    BASE_COLUMNS,
    FPS,
    LABEL_COLUMNS,
    POSE_LAYOUT,
    SCHEMA_VERSION,
    SIM_COLUMNS,
    SPAN_MARKS,
    TACTILE_LAYOUT,
    Column,
    Schema,
    arrow_type,
)
from agpt.hardware.tactile import Calibration
from agpt.profiles import PAD_4X4, UNITS_MAX, PadProfile

#: The LeRobot format version this module writes and reads.
CODEBASE_VERSION = "v3.0"
INFO_PATH = "meta/info.json"
STATS_PATH = "meta/stats.json"
TASKS_PATH = "meta/tasks.parquet"
_CHUNK_FILE = "chunk-{chunk_index:03d}/file-{file_index:03d}"
#: info.json's ``data_path`` template (LeRobot's DEFAULT_DATA_PATH).
DATA_PATH = "data/" + _CHUNK_FILE + ".parquet"
EPISODES_PATH = "meta/episodes/" + _CHUNK_FILE + ".parquet"
#: LeRobot's defaults: files per chunk directory, and the size at which a data file is closed.
CHUNKS_SIZE = 1000
DATA_FILES_SIZE_IN_MB = 100
VIDEO_FILES_SIZE_IN_MB = 200
#: The per-tick fields LeRobot adds to every dataset, in its order.
DEFAULT_FEATURES = ("timestamp", "frame_index", "episode_index", "index", "task_index")
#: The first ticks of an episode calibrate its pads, unloaded (agpt-train and the controller do
#: the same): ``observation.tactile`` = max(0, (counts - offset) * gain).
CALIBRATION_TICKS = 16
#: LeRobot's quantiles in stats.json.
QUANTILES = (0.01, 0.10, 0.50, 0.90, 0.99)
_Q_KEYS = tuple(f"q{round(q * 100):02d}" for q in QUANTILES)

STATE = "observation.state"
TACTILE = "observation.tactile"
ACTION = "action"
#: The raw ADC counts (the log's ``observation.tactile``), pads x rows x cols.
TACTILE_COUNTS = "observation.tactile_counts"
#: The log's clock (float64; LeRobot's ``timestamp`` is float32).
TIMESTAMP_S = "timestamp_s"
#: One bool column per mark kind: true on the mark's tick (an ``unstable`` mark: its ticks).
MARK_PREFIX = "mark."
STATE_NAMES = ("opening", "force")
ARM_Z = "arm_z_m"
ACTION_NAMES = ("opening", "speed", "force")
TACTILE_AXES = ("pad", "row", "column")
POSE_NAMES = tuple(f"{n}_m" if n in "xyz" else n for n in POSE_LAYOUT)
#: Per-episode metadata agpt adds to meta/episodes (LeRobot's readers keep extra columns).
EP_OBJECT = "agpt/object"
EP_MARKS = "agpt/marks"  # JSON: [{"kind", "frame", "source", ["end_frame"], ["note"]}, ...]
EP_MAX_FORCE = "agpt/max_force_n"
EP_INFO = "agpt/info"  # JSON: the episode's entry of the log's meta.json (source log, trial ...)

F64 = npt.NDArray[np.float64]
_LIST = re.compile(r"^list<(\w+)>\[(\d+)\]$")


class LeRobotFormatError(LogSchemaError):
    """A LeRobot dataset agpt cannot read; the message names the file and the field."""


def is_lerobot_root(path: str | os.PathLike[str]) -> bool:
    """Is ``path`` the root of a LeRobot dataset (it has ``meta/info.json``)?"""
    return (Path(path) / INFO_PATH).is_file()


def pad_shape(pad: PadProfile = PAD_4X4) -> tuple[int, int, int]:
    """``observation.tactile``'s shape for a pad profile: pads x rows x cols."""
    return (pad.pads, pad.rows, pad.cols)


# -- features -----------------------------------------------------------------------------------
def _spec_scalar(spec: str) -> tuple[str, tuple[int, ...]]:
    m = _LIST.match(spec)
    return (m.group(1), (int(m.group(2)),)) if m else (spec, (1,))


def _feature(dtype: str, shape: Sequence[int], names: Sequence[str] | None) -> dict[str, Any]:
    return {"dtype": dtype, "shape": list(shape), "names": list(names) if names else None}


def export_features(
    columns: Sequence[Column], mark_kinds: Sequence[str], *, arm_height: bool, pad: PadProfile
) -> dict[str, dict[str, Any]]:
    """info.json's ``features`` for logs of ``columns``: LeRobot's three, then every log column
    under its own name, the mark columns, then LeRobot's per-tick fields."""
    shape = pad_shape(pad)
    feats: dict[str, dict[str, Any]] = {
        STATE: _feature(
            "float32", [2 + arm_height], [*STATE_NAMES, *([ARM_Z] if arm_height else [])]
        ),
        TACTILE: _feature("float32", shape, TACTILE_AXES),
        ACTION: _feature("float32", [3], ACTION_NAMES),
        TACTILE_COUNTS: _feature("uint16", shape, TACTILE_AXES),
    }
    for c in columns:
        if c.name in ("episode_index", "frame_index", "observation.tactile"):
            continue
        if c.name == "timestamp":
            feats[TIMESTAMP_S] = _feature("float64", [1], None)
            continue
        dtype, shp = _spec_scalar(c.type)
        names = POSE_NAMES if c.name == "observation.pose" else None
        feats[c.name] = _feature(dtype, shp, names)
    for kind in mark_kinds:
        feats[MARK_PREFIX + kind] = _feature("bool", [1], None)
    feats["timestamp"] = _feature("float32", [1], None)
    for name in DEFAULT_FEATURES[1:]:
        feats[name] = _feature("int64", [1], None)
    return feats


def _arrow_of(ft: Mapping[str, Any]) -> pa.DataType:
    scalar = arrow_type(ft["dtype"])
    shape = list(ft["shape"])
    if shape == [1]:
        return scalar
    if len(shape) == 1:
        return pa.list_(scalar, shape[0])
    t = scalar
    for _ in shape:
        t = pa.list_(t)
    return t


def _hf_feature(ft: Mapping[str, Any]) -> dict[str, Any]:
    """The feature as the ``datasets`` library describes it in a Parquet file's metadata."""
    shape = list(ft["shape"])
    value = {"dtype": ft["dtype"], "_type": "Value"}
    if shape == [1]:
        return value
    if len(shape) == 1:
        return {"feature": value, "length": shape[0], "_type": "List"}
    return {"shape": shape, "dtype": ft["dtype"], "_type": f"Array{len(shape)}D"}


def _data_schema(features: Mapping[str, Mapping[str, Any]]) -> pa.Schema:
    hf = {"info": {"features": {k: _hf_feature(v) for k, v in features.items()}}}
    return pa.schema(
        [pa.field(k, _arrow_of(v)) for k, v in features.items()],
        metadata={"huggingface": json.dumps(hf)},
    )


def _nested(values: npt.NDArray[Any], shape: Sequence[int], scalar: pa.DataType) -> pa.Array:
    """Rows of ``values`` [n, *shape] as nested lists (LeRobot's ArrayND storage)."""
    arr: pa.Array = pa.array(np.ascontiguousarray(values).ravel(), type=scalar)
    n = values.shape[0]
    for depth in range(len(shape) - 1, -1, -1):
        count = n * int(np.prod(shape[:depth], dtype=np.int64))
        offsets = pa.array(np.arange(count + 1, dtype=np.int32) * shape[depth], type=pa.int32())
        arr = pa.ListArray.from_arrays(offsets, arr)
    return arr


def _unnest(arr: pa.Array, shape: Sequence[int], where: str) -> npt.NDArray[Any]:
    """Nested or fixed-size lists [n, *shape] to an array; a row of another shape is refused."""
    if isinstance(arr.type, pa.ExtensionType):  # datasets' ArrayND once `datasets` is imported
        arr = arr.storage
    n = len(arr)
    for depth, size in enumerate(shape):
        if not (pa.types.is_list(arr.type) or pa.types.is_fixed_size_list(arr.type)):
            raise LeRobotFormatError(
                f"{where}: values have {depth} dimension(s), expected shape {list(shape)}"
            )
        if arr.null_count:
            raise LeRobotFormatError(f"{where}: missing values (null)")
        lengths = pc.list_value_length(arr).to_numpy(zero_copy_only=False)
        bad = np.flatnonzero(lengths != size)
        if bad.size:
            raise LeRobotFormatError(
                f"{where}: dimension {depth} has length {int(lengths[bad[0]])}, expected shape "
                f"{list(shape)}"
            )
        arr = arr.flatten()
    return np.asarray(arr.to_numpy(zero_copy_only=False)).reshape(n, *shape)


# -- statistics ---------------------------------------------------------------------------------
def feature_stats(values: npt.NDArray[Any]) -> dict[str, npt.NDArray[Any]]:
    """LeRobot's per-feature statistics of ``values`` [n, *shape]: reduced over every axis but
    the last (as its ``compute_episode_stats``), count = n; quantiles exact (LeRobot's writer
    estimates them from histograms). NaN is left out; a column of NaN gives NaN."""
    n = values.shape[0]
    flat = values.reshape(n, 1) if values.ndim == 1 else values.reshape(-1, values.shape[-1])
    x = flat.astype(np.float64)
    integer = np.issubdtype(values.dtype, np.integer)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        lo, hi = np.nanmin(x, axis=0), np.nanmax(x, axis=0)
        out: dict[str, npt.NDArray[Any]] = {
            "min": lo.astype(np.int64) if integer else lo,
            "max": hi.astype(np.int64) if integer else hi,
            "mean": np.nanmean(x, axis=0),
            "std": np.nanstd(x, axis=0),
            "count": np.array([n], dtype=np.int64),
        }
        qs = np.nanquantile(x, QUANTILES, axis=0)
    for key, q in zip(_Q_KEYS, qs, strict=True):
        out[key] = q
    return out


def aggregate_stats(stats: Sequence[Mapping[str, npt.NDArray[Any]]]) -> dict[str, Any]:
    """Episodes' statistics of one feature combined as LeRobot's ``aggregate_feature_stats``
    does: min of mins, count-weighted mean and variance, count-weighted quantiles."""
    counts = np.array([float(s["count"][0]) for s in stats])
    total = counts.sum()
    w = counts[:, None]
    means = np.stack([s["mean"] for s in stats])
    var = np.stack([s["std"] ** 2 for s in stats])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        mean = (means * w).sum(0) / total
        std = np.sqrt(((var + (means - mean) ** 2) * w).sum(0) / total)
        out: dict[str, Any] = {
            "min": np.nanmin(np.stack([s["min"] for s in stats]), axis=0),
            "max": np.nanmax(np.stack([s["max"] for s in stats]), axis=0),
            "mean": mean,
            "std": std,
            "count": np.array([int(total)]),
        }
    for key in _Q_KEYS:
        out[key] = (np.stack([s[key] for s in stats]) * w).sum(0) / total
    return out


def _json_list(a: npt.NDArray[Any]) -> list[Any]:
    return [None if isinstance(v, float) and not math.isfinite(v) else v for v in a.tolist()]


# -- writing ------------------------------------------------------------------------------------
@dataclass(slots=True)
class ExportEpisode:
    """One episode for :class:`LeRobotWriter`: rows of the log (frames 0..n-1, the writer's
    ``columns``), its task string, marks (as in meta.json), max_force_n (NaN: unknown) and the
    rest of its meta.json entry."""

    table: pa.Table
    task: str
    object_name: str
    marks: list[dict[str, Any]]
    max_force_n: float
    info: dict[str, Any] = field(default_factory=dict)
    where: str = "episode"


class LeRobotWriter:
    """Writes episodes into a new LeRobot v3.0 dataset at ``root``.

    Everything goes to a hidden directory next to ``root`` and is moved into place by
    :meth:`finish`; an error (or :meth:`abort`) leaves ``root`` as it was. ``columns``: the log
    columns every episode carries (in order); ``agpt_info``: what info.json's ``agpt`` block
    says beyond the columns and the calibration (profiles, inputs)."""

    def __init__(
        self,
        root: str | os.PathLike[str],
        columns: Sequence[Column],
        *,
        mark_kinds: Sequence[str],
        arm_height: bool,
        robot_type: str | None,
        agpt_info: Mapping[str, Any],
        pad: PadProfile = PAD_4X4,
        overwrite: bool = False,
    ) -> None:
        self.root = Path(root)
        if self.root.exists() and (not self.root.is_dir() or any(self.root.iterdir())):
            if not is_lerobot_root(self.root):
                raise LeRobotFormatError(
                    f"{self.root}: exists and is not a LeRobot dataset (not replacing it)"
                )
            if not overwrite:
                raise LeRobotFormatError(
                    f"{self.root}: already holds a LeRobot dataset (pass --overwrite to replace it)"
                )
        self.columns = list(columns)
        names = [c.name for c in self.columns]
        missing = [c.name for c in BASE_COLUMNS if c.name not in names]
        if missing:
            raise ValueError(f"the columns lack the base columns {missing}")
        self.mark_kinds = list(mark_kinds)
        self.arm_height = arm_height
        self.pad = pad
        self.robot_type = robot_type
        self.agpt_info = dict(agpt_info)
        self.features = export_features(
            self.columns, self.mark_kinds, arm_height=arm_height, pad=pad
        )
        self.schema = _data_schema(self.features)
        self.root.parent.mkdir(parents=True, exist_ok=True)
        self.stage = self.root.parent / f".{self.root.name}.partial-{os.getpid()}-{time.time_ns()}"
        self.stage.mkdir()
        self._writer: pq.ParquetWriter | None = None
        self._chunk, self._file, self._file_bytes = 0, 0, 0
        self._tasks: dict[str, int] = {}
        self._episodes: list[dict[str, Any]] = []
        self._stats: list[dict[str, dict[str, npt.NDArray[Any]]]] = []
        self._calibration: list[dict[str, Any]] = []
        self._frames = 0
        self._closed = False

    def __enter__(self) -> LeRobotWriter:
        return self

    def __exit__(self, exc_type: object, *rest: object) -> None:
        if exc_type is not None:
            self.abort()

    def add_episode(self, ep: ExportEpisode) -> None:
        """Convert one episode to LeRobot's columns and append it to the data file."""
        t = ep.table
        n = t.num_rows
        e = len(self._episodes)
        if n == 0:
            raise LeRobotFormatError(f"{ep.where}: no rows")
        counts = _unnest(
            t.column("observation.tactile").combine_chunks(), [self.pad.n_taxels], ep.where
        )
        counts = counts.reshape(n, *pad_shape(self.pad))
        try:
            cal = Calibration.fit(
                counts[:CALIBRATION_TICKS].reshape(-1, self.pad.n_taxels)[:CALIBRATION_TICKS],
                full_scale_counts=self.pad.adc_max_counts,
                min_frames=CALIBRATION_TICKS,
            )
        except ValueError as exc:
            raise LeRobotFormatError(
                f"{ep.where}: tactile calibration failed (the first {CALIBRATION_TICKS} ticks "
                f"calibrate the pads, unloaded): {exc}"
            ) from exc
        flat = counts.reshape(n, self.pad.n_taxels)
        calibrated = cal.apply(flat).astype(np.float32).reshape(counts.shape)

        def num(name: str) -> F64:
            return np.asarray(t.column(name).to_numpy(zero_copy_only=False), dtype=np.float64)

        state = [num("observation.opening"), num("observation.force")]
        if self.arm_height:
            pose = _unnest(t.column("observation.pose").combine_chunks(), [7], ep.where)
            state.append(pose[:, 2].astype(np.float64))
        action = [num("action.opening"), num("action.speed"), num("action.force")]
        cols: dict[str, pa.Array] = {
            STATE: pa.FixedSizeListArray.from_arrays(
                pa.array(np.stack(state, axis=1).astype(np.float32).ravel()), len(state)
            ),
            TACTILE: _nested(calibrated, pad_shape(self.pad), pa.float32()),
            ACTION: pa.FixedSizeListArray.from_arrays(
                pa.array(np.stack(action, axis=1).astype(np.float32).ravel()), 3
            ),
            TACTILE_COUNTS: _nested(counts.astype(np.uint16), pad_shape(self.pad), pa.uint16()),
        }
        for c in self.columns:
            if c.name in ("episode_index", "frame_index", "observation.tactile"):
                continue
            name = TIMESTAMP_S if c.name == "timestamp" else c.name
            cols[name] = t.column(c.name).combine_chunks().cast(self.schema.field(name).type)
        flags = {kind: np.zeros(n, dtype=bool) for kind in self.mark_kinds}
        for m in ep.marks:
            kind, a = str(m["kind"]), int(m["frame"])
            b = int(m.get("end_frame", a) if m.get("end_frame") is not None else a)
            if kind not in flags or not (0 <= a <= b < n):
                raise LeRobotFormatError(f"{ep.where}: mark {m!r} outside the episode's {n} ticks")
            flags[kind][a : b + 1] = True
        for kind, v in flags.items():
            cols[MARK_PREFIX + kind] = pa.array(v)
        task_index = self._tasks.setdefault(ep.task, len(self._tasks))
        cols["timestamp"] = pa.array(num("timestamp").astype(np.float32))
        cols["frame_index"] = pa.array(np.arange(n, dtype=np.int64))
        cols["episode_index"] = pa.array(np.full(n, e, dtype=np.int64))
        cols["index"] = pa.array(np.arange(self._frames, self._frames + n, dtype=np.int64))
        cols["task_index"] = pa.array(np.full(n, task_index, dtype=np.int64))
        table = pa.Table.from_arrays([cols[k] for k in self.features], schema=self.schema)
        stats = {
            k: feature_stats(self._values(table, k))
            for k, ft in self.features.items()
            if ft["dtype"] != "string"
        }
        self._write(table)
        row: dict[str, Any] = {
            "episode_index": e,
            "tasks": [ep.task],
            "length": n,
            "data/chunk_index": self._chunk,
            "data/file_index": self._file,
            "dataset_from_index": self._frames,
            "dataset_to_index": self._frames + n,
            EP_OBJECT: ep.object_name,
            EP_MARKS: json.dumps(ep.marks),
            EP_MAX_FORCE: float(ep.max_force_n),
            EP_INFO: json.dumps(ep.info, default=str),
        }
        self._episodes.append(row)
        self._stats.append(stats)
        self._calibration.append(
            {
                "episode_index": e,
                "offset_counts": np.round(cal.offset_counts, 3).tolist(),
                "gain": np.round(cal.gain, 6).tolist(),
                "noise_counts": np.round(cal.noise_counts, 3).tolist(),
            }
        )
        self._frames += n

    def _values(self, table: pa.Table, name: str) -> npt.NDArray[Any]:
        ft = self.features[name]
        arr = table.column(name).combine_chunks()
        if list(ft["shape"]) == [1]:
            return np.asarray(arr.to_numpy(zero_copy_only=False))
        return _unnest(arr, ft["shape"], name)

    def _write(self, table: pa.Table) -> None:
        limit = DATA_FILES_SIZE_IN_MB * 1024**2
        if self._writer is not None and self._file_bytes + table.nbytes >= limit:
            self._writer.close()
            self._writer = None
            self._file += 1
            if self._file == CHUNKS_SIZE:
                self._chunk, self._file = self._chunk + 1, 0
        if self._writer is None:
            path = self.stage / DATA_PATH.format(chunk_index=self._chunk, file_index=self._file)
            path.parent.mkdir(parents=True, exist_ok=True)
            self._writer = pq.ParquetWriter(path, self.schema, compression="snappy")
            self._file_bytes = 0
        self._writer.write_table(table)
        self._file_bytes += table.nbytes

    def finish(self) -> dict[str, Any]:
        """Write the metadata and move the dataset into place; returns info.json."""
        try:
            if not self._episodes:
                raise LeRobotFormatError(f"{self.root}: no episodes to write")
            if self._writer is not None:
                self._writer.close()
                self._writer = None
            self._write_episodes()
            self._write_tasks()
            stats = {
                k: {
                    s: _json_list(np.asarray(v))
                    for s, v in aggregate_stats([e[k] for e in self._stats]).items()
                }
                for k in self._stats[0]
            }
            (self.stage / STATS_PATH).write_text(
                json.dumps(stats, indent=4) + "\n", encoding="utf-8"
            )
            info = self._info()
            (self.stage / INFO_PATH).write_text(info_json(info), encoding="utf-8")
            old = self.root.parent / f"{self.stage.name}.old"
            if self.root.exists():
                os.replace(self.root, old)
            os.replace(self.stage, self.root)
            shutil.rmtree(old, ignore_errors=True)
        except BaseException:
            self.abort()
            raise
        self._closed = True
        return info

    def abort(self) -> None:
        """Drop what was written; ``root`` keeps what it had."""
        if self._closed:
            return
        self._closed = True
        if self._writer is not None:
            with contextlib.suppress(Exception):  # the staging directory goes anyway
                self._writer.close()
        shutil.rmtree(self.stage, ignore_errors=True)

    def _write_episodes(self) -> None:
        rows = self._episodes
        cols: dict[str, pa.Array] = {}
        for k in rows[0]:
            if k == "tasks":
                cols[k] = pa.array([r[k] for r in rows], type=pa.list_(pa.string()))
            else:
                cols[k] = pa.array([r[k] for r in rows])
        for name in self._stats[0]:
            for stat in self._stats[0][name]:
                vals = [np.asarray(s[name][stat]).tolist() for s in self._stats]
                integer = stat == "count" or (
                    stat in ("min", "max")
                    and np.issubdtype(np.asarray(self._stats[0][name][stat]).dtype, np.integer)
                )
                cols[f"stats/{name}/{stat}"] = pa.array(
                    vals, type=pa.list_(pa.int64() if integer else pa.float64())
                )
        cols["meta/episodes/chunk_index"] = pa.array([0] * len(rows), type=pa.int64())
        cols["meta/episodes/file_index"] = pa.array([0] * len(rows), type=pa.int64())
        path = self.stage / EPISODES_PATH.format(chunk_index=0, file_index=0)
        path.parent.mkdir(parents=True, exist_ok=True)
        pq.write_table(pa.table(cols), path, compression="snappy")

    def _write_tasks(self) -> None:
        # As pandas writes a DataFrame indexed by the task string (LeRobot reads it with pandas).
        tasks = sorted(self._tasks, key=self._tasks.__getitem__)
        pandas_md = {
            "index_columns": ["__index_level_0__"],
            "column_indexes": [
                {
                    "name": None,
                    "field_name": None,
                    "pandas_type": "unicode",
                    "numpy_type": "object",
                    "metadata": {"encoding": "UTF-8"},
                }
            ],
            "columns": [
                {
                    "name": "task_index",
                    "field_name": "task_index",
                    "pandas_type": "int64",
                    "numpy_type": "int64",
                    "metadata": None,
                },
                {
                    "name": None,
                    "field_name": "__index_level_0__",
                    "pandas_type": "unicode",
                    "numpy_type": "object",
                    "metadata": None,
                },
            ],
            "creator": {"library": "pyarrow", "version": pa.__version__},
            "pandas_version": "2.2.3",
        }
        schema = pa.schema(
            [pa.field("task_index", pa.int64()), pa.field("__index_level_0__", pa.string())],
            metadata={"pandas": json.dumps(pandas_md)},
        )
        table = pa.table(
            [pa.array([self._tasks[t] for t in tasks], pa.int64()), pa.array(tasks, pa.string())],
            schema=schema,
        )
        pq.write_table(table, self.stage / TASKS_PATH, compression="snappy")

    def _info(self) -> dict[str, Any]:
        n = len(self._episodes)
        return {
            "codebase_version": CODEBASE_VERSION,
            "robot_type": self.robot_type,
            "total_episodes": n,
            "total_frames": self._frames,
            "total_tasks": len(self._tasks),
            "chunks_size": CHUNKS_SIZE,
            "data_files_size_in_mb": DATA_FILES_SIZE_IN_MB,
            "video_files_size_in_mb": VIDEO_FILES_SIZE_IN_MB,
            "fps": FPS,
            "splits": {"train": f"0:{n}"},
            "data_path": DATA_PATH,
            "video_path": None,
            "features": self.features,
            "agpt": {
                "schema_version": SCHEMA_VERSION,
                "software_version": agpt.__version__,
                **self.agpt_info,
                "pad": {
                    "name": self.pad.name,
                    "pads": self.pad.pads,
                    "rows": self.pad.rows,
                    "cols": self.pad.cols,
                    "pitch_mm": self.pad.pitch_mm,
                    "adc_max_counts": self.pad.adc_max_counts,
                    "taxel_order": TACTILE_LAYOUT,
                },
                "calibration": {
                    "rule": (
                        f"{TACTILE} = max(0, ({TACTILE_COUNTS} - offset_counts) * gain), per "
                        f"episode from its first {CALIBRATION_TICKS} ticks, pads unloaded "
                        "(offset: their mean; gain: the smallest ADC headroom over each "
                        "taxel's); taxels in the order of taxel_order"
                    ),
                    "ticks": CALIBRATION_TICKS,
                    "episodes": self._calibration,
                },
                "features": {
                    STATE: "observation.opening, observation.force (device units 0..1000)"
                    + (", the arm's height (observation.pose z, m)" if self.arm_height else ""),
                    TACTILE: "calibrated counts (see calibration), pad x row x column",
                    TACTILE_COUNTS: "raw 12-bit ADC counts, pad x row x column",
                    ACTION: "action.opening, action.speed, action.force: the command as sent",
                    TIMESTAMP_S: "seconds since the episode started (the log's clock, float64)",
                    MARK_PREFIX + "*": "true on the tick of a mark of that kind (docs/data.md)",
                },
                "columns": [c.as_json() for c in self.columns],
            },
        }


def info_json(info: Mapping[str, Any]) -> str:
    """info.json's text: indented as LeRobot writes it, each episode's calibration on a line."""
    agpt_block = dict(info.get("agpt", {}))
    cal = dict(agpt_block.get("calibration", {}))
    lines = [json.dumps(e) for e in cal.get("episodes", [])]
    tokens = [f"@calibration-{k}@" for k in range(len(lines))]
    cal["episodes"] = tokens
    agpt_block["calibration"] = cal
    text = json.dumps({**info, "agpt": agpt_block}, indent=4)
    for token, line in zip(tokens, lines, strict=True):
        text = text.replace(json.dumps(token), line, 1)
    return text + "\n"


# -- reading ------------------------------------------------------------------------------------
def _load_json(path: Path) -> dict[str, Any]:
    try:
        d = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as exc:
        raise LeRobotFormatError(f"{path}: cannot read: {exc}") from exc
    if not isinstance(d, dict):
        raise LeRobotFormatError(f"{path}: not a JSON object")
    return d


def _read_parquets(files: Sequence[Path]) -> pa.Table:
    tables = []
    for f in files:
        try:
            tables.append(pq.read_table(f))
        except (OSError, pa.ArrowInvalid) as exc:
            raise LeRobotFormatError(f"{f}: not a readable Parquet file: {exc}") from exc
    try:
        return pa.concat_tables(tables, promote_options="permissive")
    except (pa.ArrowInvalid, pa.ArrowTypeError) as exc:
        raise LeRobotFormatError(
            f"{files[0].parent}: files disagree on the columns: {exc}"
        ) from exc


def _task_strings(path: Path) -> dict[int, str]:
    if not path.is_file():
        raise LeRobotFormatError(f"{path}: missing (the task strings)")
    table = _read_parquets([path])
    md = table.schema.metadata or {}
    name = "task"
    if b"pandas" in md:
        idx = json.loads(md[b"pandas"]).get("index_columns", [])
        if idx and isinstance(idx[0], str):
            name = idx[0]
    if name not in table.column_names or "task_index" not in table.column_names:
        raise LeRobotFormatError(f"{path}: no task_index or task string column")
    return {
        int(i): str(s)
        for i, s in zip(
            table.column("task_index").to_pylist(), table.column(name).to_pylist(), strict=True
        )
    }


def _check_features(info: Mapping[str, Any], info_path: Path, pad: PadProfile) -> dict[str, Any]:
    version = info.get("codebase_version")
    if version != CODEBASE_VERSION:
        raise LeRobotFormatError(
            f"{info_path}: codebase_version {version!r}, expected {CODEBASE_VERSION!r} (convert "
            "it with LeRobot's convert_dataset_v21_to_v30 first)"
        )
    if info.get("fps") != FPS:
        raise LeRobotFormatError(
            f"{info_path}: fps {info.get('fps')!r}, expected {FPS} (agpt's tick rate: one row per "
            "tactile frame)"
        )
    feats = info.get("features")
    if not isinstance(feats, dict):
        raise LeRobotFormatError(f"{info_path}: no 'features'")
    need = {
        TACTILE: "the pads' counts, pads x rows x cols",
        STATE: f"names {list(STATE_NAMES)} at least",
        ACTION: f"names {list(ACTION_NAMES)}",
        **{k: "LeRobot's per-tick field" for k in DEFAULT_FEATURES},
    }
    for name, what in need.items():
        if name not in feats:
            raise LeRobotFormatError(f"{info_path}: features: no {name!r} ({what})")
        ft = feats[name]
        if not isinstance(ft, dict) or "dtype" not in ft or "shape" not in ft:
            raise LeRobotFormatError(f"{info_path}: features.{name}: no dtype or shape")
    shape = list(feats[TACTILE]["shape"])
    if shape != list(pad_shape(pad)):
        raise LeRobotFormatError(
            f"{info_path}: features.{TACTILE}.shape {shape}, expected {list(pad_shape(pad))} (the "
            f"pad profile {pad.name!r}: {pad.pads} pads of {pad.rows} x {pad.cols} taxels)"
        )
    if TACTILE_COUNTS in feats and list(feats[TACTILE_COUNTS]["shape"]) != shape:
        raise LeRobotFormatError(
            f"{info_path}: features.{TACTILE_COUNTS}.shape {list(feats[TACTILE_COUNTS]['shape'])}, "
            f"expected {shape}"
        )
    for name, want in ((STATE, STATE_NAMES), (ACTION, ACTION_NAMES)):
        names = feats[name].get("names") or []
        if isinstance(names, dict):  # older LeRobot: {"motors": [...]}
            names = next(iter(names.values()), [])
        lacking = [w for w in want if w not in names]
        if lacking:
            raise LeRobotFormatError(
                f"{info_path}: features.{name}.names {names!r} lack {lacking} (agpt reads the "
                "gripper's channels by name)"
            )
    for name, ft in feats.items():
        if ft.get("dtype") in ("video", "image"):
            continue
        if "/" in name:
            raise LeRobotFormatError(f"{info_path}: features: {name!r}: '/' in a feature name")
    return feats


def _episodes_table(root: Path) -> tuple[pa.Table, list[Path]]:
    files = sorted((root / "meta" / "episodes").glob("*/*.parquet"))
    if not files:
        raise LeRobotFormatError(f"{root / 'meta' / 'episodes'}: no episode metadata files")
    table = _read_parquets(files)
    for name in ("episode_index", "length", "dataset_from_index", "dataset_to_index"):
        if name not in table.column_names:
            raise LeRobotFormatError(f"{files[0]}: no column {name!r}")
    return table, files


def _channel(data: pa.Table, feats: Mapping[str, Any], feature: str, name: str, where: str) -> F64:
    ft = feats[feature]
    names = ft.get("names") or []
    if isinstance(names, dict):
        names = next(iter(names.values()), [])
    arr = _unnest(data.column(feature).combine_chunks(), list(ft["shape"]), where)
    return np.asarray(arr[:, list(names).index(name)], dtype=np.float64)


def _device_units(v: F64, what: str, where: str) -> npt.NDArray[np.int16]:
    bad = np.flatnonzero(~np.isfinite(v) | (v < 0) | (v > UNITS_MAX))
    if bad.size:
        raise LeRobotFormatError(
            f"{where}: {what} = {v[bad[0]]!r} at frame {int(bad[0])}, outside 0..{UNITS_MAX} "
            "(device units)"
        )
    return np.round(v).astype(np.int16)


def read_lerobot(root: str | os.PathLike[str], *, pad: PadProfile = PAD_4X4) -> RunLog:
    """A LeRobot v3.0 dataset as a run log: ``meta`` as a log's meta.json (episodes with their
    object, marks and max_force_n where the dataset has them), ``table`` with the base columns,
    the labels, and every further column the dataset carries that a log can hold.

    An agpt export reads back exactly; a dataset recorded elsewhere needs ``observation.tactile``
    (pads x rows x cols), ``observation.state`` with ``opening`` and ``force`` and ``action``
    with ``opening``, ``speed`` and ``force`` (device units); what it lacks is filled in
    (docs/data.md). Errors (:class:`LeRobotFormatError`) name the file and the field."""
    root = Path(root)
    info_path = root / INFO_PATH
    if not info_path.is_file():
        raise LeRobotFormatError(f"{root}: not a LeRobot dataset (no {INFO_PATH})")
    info = _load_json(info_path)
    feats = _check_features(info, info_path, pad)
    agpt_info = info.get("agpt") if isinstance(info.get("agpt"), dict) else {}
    assert isinstance(agpt_info, dict)
    tasks = _task_strings(root / TASKS_PATH)
    eps, ep_files = _episodes_table(root)
    ep_index = eps.column("episode_index").to_pylist()
    for k, e in enumerate(ep_index):
        if e != k:
            raise LeRobotFormatError(
                f"{ep_files[0]}: episode_index: {e} in row {k}, expected {k} (episodes 0..N-1 "
                "in order)"
            )
    total = info.get("total_episodes")
    if total != len(ep_index):
        raise LeRobotFormatError(
            f"{info_path}: total_episodes {total!r}, but meta/episodes lists {len(ep_index)}"
        )
    data_files = sorted((root / "data").glob("*/*.parquet"))
    if not data_files:
        raise LeRobotFormatError(f"{root / 'data'}: no data files ({info.get('data_path')})")
    data = _read_parquets(data_files)
    where_data = str(data_files[0]) if len(data_files) == 1 else f"{root / 'data'}"
    for name, ft in feats.items():
        if ft.get("dtype") == "video":
            continue
        if name not in data.column_names:
            raise LeRobotFormatError(
                f"{where_data}: no column {name!r} (a feature in {info_path.name})"
            )
    if info.get("total_frames") != data.num_rows:
        raise LeRobotFormatError(
            f"{info_path}: total_frames {info.get('total_frames')!r}, but the data files hold "
            f"{data.num_rows} rows"
        )
    ep = data.column("episode_index").to_numpy()
    fr = data.column("frame_index").to_numpy()
    gidx = data.column("index").to_numpy()
    order = np.flatnonzero(np.diff(ep) < 0)
    if order.size:
        k = int(order[0]) + 1
        raise LeRobotFormatError(
            f"{where_data}: episode_index: episode {int(ep[k])} at row {k} follows episode "
            f"{int(ep[k - 1])} (episodes in ascending order, each one's rows together)"
        )
    lengths = eps.column("length").to_pylist()
    froms = eps.column("dataset_from_index").to_pylist()
    tos = eps.column("dataset_to_index").to_pylist()
    starts = np.searchsorted(ep, np.arange(len(ep_index)), side="left")
    ends = np.searchsorted(ep, np.arange(len(ep_index)), side="right")
    if ends[-1] != len(ep) or (len(ep) and ep[-1] >= len(ep_index)):
        raise LeRobotFormatError(
            f"{where_data}: episode_index: episode {int(ep[-1])} is not in meta/episodes"
        )
    for e in range(len(ep_index)):
        a, b = int(starts[e]), int(ends[e])
        where = f"{root}: episode {e}"
        if b - a != lengths[e]:
            raise LeRobotFormatError(
                f"{where}: {b - a} rows in the data, meta/episodes length {lengths[e]}"
            )
        if not np.array_equal(fr[a:b], np.arange(b - a)):
            raise LeRobotFormatError(
                f"{where}: frame_index is not 0..{b - a - 1} in order (missing or repeated ticks)"
            )
        if not np.array_equal(gidx[a:b], np.arange(froms[e], tos[e])):
            raise LeRobotFormatError(
                f"{where}: index is not dataset_from_index..dataset_to_index "
                f"({froms[e]}..{tos[e]} in meta/episodes)"
            )
    table, columns = _log_columns(data, feats, agpt_info, eps, root, pad, where_data)
    meta = _log_meta(root, info, agpt_info, eps, tasks, data, columns)
    return RunLog(path=root, meta=meta, table=table, files=[*data_files])


def _declared(agpt_info: Mapping[str, Any]) -> dict[str, Column]:
    out: dict[str, Column] = {}
    for d in agpt_info.get("columns", []) or []:
        try:
            out[d["name"]] = Column(
                d["name"], d["type"], d.get("unit", ""), d.get("description", ""), 0
            )
        except (KeyError, TypeError, ValueError):
            continue
    return out


def _log_columns(
    data: pa.Table,
    feats: Mapping[str, Any],
    agpt_info: Mapping[str, Any],
    eps: pa.Table,
    root: Path,
    pad: PadProfile,
    where_data: str,
) -> tuple[pa.Table, list[Column]]:
    """The log's columns from LeRobot's: its own where the dataset has them, else derived."""
    n = data.num_rows
    where_ep = _row_episode(data.column("episode_index").to_numpy(), root)
    declared = _declared(agpt_info)
    max_force = _episode_max_force(eps, agpt_info)
    ep_col = data.column("episode_index").to_numpy()
    out: dict[str, pa.Array] = {}

    def own(name: str, col: Column) -> pa.Array | None:
        feature = TIMESTAMP_S if name == "timestamp" else name
        if feature not in feats or feature not in data.column_names:
            return None
        arr = data.column(feature).combine_chunks()
        if isinstance(arr.type, pa.ExtensionType):
            arr = arr.storage
        try:
            return arr.cast(col.arrow)
        except (pa.ArrowInvalid, pa.ArrowNotImplementedError) as exc:
            raise LeRobotFormatError(
                f"{where_ep(0)}: {feature}: {arr.type} cannot be read as {col.type}: {exc}"
            ) from exc

    shape = list(pad_shape(pad))
    if TACTILE_COUNTS in feats:
        counts = _unnest(
            data.column(TACTILE_COUNTS).combine_chunks(), shape, f"{where_data}: {TACTILE_COUNTS}"
        )
    else:
        calibrated = _unnest(
            data.column(TACTILE).combine_chunks(), shape, f"{where_data}: {TACTILE}"
        )
        c = np.asarray(calibrated, dtype=np.float64).reshape(n, -1)
        bad = np.argwhere(~np.isfinite(c) | (c < 0) | (c > pad.adc_max_counts))
        if bad.size:
            r = int(bad[0][0])
            raise LeRobotFormatError(
                f"{where_ep(r)}: {TACTILE} = {c[r, bad[0][1]]!r} at frame "
                f"{int(data.column('frame_index')[r].as_py())}, outside 0..{pad.adc_max_counts} "
                "counts"
            )
        counts = np.round(c)
    flat = np.asarray(counts, dtype=np.uint16).reshape(n, pad.n_taxels)
    out["observation.tactile"] = pa.FixedSizeListArray.from_arrays(
        pa.array(flat.ravel()), pad.n_taxels
    )

    def derived(name: str) -> pa.Array:
        fi = data.column("frame_index").to_numpy()
        if name == "timestamp":
            return data.column("timestamp").cast(pa.float64()).combine_chunks()
        if name == "observation.tactile_seq":
            return pa.array(fi.astype(np.int32))
        if name == "observation.tactile_t_us":
            t = data.column("timestamp").to_numpy(zero_copy_only=False).astype(np.float64)
            return pa.array(np.round(t * 1e6).astype(np.int64))
        if name in ("observation.opening", "observation.force"):
            ch = name.split(".")[1]
            return pa.array(
                _device_units(
                    _channel(data, feats, STATE, ch, str(root)), f"{STATE}[{ch}]", str(root)
                )
            )
        if name == "observation.force_n":
            force = _channel(data, feats, STATE, "force", str(root))
            mf = np.array([max_force.get(int(e), math.nan) for e in ep_col])
            return pa.array((force * mf / UNITS_MAX).astype(np.float32))
        if name in ("action.opening", "action.speed", "action.force"):
            ch = name.split(".")[1]
            return pa.array(
                _device_units(
                    _channel(data, feats, ACTION, ch, str(root)), f"{ACTION}[{ch}]", str(root)
                )
            )
        if name == "observation.pose":
            pose = np.zeros((n, 7))
            pose[:, 3] = 1.0
            names = feats[STATE].get("names") or []
            if ARM_Z in names:
                pose[:, 2] = _channel(data, feats, STATE, ARM_Z, str(root))
            return pa.FixedSizeListArray.from_arrays(pa.array(pose.ravel()), 7)
        if name == "action.sent":
            a = np.stack([_channel(data, feats, ACTION, c, str(root)) for c in ACTION_NAMES], 1)
            sent = np.ones(n, dtype=bool)
            sent[1:] = np.any(a[1:] != a[:-1], axis=1) | (ep_col[1:] != ep_col[:-1])
            return pa.array(sent)
        if name == "phase":
            return pa.array([""] * n, type=pa.string())
        if name in ("episode_index", "frame_index"):
            return data.column(name).combine_chunks().cast(pa.int64())
        col = next(c for c in BASE_COLUMNS if c.name == name)
        return pa.array([col.default] * n, type=col.arrow)  # status, error code: none

    columns: list[Column] = []
    for col in BASE_COLUMNS:
        if col.name != "observation.tactile":
            got = own(col.name, col) if col.name not in ("episode_index", "frame_index") else None
            out[col.name] = got if got is not None else derived(col.name)
        columns.append(col)
    for col in LABEL_COLUMNS:
        got = own(col.name, col)
        out[col.name] = got if got is not None else pa.array([col.default] * n, type=col.arrow)
        columns.append(col)
    taken = {c.name for c in columns}
    known = {c.name: c for c in SIM_COLUMNS}
    reserved = {STATE, TACTILE, ACTION, TACTILE_COUNTS, TIMESTAMP_S, *DEFAULT_FEATURES}
    # The dataset's further columns: in an export's order (info.json agpt.columns), then the
    # others that a log can hold (scalars and fixed-length vectors of a log type).
    order = [c for c in declared if c in feats] + [c for c in feats if c not in declared]
    for name in order:
        if name in taken or name in reserved or name.startswith(MARK_PREFIX):
            continue
        ft = feats[name]
        extra = declared.get(name) or known.get(name) or _column_of(name, ft)
        if extra is None:
            continue
        got = own(name, extra)
        if got is None:
            continue
        out[name] = got
        columns.append(extra)
        taken.add(name)
    schema = Schema(tuple(columns)).arrow()
    table = pa.Table.from_arrays([out[c.name] for c in columns], schema=schema)
    return table, columns


def _column_of(name: str, ft: Mapping[str, Any]) -> Column | None:
    shape = list(ft.get("shape", []))
    dtype = str(ft.get("dtype"))
    spec = dtype if shape == [1] else f"list<{dtype}>[{shape[0]}]" if len(shape) == 1 else ""
    try:
        return Column(name, spec, "", "from the LeRobot dataset", 0)
    except ValueError:
        return None  # images, arrays of more dimensions, names a log cannot hold


def _row_episode(ep: npt.NDArray[Any], root: Path) -> Any:
    def where(row: int) -> str:
        return f"{root}: episode {int(ep[row])}" if len(ep) else str(root)

    return where


def _episode_max_force(eps: pa.Table, agpt_info: Mapping[str, Any]) -> dict[int, float]:
    default = agpt_info.get("max_force_n")
    out: dict[int, float] = {}
    values = eps.column(EP_MAX_FORCE).to_pylist() if EP_MAX_FORCE in eps.column_names else None
    for k, e in enumerate(eps.column("episode_index").to_pylist()):
        v = values[k] if values is not None else None
        if v is None or (isinstance(v, float) and math.isnan(v)):
            v = default
        if isinstance(v, int | float) and math.isfinite(v) and v > 0:
            out[int(e)] = float(v)
    return out


def _marks_of(
    data: pa.Table, a: int, b: int, eps: pa.Table, k: int, where: str
) -> list[dict[str, Any]] | None:
    """An episode's marks: meta/episodes' ``agpt/marks`` where it has them (checked against the
    ``mark.*`` columns), else from those columns (source ``key``); None: neither."""
    per_frame: list[dict[str, Any]] = []
    kinds = [c for c in data.column_names if c.startswith(MARK_PREFIX)]
    for name in kinds:
        kind = name[len(MARK_PREFIX) :]
        v = np.asarray(data.column(name).slice(a, b - a).to_numpy(zero_copy_only=False), dtype=bool)
        idx = np.flatnonzero(v)
        if kind in SPAN_MARKS:
            runs = np.split(idx, np.flatnonzero(np.diff(idx) > 1) + 1) if idx.size else []
            per_frame += [
                {"kind": kind, "frame": int(r[0]), "source": "key", "end_frame": int(r[-1])}
                for r in runs
            ]
        else:
            per_frame += [{"kind": kind, "frame": int(f), "source": "key"} for f in idx]
    stored = eps.column(EP_MARKS)[k].as_py() if EP_MARKS in eps.column_names else None
    if stored is None:
        return per_frame if kinds else None
    try:
        marks = json.loads(stored)
        assert isinstance(marks, list)
    except (json.JSONDecodeError, AssertionError) as exc:
        raise LeRobotFormatError(f"{where}: meta/episodes {EP_MARKS}: not a JSON list") from exc
    if kinds:
        flags: dict[str, set[int]] = {name[len(MARK_PREFIX) :]: set() for name in kinds}
        for m in marks:
            if not isinstance(m, dict) or m.get("kind") not in flags:
                continue
            end = m.get("end_frame")
            flags[m["kind"]].update(
                range(int(m["frame"]), int(end if end is not None else m["frame"]) + 1)
            )
        for name in kinds:
            kind = name[len(MARK_PREFIX) :]
            v = np.asarray(
                data.column(name).slice(a, b - a).to_numpy(zero_copy_only=False), dtype=bool
            )
            if set(np.flatnonzero(v).tolist()) != flags[kind]:
                raise LeRobotFormatError(
                    f"{where}: {name} disagrees with meta/episodes {EP_MARKS} (one of them was "
                    "edited: make them agree, or drop the agpt/marks column)"
                )
    return marks


def _log_meta(
    root: Path,
    info: Mapping[str, Any],
    agpt_info: Mapping[str, Any],
    eps: pa.Table,
    tasks: Mapping[int, str],
    data: pa.Table,
    columns: Sequence[Column],
) -> dict[str, Any]:
    ep = data.column("episode_index").to_numpy()
    task_col = data.column("task_index").to_numpy()
    max_force = _episode_max_force(eps, agpt_info)
    objects = eps.column(EP_OBJECT).to_pylist() if EP_OBJECT in eps.column_names else None
    ep_info = eps.column(EP_INFO).to_pylist() if EP_INFO in eps.column_names else None
    entries = []
    for k, e in enumerate(eps.column("episode_index").to_pylist()):
        a = int(np.searchsorted(ep, e, side="left"))
        b = int(np.searchsorted(ep, e, side="right"))
        where = f"{root}: episode {e}"
        t = int(task_col[a])
        if t not in tasks:
            raise LeRobotFormatError(f"{where}: task_index {t} is not in {TASKS_PATH}")
        entry: dict[str, Any] = {}
        if ep_info is not None and ep_info[k]:
            try:
                extra = json.loads(ep_info[k])
            except json.JSONDecodeError as exc:
                raise LeRobotFormatError(f"{where}: meta/episodes {EP_INFO}: not JSON") from exc
            if isinstance(extra, dict):
                entry.update(extra)
        entry["episode_index"] = int(e)
        entry["frames"] = b - a
        entry["task"] = tasks[t]
        entry["object"] = (objects[k] if objects is not None and objects[k] else None) or (
            _object_of(tasks[t])
        )
        if int(e) in max_force:
            entry["max_force_n"] = max_force[int(e)]
        marks = _marks_of(data, a, b, eps, k, where)
        if marks is not None:
            entry["marks"] = marks
        entries.append(entry)
    objects_all = {x["object"] for x in entries}
    meta: dict[str, Any] = {
        "schema_version": SCHEMA_VERSION,
        "fps": int(info["fps"]),
        "source": agpt_info.get("source", "lerobot"),
        "object": next(iter(objects_all)) if len(objects_all) == 1 else None,
        "status": "complete",
        "counts": {"episodes": len(entries), "frames": data.num_rows},
        "columns": [c.as_json() for c in columns],
        "info": {
            "format": f"LeRobot {CODEBASE_VERSION}",
            "robot_type": info.get("robot_type"),
            **(
                {"max_force_n": float(agpt_info["max_force_n"])}
                if isinstance(agpt_info.get("max_force_n"), int | float)
                else {}
            ),
        },
        "episodes": entries,
    }
    return meta


_TASK = re.compile(r"^hold the (\S+?)(?: through .*)?$")


def task_string(object_name: str | None, disturbance: str | None = None) -> str:
    """An episode's task string: "hold the <object>[ through a <disturbance>]"."""
    task = f"hold the {object_name if object_name and object_name != '?' else 'object'}"
    return f"{task} through a {disturbance}" if disturbance else task


def _object_of(task: str) -> str:
    m = _TASK.match(task)
    return m.group(1) if m else task


def mark_columns(kinds: Iterable[str]) -> list[str]:
    return [MARK_PREFIX + k for k in kinds]

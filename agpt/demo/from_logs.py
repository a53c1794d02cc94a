"""Datasets from run logs (``agpt-dataset build --logs DIR... --out DIR``).

Run logs of teleoperated demonstrations, on hardware or on the simulator, or of scripted trials;
every episode's marks are in its ``meta.json`` entry (or the marks sidecar). A LeRobot v3.0
dataset root counts as one log of many episodes (:func:`agpt.data.lerobot.read_lerobot`: an
agpt export, or a set recorded elsewhere with the features agpt needs). Each episode is fed to
:class:`agpt.demo.builder.DatasetBuilder` with the columns every log of the build shares.
"""

from __future__ import annotations

import itertools
import json
import math
import os
import time
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from agpt.data.dataset import DatasetError
from agpt.data.lerobot import INFO_PATH, is_lerobot_root, read_lerobot
from agpt.data.reader import LogSchemaError, RunLog, data_files, read_log, read_meta
from agpt.data.recorder import META_NAME
from agpt.data.schema import (
    BASE_COLUMNS,
    FPS,
    LABEL_COLUMNS,
    SIM_COLUMNS,
    Column,
    Schema,
    is_reserved,
)
from agpt.demo.builder import BuildConfig, DatasetBuilder
from agpt.demo.labels import (
    MARKS_SIDECAR,
    SEGMENTING,
    Mark,
    MarkError,
    marks_from_json,
    segments_from_marks,
)


def find_logs(
    paths: Iterable[str | os.PathLike[str]], *, exclude: str | os.PathLike[str] | None = None
) -> list[Path]:
    """Every run log under ``paths``: a directory with ``meta.json`` is a log, and so is a
    LeRobot dataset root (``meta/info.json``); any other directory is searched (sorted) for
    them; hidden directories, and anything under ``exclude`` (the build's own output), are
    skipped."""
    found: list[Path] = []
    skip = Path(exclude).resolve() if exclude is not None else None
    for p in map(Path, paths):
        if (p / META_NAME).is_file() or is_lerobot_root(p):
            found.append(p)
            continue
        if not p.is_dir():
            raise DatasetError(f"{p}: no such log or directory")
        roots = [m.parent for m in p.rglob(META_NAME)]
        roots += [m.parent.parent for m in p.rglob(INFO_PATH) if m.parent.name == "meta"]
        inner = sorted(
            {r for r in roots if not any(part.startswith(".") for part in r.relative_to(p).parts)}
        )
        if not inner:
            raise DatasetError(
                f"{p}: no run log in it (a log is a directory with {META_NAME}, a LeRobot "
                f"dataset one with {INFO_PATH})"
            )
        found.extend(inner)
    if skip is not None:
        found = [p for p in found if not p.resolve().is_relative_to(skip)]
        if not found:
            raise DatasetError(f"no run log outside the output directory {exclude}")
    dup = sorted({str(p) for p in found if found.count(p) > 1})
    if dup:
        raise DatasetError(f"logs given twice: {', '.join(dup)}")
    return found


def read_marks(path: Path, meta: Mapping[str, Any]) -> dict[int, list[Mark]]:
    """Each episode's marks: its ``meta.json`` entry, else the log's ``marks.jsonl`` sidecar."""
    out: dict[int, list[Mark]] = {}
    for e in meta.get("episodes", []):
        if "marks" in e:
            try:
                out[int(e["episode_index"])] = marks_from_json(e["marks"])
            except MarkError as exc:
                raise DatasetError(f"log {path}: episode {e['episode_index']}: {exc}") from exc
    side = path / MARKS_SIDECAR
    if side.is_file():
        # One line per change: {"episode_index": e, "marks": [...]}; the last line of an
        # episode is its marks (a crash may have cut the very last line short).
        late: dict[int, list[Mark]] = {}
        lines = side.read_text(encoding="utf-8").splitlines()
        for k, line in enumerate(lines, start=1):
            if not line.strip():
                continue
            try:
                d = json.loads(line)
                late[int(d["episode_index"])] = marks_from_json(d["marks"])
            except (json.JSONDecodeError, KeyError, TypeError, ValueError) as exc:
                if k == len(lines):
                    continue
                raise DatasetError(f"{side}: line {k}: {exc}") from exc
        for ep, marks in late.items():
            out.setdefault(ep, marks)
    return out


@dataclass(slots=True)
class _LogPlan:
    path: Path
    meta: dict[str, Any]
    schema: pa.Schema
    episodes: dict[int, int]  # episode index -> frames
    marks: dict[int, list[Mark]]
    max_force_n: float
    objects: dict[int, str]
    info: dict[int, dict[str, Any]]
    #: A LeRobot dataset's rows (read once, in memory); None for a run log (streamed).
    rows: pa.Table | None = None


def episode_lengths(
    where: str, ep: np.ndarray[Any, Any], fr: np.ndarray[Any, Any]
) -> dict[int, int]:
    """Frames per episode of a log's ``episode_index`` / ``frame_index`` columns; each
    episode's rows together and its frames 0..n-1 in order, else :class:`DatasetError`."""
    episodes: dict[int, int] = {}
    if len(ep):
        bounds = np.flatnonzero(np.diff(ep)) + 1
        for rows in np.split(np.arange(len(ep)), bounds):
            e = int(ep[rows[0]])
            if e in episodes:
                raise DatasetError(f"{where}: episode {e}: its rows are not together")
            if not np.array_equal(fr[rows], np.arange(len(rows))):
                raise DatasetError(
                    f"{where}: episode {e}: frame_index is not 0..{len(rows) - 1} in order "
                    "(missing or repeated ticks)"
                )
            episodes[e] = len(rows)
    if not episodes:
        raise DatasetError(f"{where}: no rows")
    return episodes


def _read(path: Path) -> tuple[dict[str, Any], RunLog, bool]:
    """meta.json and the index columns of a run log, or a LeRobot dataset read whole."""
    try:
        if is_lerobot_root(path):
            log = read_lerobot(path)
            return log.meta, log, True
        return read_meta(path), read_log(path, columns=["episode_index", "frame_index"]), False
    except LogSchemaError as exc:
        raise DatasetError(f"log {path}: {exc}") from exc


def _plan_log(path: Path, settle_s: float) -> _LogPlan:
    """Every check on one log, before anything is written (errors name the log)."""
    meta, index, lerobot = _read(path)
    fps = meta.get("fps")
    if fps != FPS:
        raise DatasetError(f"log {path}: meta.json says fps {fps!r}, expected {FPS}")
    schema = index.table.schema if lerobot else pq.ParquetFile(index.files[0]).schema_arrow
    ep = index.table.column("episode_index").to_numpy()
    fr = index.table.column("frame_index").to_numpy()
    episodes = episode_lengths(f"log {path}", ep, fr)
    marks = read_marks(path, meta)
    made = [m for ms in marks.values() for m in ms if m.kind in SEGMENTING]
    if not made:
        how = (
            "the mark.* features or meta/episodes agpt/marks, docs/data.md"
            if lerobot
            else "mark them while recording: g, d, x in agpt-teleop; see docs/lab_workflow.md"
        )
        raise DatasetError(
            f"log {path}: no marks in its {len(episodes)} episode(s): nothing says where a grasp "
            f"held, a disturbance ran or the object slipped ({how})"
        )
    unknown = sorted(set(marks) - set(episodes))
    if unknown:
        raise DatasetError(f"log {path}: marks for episodes {unknown}, which have no rows")
    info_by_ep = {int(e["episode_index"]): dict(e) for e in meta.get("episodes", [])}
    mf = meta.get("info", {}).get("max_force_n")
    for e in episodes:
        mf_e = info_by_ep.get(e, {}).get("max_force_n", mf)
        if mf_e is None:
            where = (
                f"{path / INFO_PATH} has no agpt.max_force_n (nor meta/episodes agpt/max_force_n "
                f"for episode {e})"
                if lerobot
                else f"log {path}: meta.json has no info.max_force_n"
            )
            how = (
                'add "agpt": {"max_force_n": F} to info.json'
                if lerobot
                else "agpt-teleop records it"
            )
            raise DatasetError(
                f"{where} (the grip force of set-point 1000, N): label.dforce_n needs it ({how})"
            )
        try:
            segments_from_marks(
                marks.get(e, []),
                episodes[e],
                1.0 / FPS,
                settle_s=settle_s,
                where=f"log {path}: episode {e}",
            )
        except MarkError as exc:
            raise DatasetError(str(exc)) from exc
    objects = {
        e: str(info_by_ep.get(e, {}).get("object") or meta.get("object") or "?") for e in episodes
    }
    return _LogPlan(
        path=path,
        meta=meta,
        schema=schema,
        episodes=episodes,
        marks=marks,
        max_force_n=float(mf) if mf is not None else math.nan,
        objects=objects,
        info=info_by_ep,
        rows=index.table if lerobot else None,
    )


def common_schema(logs: Sequence[tuple[Mapping[str, Any], pa.Schema]]) -> Schema:
    """Base + label columns, then the ``sim.*`` and the caller's columns every log has (same
    type): a hardware log in the mix means no ``sim.*`` column in the sets. ``logs``: each
    log's meta.json and Parquet schema."""
    names = [set(schema.names) for _, schema in logs]
    common = set.intersection(*names)
    cols: list[Column] = [*BASE_COLUMNS, *LABEL_COLUMNS]
    cols += [c for c in SIM_COLUMNS if c.name in common]
    declared: dict[str, dict[str, Any]] = {}
    for c in logs[0][0].get("columns", []):
        declared[c["name"]] = c
    taken = {c.name for c in cols}
    for name in logs[0][1].names:
        if name in taken or name not in common or is_reserved(name) or name not in declared:
            continue
        types = {str(schema.field(name).type) for _, schema in logs}
        if len(types) != 1:
            continue
        d = declared[name]
        cols.append(Column(name, d["type"], d.get("unit", ""), d.get("description", ""), 0))
    return Schema(tuple(cols))


def _common_schema(plans: Sequence[_LogPlan]) -> Schema:
    return common_schema([(p.meta, p.schema) for p in plans])


def _episode_tables(plan: _LogPlan) -> Iterator[tuple[int, pa.Table]]:
    """A log's episodes one at a time, streamed through the Parquet batches (a LeRobot
    dataset's from its rows in memory)."""
    if plan.rows is not None:
        ep = plan.rows.column("episode_index").to_numpy()
        bounds = [0, *(np.flatnonzero(np.diff(ep)) + 1).tolist(), len(ep)]
        for a, b in itertools.pairwise(bounds):
            yield int(ep[a]), plan.rows.slice(a, b - a)
        return
    yield from episode_tables(plan.path)


def episode_tables(path: Path) -> Iterator[tuple[int, pa.Table]]:
    """A run log's episodes one at a time, streamed through the Parquet batches."""
    pending: list[pa.Table] = []
    current: int | None = None
    for f in data_files(path):
        for batch in pq.ParquetFile(f).iter_batches(batch_size=65536):
            t = pa.Table.from_batches([batch])
            ep = t.column("episode_index").to_numpy()
            bounds = [0, *(np.flatnonzero(np.diff(ep)) + 1).tolist(), len(ep)]
            for a, b in itertools.pairwise(bounds):
                e = int(ep[a])
                if current is not None and e != current:
                    yield current, pa.concat_tables(pending)
                    pending = []
                current = e
                pending.append(t.slice(a, b - a))
    if current is not None:
        yield current, pa.concat_tables(pending)


def build_from_logs(
    logs: Sequence[str | os.PathLike[str]],
    out_dir: str | os.PathLike[str],
    config: BuildConfig | None = None,
    *,
    overwrite: bool = False,
    exclude_objects: Iterable[str] = (),
    progress: Callable[[int, int], None] | None = None,
) -> dict[str, Any]:
    """``agpt-dataset build``: the three sets, the episodes and the card from run logs.

    Every log is checked first (schema version, columns, marks that make segments); a bad log
    raises :class:`DatasetError` naming it and what is missing before anything is written.
    Episodes are renumbered in the order of ``logs`` (a directory's logs sorted by path)."""
    cfg = config or BuildConfig()
    t0 = time.perf_counter()
    paths = find_logs(logs, exclude=out_dir)
    plans = [_plan_log(p, cfg.settle_s) for p in paths]
    excluded = set(exclude_objects)
    for plan in plans:
        bad = sorted({o for o in plan.objects.values() if o in excluded})
        if bad:
            raise DatasetError(f"log {plan.path}: excluded objects {bad} in it")
    sources = sorted({str(p.meta.get("source", "?")) for p in plans})
    schema = _common_schema(plans)
    n_total = sum(len(p.episodes) for p in plans)
    inputs = []
    done = 0
    with DatasetBuilder(
        out_dir,
        schema,
        cfg,
        source=sources[0] if len(sources) == 1 else "mixed",
        set_info={"inputs": [str(p.path) for p in plans]},
        overwrite=overwrite,
    ) as builder:
        for plan in plans:
            for e, table in _episode_tables(plan):
                if table.num_rows != plan.episodes.get(e):
                    raise DatasetError(f"log {plan.path}: episode {e} changed while building")
                ep_info = {
                    k: v
                    for k, v in plan.info.get(e, {}).items()
                    if k not in ("episode_index", "frames", "marks", "segments")
                }
                mf = float(ep_info.get("max_force_n", plan.max_force_n))
                table = _conform(table, schema)
                builder.add_episode(
                    table,
                    plan.marks.get(e, []),
                    object_name=plan.objects[e],
                    max_force_n=mf,
                    info={
                        **ep_info,
                        "object": plan.objects[e],
                        "max_force_n": mf,
                        "source": plan.meta.get("source"),
                        "source_log": str(plan.path),
                        "source_episode": e,
                    },
                    where=f"log {plan.path}: episode {e}",
                )
                done += 1
                if progress is not None:
                    progress(done, n_total)
            inputs.append(
                {
                    "log": str(plan.path),
                    "source": plan.meta.get("source"),
                    "object": plan.meta.get("object"),
                    "episodes": len(plan.episodes),
                    "frames": sum(plan.episodes.values()),
                    "complete": plan.meta.get("status") == "complete",
                    "marks": sum(len(v) for v in plan.marks.values()),
                }
            )
        unnamed = [i["log"] for i in inputs if not i["object"]]
        extra: dict[str, Any] = {
            "inputs": inputs,
            "sources": sources,
            "time": {"wall_s": round(time.perf_counter() - t0, 2)},
        }
        if unnamed and any(o == "?" for p in plans for o in p.objects.values()):
            builder.tally.notes.append(
                f"no object name in {len(unnamed)} log(s) (agpt-teleop --object NAME): the "
                "per-object split and agpt-train's held-out objects need it"
            )
        card = builder.finish(extra, name="agpt demonstrations (run logs)")
    return card


def _conform(table: pa.Table, schema: Schema) -> pa.Table:
    """The episode with exactly the builder's columns: label columns added where the log has
    none (they are recomputed from the marks anyway), other columns dropped."""
    n = table.num_rows
    for c in LABEL_COLUMNS:
        if c.name not in table.column_names:
            table = table.append_column(c.name, pa.array([c.default] * n, type=c.arrow))
    return table.select(schema.names)

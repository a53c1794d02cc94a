"""Run logs into one LeRobot v3.0 dataset (``agpt-dataset export --format lerobot``).

Teleoperated demonstrations, controller runs and simulated trials alike: every episode of every
log, in the order ``agpt-dataset build`` takes them (logs sorted, episodes in order), with the
columns every log shares (:func:`agpt.demo.from_logs.common_schema`). An episode with marks is
labelled from them here, by the code the build labels with (:mod:`agpt.demo.labels`), so the
``label.*`` columns a LeRobot user sees are the build's; the format itself is
:mod:`agpt.data.lerobot`. Every log is checked before the first row is written; an error leaves
``out`` as it was.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from agpt.data.dataset import DatasetError
from agpt.data.lerobot import (
    ExportEpisode,
    LeRobotWriter,
    is_lerobot_root,
    task_string,
)
from agpt.data.reader import LogSchemaError, read_log, read_meta
from agpt.data.schema import FPS, LABEL_COLUMNS
from agpt.demo.from_logs import (
    common_schema,
    episode_lengths,
    episode_tables,
    find_logs,
    read_marks,
)
from agpt.demo.labels import (
    MARK_KINDS,
    SEGMENTING,
    SETTLE_S,
    MarkError,
    label_table,
    marks_from_json,
    segments_from_marks,
)
from agpt.hardware.profiles import PROFILES
from agpt.profiles import EG2_SIM

#: meta.json episode keys that are not carried as the episode's info (they have their own place).
_OWN_KEYS = ("episode_index", "frames", "marks", "segments")


def gripper_of(meta: Mapping[str, Any]) -> dict[str, Any]:
    """The gripper a log was recorded with: its profile's mechanics (and protocol on hardware),
    with the force scale the log recorded (``info.max_force_n``)."""
    info = meta.get("info", {})
    name = info.get("profile")
    if meta.get("source") == "sim":
        prof: Any = EG2_SIM
    else:
        prof = PROFILES.get(str(name)) if name else None
    if prof is None:
        return {"profile": name, "max_force_n": info.get("max_force_n")}
    out: dict[str, Any] = {
        "profile": prof.name,
        "units_max": prof.units_max,
        "stroke_mm": prof.stroke_mm,
        "max_force_n": float(info.get("max_force_n", prof.max_force_n)),
        "max_speed_mm_s": prof.max_speed_mm_s,
    }
    for key in ("protocol", "baudrate"):
        if hasattr(prof, key):
            out[key] = getattr(prof, key)
    return out


def arm_height_known(meta: Mapping[str, Any]) -> bool:
    """Does the log's pose say where the arm was? On the simulator, and where agpt read an arm
    link; a fixed pose (the lab's own arm program moving it) does not."""
    return meta.get("source") == "sim" or bool(meta.get("info", {}).get("arm_port"))


def export_lerobot(
    logs: Sequence[str | os.PathLike[str]],
    out: str | os.PathLike[str],
    *,
    overwrite: bool = False,
    progress: Callable[[int, int], None] | None = None,
) -> dict[str, Any]:
    """``agpt-dataset export --format lerobot``: the logs under ``logs`` into a LeRobot v3.0
    dataset at ``out``; returns its info.json. Raises :class:`DatasetError` naming the log (and
    episode) for a log that cannot be exported, before anything is written."""
    t0 = time.perf_counter()
    out = Path(out)
    paths = find_logs(logs, exclude=out)
    roots = [p for p in paths if is_lerobot_root(p)]
    if roots:
        raise DatasetError(f"{roots[0]}: already a LeRobot dataset (export takes run logs)")
    metas: list[dict[str, Any]] = []
    schemas: list[pa.Schema] = []
    lengths: list[dict[int, int]] = []
    for p in paths:
        try:
            meta = read_meta(p)
            index = read_log(p, columns=["episode_index", "frame_index"])
        except LogSchemaError as exc:
            raise DatasetError(f"log {p}: {exc}") from exc
        if meta.get("fps") != FPS:
            raise DatasetError(f"log {p}: meta.json says fps {meta.get('fps')!r}, expected {FPS}")
        ep = index.table.column("episode_index").to_numpy()
        fr = index.table.column("frame_index").to_numpy()
        lengths.append(episode_lengths(f"log {p}", ep, fr))
        metas.append(meta)
        schemas.append(pq.ParquetFile(index.files[0]).schema_arrow)
    schema = common_schema(list(zip(metas, schemas, strict=True)))
    marks = [_checked_marks(p, m, n) for p, m, n in zip(paths, metas, lengths, strict=True)]
    grippers = [gripper_of(m) for m in metas]
    names = {str(g.get("profile")) for g in grippers}
    sources = sorted({str(m.get("source", "?")) for m in metas})
    arm = all(arm_height_known(m) for m in metas)
    total = sum(len(n) for n in lengths)
    agpt_info: dict[str, Any] = {
        "source": sources[0] if len(sources) == 1 else "mixed",
        "sources": sources,
        "grippers": {str(g.get("profile")): g for g in grippers},
        "inputs": [
            {
                "log": str(p),
                "source": m.get("source"),
                "object": m.get("object"),
                "episodes": len(n),
                "frames": sum(n.values()),
                "complete": m.get("status") == "complete",
            }
            for p, m, n in zip(paths, metas, lengths, strict=True)
        ],
    }
    # The force scale the logs recorded (a controller run records none: its episodes get none).
    forces = {m.get("info", {}).get("max_force_n") for m in metas}
    if len(forces) == 1 and isinstance(next(iter(forces)), int | float):
        agpt_info["max_force_n"] = float(next(iter(forces)))
    done = 0
    with LeRobotWriter(
        out,
        schema.columns,
        mark_kinds=list(MARK_KINDS),
        arm_height=arm,
        robot_type=next(iter(names)) if len(names) == 1 and "None" not in names else None,
        agpt_info=agpt_info,
        overwrite=overwrite,
    ) as writer:
        for path, meta, ep_marks, gripper in zip(paths, metas, marks, grippers, strict=True):
            info_by_ep = {int(e["episode_index"]): dict(e) for e in meta.get("episodes", [])}
            for e, table in episode_tables(path):
                entry = info_by_ep.get(e, {})
                where = f"log {path}: episode {e}"
                mf = entry.get("max_force_n", meta.get("info", {}).get("max_force_n"))
                table = _labelled(_conform(table, schema.names), ep_marks.get(e, []), mf, where)
                obj = str(entry.get("object") or meta.get("object") or "?")
                disturbance = entry.get("disturbance")
                if disturbance is None and any(
                    m["kind"] == "disturb_start" for m in ep_marks.get(e, [])
                ):
                    disturbance = "disturbance"
                writer.add_episode(
                    ExportEpisode(
                        table=table,
                        task=task_string(obj, disturbance),
                        object_name=obj,
                        marks=ep_marks.get(e, []),
                        max_force_n=float(mf) if mf is not None else float("nan"),
                        info={
                            **{k: v for k, v in entry.items() if k not in _OWN_KEYS},
                            "object": obj,
                            "gripper": gripper.get("profile"),
                            "source": meta.get("source"),
                            "source_log": str(path),
                            "source_episode": e,
                        },
                        where=where,
                    )
                )
                done += 1
                if progress is not None:
                    progress(done, total)
        info = writer.finish()
    info["agpt"]["wall_s"] = round(time.perf_counter() - t0, 2)
    return info


def _checked_marks(
    path: Path, meta: Mapping[str, Any], lengths: Mapping[int, int]
) -> dict[int, list[dict[str, Any]]]:
    """Each episode's marks, checked as the build checks them (a tick outside the episode,
    contradicting marks); a log without marks (a controller run) has none."""
    marks = read_marks(path, meta)
    unknown = sorted(set(marks) - set(lengths))
    if unknown:
        raise DatasetError(f"log {path}: marks for episodes {unknown}, which have no rows")
    info_by_ep = {int(d["episode_index"]): d for d in meta.get("episodes", [])}
    for e, ms in marks.items():
        if any(m.kind in SEGMENTING for m in ms):
            mf = info_by_ep.get(e, {}).get("max_force_n", meta.get("info", {}).get("max_force_n"))
            if mf is None:
                raise DatasetError(
                    f"log {path}: episode {e}: marks, but meta.json has no info.max_force_n (the "
                    "grip force of set-point 1000, N): label.dforce_n needs it (agpt-teleop "
                    "records it)"
                )
            try:
                segments_from_marks(
                    ms, lengths[e], 1.0 / FPS, settle_s=SETTLE_S, where=f"log {path}: episode {e}"
                )
            except MarkError as exc:
                raise DatasetError(str(exc)) from exc
    return {e: [m.as_json() for m in ms] for e, ms in marks.items()}


def _conform(table: pa.Table, names: Sequence[str]) -> pa.Table:
    n = table.num_rows
    for c in LABEL_COLUMNS:
        if c.name not in table.column_names:
            table = table.append_column(c.name, pa.array([c.default] * n, type=c.arrow))
    return table.select(list(names))


def _labelled(
    table: pa.Table, marks: Sequence[Mapping[str, Any]], max_force_n: Any, where: str
) -> pa.Table:
    """The episode with its labels made from its marks (as the build makes them); an episode
    without segmenting marks keeps the labels it has."""
    ms = marks_from_json(marks)
    if not any(m.kind in SEGMENTING for m in ms):
        return table
    segs = segments_from_marks(ms, table.num_rows, 1.0 / FPS, settle_s=SETTLE_S, where=where)
    names = table.column_names
    table = label_table(table, segs, max_force_n=float(max_force_n), frame_dt_s=1.0 / FPS)
    return table.select(names)

"""The one run-log recorder: demonstrations and controller runs, simulator or hardware.

A log is a directory::

    run/
      meta.json                 schema version, fps, layout, seed, source, object, counts, columns
      data/chunk-000000.parquet one complete Parquet file per flush (while recording)
      data.parquet              after close(): the chunks compacted into one file

Why chunks: a Parquet file is only readable once its footer is written, so a single
``ParquetWriter`` killed with SIGKILL leaves nothing readable. Each flush (every ``flush_rows``
rows = 0.5 s at 160 Hz, or ``flush_interval_s`` of wall time, whichever comes first) instead
writes a small, complete Parquet file to ``*.tmp`` and renames it into place (``os.replace`` is
atomic on POSIX), so a crash, Ctrl-C or kill -9 loses at most the rows not yet flushed and never
leaves a half file under a reader's name. ``close()`` (also run from ``__exit__`` and ``atexit``)
flushes the rest, compacts the chunks into ``data.parquet`` (written to a temporary name, renamed,
then the chunks deleted: a crash during compaction leaves either the chunks or the compact file
plus stale chunks, and readers prefer the compact file) and marks ``meta.json`` complete.

Rows are plain mappings from column name to value, built by :mod:`agpt.data.rows`
(:func:`~agpt.data.rows.tick_row`, :func:`~agpt.data.rows.sim_row`; re-exported here).
"""

from __future__ import annotations

import atexit
import contextlib
import datetime as _dt
import json
import math
import os
import shutil
import time
import weakref
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

import agpt
from agpt.data.rows import RecorderError, RowBuffer, sim_row, tactile_counts, tick_row
from agpt.data.schema import (
    FPS,
    N_POSE,
    POSE_LAYOUT,
    SCHEMA_VERSION,
    TACTILE_LAYOUT,
    Column,
    Schema,
    make_schema,
)

META_NAME = "meta.json"
COMPACT_NAME = "data.parquet"
CHUNK_DIR = "data"
#: 0.5 s at 160 Hz: the most a crash may lose.
DEFAULT_FLUSH_ROWS = 80
COMPRESSION = "zstd"


def write_json_atomic(path: Path, obj: Any) -> None:
    """Write JSON to ``path`` through a temporary file and a rename (never a torn file)."""
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(obj, indent=2, sort_keys=False) + "\n", encoding="utf-8")
    os.replace(tmp, path)


_OPEN: weakref.WeakSet[RunRecorder] = weakref.WeakSet()


@atexit.register
def _close_all() -> None:  # interpreter exit without close(): keep the data
    for rec in list(_OPEN):
        with contextlib.suppress(Exception):
            rec.close()


# A forked child (a dataset worker) must not close -- and so compact -- its parent's logs.
os.register_at_fork(after_in_child=_OPEN.clear)


class RunRecorder:
    """Writes one run log (see module doc). Use as a context manager.

    ``extra_columns`` are the caller's declared columns (appended after the standard ones);
    ``sim=True`` adds the ``sim.*`` truth columns. ``info`` goes into ``meta.json`` as is.
    ``clock`` stamps rows without an explicit ``timestamp`` (wall time on hardware).
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        extra_columns: Sequence[Column] = (),
        sim: bool = False,
        source: str | None = None,
        object_name: str | None = None,
        seed: int | None = None,
        info: Mapping[str, Any] | None = None,
        flush_rows: int = DEFAULT_FLUSH_ROWS,
        flush_interval_s: float = 0.5,
        compact_on_close: bool = True,
        overwrite: bool = False,
        clock: Callable[[], float] = time.monotonic,
        schema: Schema | None = None,
    ) -> None:
        if flush_rows < 1:
            raise ValueError(f"flush_rows={flush_rows} must be >= 1")
        self.path = Path(path)
        self.schema = schema if schema is not None else make_schema(extra_columns, sim=sim)
        self._arrow_schema = self.schema.arrow({"agpt.source": source or ("sim" if sim else "hw")})
        self.flush_rows = int(flush_rows)
        self.flush_interval_s = float(flush_interval_s)
        self.compact_on_close = compact_on_close
        self._clock = clock
        if self.path.exists():
            if not overwrite and any(self.path.iterdir()):
                raise RecorderError(f"{self.path}: exists and is not empty (pass overwrite=True)")
            shutil.rmtree(self.path)
        (self.path / CHUNK_DIR).mkdir(parents=True)
        self._buf = RowBuffer(self.schema, where=str(self.path))
        self._pending: pa.Table | None = None  # rows taken from the buffer, not yet on disk
        self._chunk = 0
        self._rows_written = 0
        self._last_flush_wall = clock()
        self._episode = -1
        self._frame = 0
        self._episode_t0 = 0.0
        self._episodes: list[dict[str, Any]] = []
        self._closed = False
        self._last_meta_wall = -math.inf
        self.meta: dict[str, Any] = {
            "schema_version": SCHEMA_VERSION,
            "fps": FPS,
            "layout": {"observation.tactile": TACTILE_LAYOUT, "observation.pose": POSE_LAYOUT},
            "source": source or ("sim" if sim else "hw"),
            "object": object_name,
            "seed": seed,
            "software_version": agpt.__version__,
            "created": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
            "status": "recording",
            "counts": {"episodes": 0, "frames": 0},
            "info": dict(info or {}),
            "columns": self.schema.as_json(),
            "episodes": self._episodes,
        }
        self._write_meta()
        self.warm_up()
        _OPEN.add(self)

    def warm_up(self, table: pa.Table | None = None) -> None:
        """Convert, cast and encode an empty table (or ``table``) in memory, not on disk.

        The first Arrow conversion in a process imports pandas (pyarrow looks for it), about a
        second, and loading its extension modules holds the interpreter for tens of
        milliseconds at a time: done inside a run, in the writer thread's first flush, it
        stalled the hardware path's tactile reader thread past the 50 ms watchdog. Done here,
        before the run starts, every flush after it is plain work."""
        t = self._arrow_schema.empty_table() if table is None else self._conform(table)
        pq.write_table(t, pa.BufferOutputStream(), compression=COMPRESSION)

    # -- context manager ------------------------------------------------------------------------
    def __enter__(self) -> RunRecorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- episodes -------------------------------------------------------------------------------
    @property
    def episode_index(self) -> int:
        return self._episode

    @property
    def frame_index(self) -> int:
        """Frame index the next appended row will get."""
        return self._frame

    @property
    def rows(self) -> int:
        """Rows appended so far (flushed or not)."""
        return (
            self._rows_written
            + self._buf.n
            + (self._pending.num_rows if self._pending is not None else 0)
        )

    def begin_episode(self, **info: Any) -> int:
        """Start a new episode (ends the previous one); ``info`` goes into meta.json."""
        self._check_open()
        if self._episode >= 0 and self._episodes and "frames" not in self._episodes[-1]:
            self.end_episode()
        self._episode += 1
        self._frame = 0
        self._episode_t0 = self._clock()
        self._episodes.append({"episode_index": self._episode, **info})
        return self._episode

    def end_episode(self, **info: Any) -> None:
        """Close the current episode: flush its rows and record its frame count and ``info``."""
        self._check_open()
        if self._episode < 0 or "frames" in self._episodes[-1]:
            return
        self.flush()
        self._episodes[-1].update(info)
        self._episodes[-1]["frames"] = self._frame
        self._write_meta(throttle=True)

    # -- rows -----------------------------------------------------------------------------------
    def append(self, row: Mapping[str, Any]) -> None:
        """Buffer one tick. Index columns are filled in when absent; unknown names are refused."""
        self._check_open()
        if self._episode < 0:
            self.begin_episode()
        auto: dict[str, Any] = {"episode_index": self._episode, "frame_index": self._frame}
        if "timestamp" not in row:
            auto["timestamp"] = self._clock() - self._episode_t0
        self._buf.append(row, auto)
        self._frame += 1
        if (
            self._buf.n >= self.flush_rows
            or self._clock() - self._last_flush_wall >= self.flush_interval_s
        ):
            self.flush()

    def write_episode(self, table: pa.Table, **info: Any) -> int:
        """Bulk-append one whole episode built elsewhere (e.g. in a worker process).

        The table must carry this log's columns (any order); its ``episode_index`` is rewritten
        to this log's next episode. Returns the new episode index.
        """
        ep = self.begin_episode(**info)
        t = self._conform(table)
        t = t.set_column(0, "episode_index", pa.array(np.full(t.num_rows, ep, dtype=np.int64)))
        self.flush()
        if t.num_rows:
            self._write_chunk(t)
        self._frame = t.num_rows
        self.end_episode()
        return ep

    def write_rows(self, table: pa.Table) -> None:
        """Bulk-append rows as they are (indices kept): a dataset set drawn from episodes, or
        a controller's ticks in batches. Rows of the open episode (if one was begun) count
        towards its ``frames``."""
        self._check_open()
        t = self._conform(table)
        self.flush()
        if t.num_rows:
            if self._episode >= 0 and "frames" not in self._episodes[-1]:
                ep = np.asarray(t.column("episode_index").to_numpy())
                self._frame += int(np.count_nonzero(ep == self._episode))
            self._write_chunk(t)
            self._write_meta(throttle=True)

    def _conform(self, table: pa.Table) -> pa.Table:
        self._check_open()
        missing = [n for n in self.schema.names if n not in table.column_names]
        if missing:
            raise RecorderError(f"{self.path}: table misses columns {missing}")
        return table.select(self.schema.names).cast(self._arrow_schema)

    def flush(self) -> None:
        """Write buffered rows as one complete Parquet chunk file (atomic rename).

        The rows stay pending until their chunk is on disk: a Ctrl-C (or any exception) in the
        middle of the write leaves them for the next flush -- the one ``close()`` makes from
        ``atexit`` -- instead of losing them. Rewriting the same chunk name is harmless."""
        self._last_flush_wall = self._clock()
        while True:
            if self._pending is None:
                if self._buf.n == 0:
                    return
                self._pending = self._buf.take(self._arrow_schema)
            self._write_chunk(self._pending)
            self._pending = None

    def _write_chunk(self, table: pa.Table) -> None:
        final = self.path / CHUNK_DIR / f"chunk-{self._chunk:06d}.parquet"
        tmp = final.with_name(final.name + ".tmp")
        pq.write_table(table, tmp, compression=COMPRESSION)
        os.replace(tmp, final)
        self._chunk += 1
        self._rows_written += table.num_rows

    def _write_meta(self, *, throttle: bool = False) -> None:
        # Throttled during a run: a dataset log has a thousand episodes, and rewriting the
        # whole list after each would be quadratic. close() always writes it.
        now = self._clock()
        if throttle and now - self._last_meta_wall < 1.0:
            return
        self._last_meta_wall = now
        self.meta["counts"] = {"episodes": len(self._episodes), "frames": self._rows_written}
        write_json_atomic(self.path / META_NAME, self.meta)

    def _check_open(self) -> None:
        if self._closed:
            raise RecorderError(f"{self.path}: recorder is closed")

    # -- close ----------------------------------------------------------------------------------
    def close(self) -> None:
        """Flush, compact the chunks into ``data.parquet``, mark the log complete (idempotent)."""
        if self._closed:
            return
        done = False
        try:
            if self._episode >= 0 and "frames" not in self._episodes[-1]:
                self.end_episode()
            self.flush()
            if self.compact_on_close:
                self._compact()
            done = True
        finally:
            self._closed = True
            _OPEN.discard(self)
            # A flush or compaction that failed leaves the log "recording": the reader then
            # says it is incomplete instead of a complete log that silently lacks rows.
            if done:
                self.meta["status"] = "complete"
            self._write_meta()

    def _compact(self, row_group_rows: int = 65536) -> None:
        chunk_dir = self.path / CHUNK_DIR
        chunks = sorted(chunk_dir.glob("chunk-*.parquet"))
        final = self.path / COMPACT_NAME
        tmp = final.with_name(final.name + ".tmp")
        # Stream chunk by chunk (a dataset's episodes log does not fit in memory comfortably),
        # regrouping the small chunks into row groups of a useful size.
        with pq.ParquetWriter(tmp, self._arrow_schema, compression=COMPRESSION) as w:
            pending: list[pa.Table] = []
            n = 0
            for c in chunks:
                t = pq.read_table(c, schema=self._arrow_schema)
                pending.append(t)
                n += t.num_rows
                if n >= row_group_rows:
                    w.write_table(pa.concat_tables(pending), row_group_size=row_group_rows)
                    pending, n = [], 0
            if pending or not chunks:
                table = pa.concat_tables(pending) if pending else self._arrow_schema.empty_table()
                w.write_table(table, row_group_size=row_group_rows)
        os.replace(tmp, final)
        shutil.rmtree(chunk_dir)


__all__ = [
    "COMPACT_NAME",
    "DEFAULT_FLUSH_ROWS",
    "META_NAME",
    "N_POSE",
    "RecorderError",
    "RowBuffer",
    "RunRecorder",
    "sim_row",
    "tactile_counts",
    "tick_row",
    "write_json_atomic",
]

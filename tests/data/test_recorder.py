"""The run-log recorder and reader: round trip, chunked flushes, kill -9, schema checks."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from agpt.data.reader import LogSchemaError, read_log, read_meta
from agpt.data.recorder import RecorderError, RunRecorder
from agpt.data.schema import SCHEMA_VERSION, Column

EXTRA = (
    Column("core.score", "float64", "log-lik", "stability score"),
    Column("core.dtheta", "float32", "0..1000", "policy correction", float("nan")),
    Column("timing.tick_us", "int32", "us", "tick duration", 0),
)


def _rows(n: int, seed: int) -> list[dict[str, Any]]:
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        out.append(
            {
                "timestamp": i / 160.0,
                "observation.tactile": rng.integers(0, 4096, 32).astype(np.uint16),
                "observation.tactile_seq": i & 0xFFFF,
                "observation.tactile_t_us": i * 6250,
                "observation.opening": int(rng.integers(0, 1001)),
                "observation.force": int(rng.integers(0, 1001)),
                "observation.force_n": float(np.float32(rng.uniform(0, 20))),
                "observation.pose": rng.normal(size=7),
                "action.opening": int(rng.integers(0, 1001)),
                "action.speed": 500,
                "action.force": 300,
                "action.sent": bool(i % 3 == 0),
                "phase": ["approach", "close", "hold"][i % 3],
                "label.stable": int(rng.integers(-1, 2)),
                "core.score": float(rng.normal()),
                "timing.tick_us": int(rng.integers(0, 5000)),
            }
        )
    return out


def test_round_trip_identical(tmp_path: Path) -> None:
    rows = [_rows(130, 1), _rows(45, 2)]
    with RunRecorder(tmp_path / "run", extra_columns=EXTRA, seed=7, object_name="jar") as rec:
        for ep in rows:
            rec.begin_episode(note="x")
            for r in ep:
                rec.append(r)
            rec.end_episode()
    log = read_log(tmp_path / "run")
    assert log.complete
    assert log.meta["schema_version"] == SCHEMA_VERSION
    assert log.meta["fps"] == 160 and log.meta["seed"] == 7 and log.meta["object"] == "jar"
    assert log.meta["counts"] == {"episodes": 2, "frames": 175}
    assert [e["frames"] for e in log.meta["episodes"]] == [130, 45]
    assert {c["name"] for c in log.meta["columns"]} >= {"core.score", "timing.tick_us"}
    t = log.table
    assert t.num_rows == 175
    assert t.schema.field("observation.tactile").type == pa.list_(pa.uint16(), 32)
    assert t.schema.field("observation.pose").type == pa.list_(pa.float64(), 7)
    flat = [r for ep in rows for r in ep]
    ep_idx = t.column("episode_index").to_numpy()
    fr_idx = t.column("frame_index").to_numpy()
    assert ep_idx.tolist() == [0] * 130 + [1] * 45
    assert fr_idx.tolist() == list(range(130)) + list(range(45))
    tact = np.asarray(t.column("observation.tactile").combine_chunks().flatten()).reshape(-1, 32)
    pose = np.asarray(t.column("observation.pose").combine_chunks().flatten()).reshape(-1, 7)
    for i, r in enumerate(flat):
        assert np.array_equal(tact[i], r["observation.tactile"])
        assert np.array_equal(pose[i], r["observation.pose"])
    for name in (
        "timestamp",
        "observation.opening",
        "observation.force",
        "observation.force_n",
        "action.opening",
        "action.sent",
        "phase",
        "label.stable",
        "core.score",
        "timing.tick_us",
    ):
        got = t.column(name).to_pylist()
        assert got == [r[name] for r in flat], name
    # Defaults fill what a row leaves out.
    assert np.isnan(t.column("core.dtheta").to_numpy()).all()
    assert set(t.column("label.segment").to_pylist()) == {""}
    # Closed log: compacted into one file.
    assert [f.name for f in log.files] == ["data.parquet"]


def test_rows_refused_with_clear_errors(tmp_path: Path) -> None:
    with RunRecorder(tmp_path / "r", extra_columns=EXTRA) as rec:
        row = _rows(1, 0)[0]
        with pytest.raises(RecorderError, match=r"'core\.unknown' is not in the log schema"):
            rec.append({**row, "core.unknown": 1.0})
        del row["observation.opening"]
        with pytest.raises(RecorderError, match=r"misses required column 'observation\.opening'"):
            rec.append(row)
        rec.append(_rows(1, 0)[0])  # buffers stayed rectangular
    assert read_log(tmp_path / "r").table.num_rows == 1
    with pytest.raises(ValueError, match="lower-case dotted"):
        Column("Core Score", "float64")
    with pytest.raises(ValueError, match="unknown column type"):
        Column("core.x", "float128")


def test_flushes_every_half_second_of_rows(tmp_path: Path) -> None:
    rec = RunRecorder(tmp_path / "r", flush_interval_s=1e9)
    for r in _rows(200, 3):
        rec.append({k: v for k, v in r.items() if not k.startswith(("core.", "timing."))})
    chunks = sorted((tmp_path / "r" / "data").glob("chunk-*.parquet"))
    assert len(chunks) == 2  # 160 rows on disk, 40 in memory
    # Readable while the recorder is still open (what a crash would leave).
    assert read_log(tmp_path / "r").table.num_rows == 160
    rec.close()
    assert read_log(tmp_path / "r").table.num_rows == 200


_WRITER = textwrap.dedent(
    """
    import signal, sys, numpy as np
    from agpt.data.recorder import RunRecorder
    # Ctrl-C as in a terminal, whatever this process inherited: a test runner started in the
    # background by a non-interactive shell passes SIGINT on ignored, and Python then installs
    # no KeyboardInterrupt handler (the writer ran on after the signal, and the test hung).
    signal.signal(signal.SIGINT, signal.default_int_handler)
    rec = RunRecorder(sys.argv[1], source="hw")
    i = 0
    while True:
        rec.append({
            "timestamp": i / 160.0,
            "observation.tactile": np.full(32, i % 4096, dtype=np.uint16),
            "observation.opening": i % 1000, "observation.force": 0,
            "observation.force_n": 0.0, "observation.pose": np.zeros(7),
            "action.opening": 0, "action.speed": 0, "action.force": 0,
            "action.sent": False, "phase": "hold",
        })
        i += 1
        print(i, flush=True)
    """
)


def test_kill_9_leaves_a_readable_log(tmp_path: Path) -> None:
    """SIGKILL mid-run: every flushed chunk is readable, at most 80 rows (0.5 s) are lost."""
    out = tmp_path / "killed"
    proc = subprocess.Popen(
        [sys.executable, "-c", _WRITER, str(out)], stdout=subprocess.PIPE, text=True
    )
    assert proc.stdout is not None
    appended = 0
    deadline = time.monotonic() + 30.0
    while appended < 1000 and time.monotonic() < deadline:
        line = proc.stdout.readline()
        if not line:
            break
        appended = int(line)
    os.kill(proc.pid, signal.SIGKILL)
    rest = proc.stdout.read().split()  # lines already written before the kill
    proc.wait()
    if rest:
        appended = int(rest[-1])
    assert proc.returncode == -signal.SIGKILL
    assert appended >= 1000
    log = read_log(out)
    assert not log.complete  # never closed ...
    n = log.table.num_rows  # ... yet readable
    assert appended - 80 <= n <= appended, (appended, n)
    assert log.table.column("frame_index").to_pylist() == list(range(n))
    # Lost time at most half a second of ticks.
    assert (appended - n) / 160.0 <= 0.5


def test_ctrl_c_closes_the_log(tmp_path: Path) -> None:
    """SIGINT (Ctrl-C) mid-run: the interpreter exits through atexit, which closes the log."""
    out = tmp_path / "interrupted"
    proc = subprocess.Popen(
        [sys.executable, "-c", _WRITER, str(out)], stdout=subprocess.PIPE, text=True
    )
    assert proc.stdout is not None
    for _ in range(300):
        proc.stdout.readline()
    proc.send_signal(signal.SIGINT)
    # Read the rest through proc.stdout itself: readline() has already pulled lines past the
    # 300th into its buffer, which communicate(timeout=...) would skip (it reads the pipe's
    # descriptor), losing the rows' numbers. A timer kills a writer that does not stop.
    watchdog = threading.Timer(60.0, proc.kill)
    watchdog.start()
    try:
        text = proc.stdout.read()
        proc.wait()
    finally:
        watchdog.cancel()
    if proc.returncode == -signal.SIGKILL:
        pytest.fail("the writer did not stop within 60 s of Ctrl-C")
    rest = text.split()
    log = read_log(out)
    assert log.complete  # nothing lost, compacted
    last = int(rest[-1]) if rest else 300
    assert last <= log.table.num_rows <= last + 1  # the row being appended when interrupted


def test_wrong_schema_version_is_refused(tmp_path: Path) -> None:
    with RunRecorder(tmp_path / "r") as rec:
        rec.append({k: v for k, v in _rows(1, 0)[0].items() if not k.startswith(("core", "tim"))})
    meta_path = tmp_path / "r" / "meta.json"
    meta = json.loads(meta_path.read_text())
    meta["schema_version"] = 99
    meta_path.write_text(json.dumps(meta))
    with pytest.raises(LogSchemaError) as exc:
        read_meta(tmp_path / "r")
    msg = str(exc.value)
    assert str(meta_path) in msg and "99" in msg and f"expected {SCHEMA_VERSION}" in msg
    with pytest.raises(LogSchemaError, match="schema version 99"):
        read_log(tmp_path / "r")


def test_foreign_or_incomplete_parquet_is_refused(tmp_path: Path) -> None:
    f = tmp_path / "foreign.parquet"
    pq.write_table(pa.table({"episode_index": [0], "frame_index": [0]}), f)
    with pytest.raises(LogSchemaError, match=r"foreign.parquet: no 'agpt.schema_version'"):
        read_log(f)
    with RunRecorder(tmp_path / "r") as rec:
        rec.append({k: v for k, v in _rows(1, 0)[0].items() if not k.startswith(("core", "tim"))})
    data = tmp_path / "r" / "data.parquet"
    t = pq.read_table(data)
    t = t.drop_columns(["observation.opening"])
    pq.write_table(t, data)  # keeps the schema metadata, loses a column
    with pytest.raises(LogSchemaError, match=r"data.parquet: missing column 'observation.opening'"):
        read_log(tmp_path / "r")
    with pytest.raises(LogSchemaError, match="no such log"):
        read_log(tmp_path / "nothing")


def test_a_row_cut_short_by_ctrl_c_is_left_out_not_every_row(tmp_path: Path) -> None:
    """A KeyboardInterrupt inside append() leaves the last row half in the buffer's columns;
    the flush at close keeps the whole rows before it (the columns used to go ragged, the
    flush failed inside atexit and the buffered rows were lost from a log marked complete)."""
    rec = RunRecorder(tmp_path / "r", flush_interval_s=1e9)
    rows = [
        {k: v for k, v in r.items() if not k.startswith(("core.", "timing."))} for r in _rows(3, 1)
    ]
    for r in rows:
        rec.append(r)
    first = next(iter(rec._buf.columns))
    rec._buf.columns[first].append(rec._buf.columns[first][-1])  # what the interrupt leaves
    rec.close()
    log = read_log(tmp_path / "r")
    assert log.complete and log.table.num_rows == 3


def test_a_close_that_fails_does_not_mark_the_log_complete(tmp_path: Path) -> None:
    rec = RunRecorder(tmp_path / "r", flush_interval_s=1e9)
    for r in _rows(3, 2):
        rec.append({k: v for k, v in r.items() if not k.startswith(("core.", "timing."))})

    def disk_full() -> None:
        raise OSError(28, "No space left on device")

    rec._compact = disk_full  # type: ignore[method-assign]
    with pytest.raises(OSError, match="No space left"):
        rec.close()
    log = read_log(tmp_path / "r")
    assert not log.complete  # says so, instead of a complete log that lacks rows
    assert log.table.num_rows == 3  # the flushed chunk is still there

"""The controller's run log on disk: the recorder's format (``agpt.data``), written while it runs.

The loop fills preallocated columns (:class:`~agpt.control.runlog.TickLog`); a background thread
takes the rows finished since its last look every ``flush_s`` and hands them to
:class:`agpt.data.recorder.RunRecorder`, which writes each batch as a complete Parquet chunk. So
the tick path does no file I/O, and a crash or Ctrl-C loses at most the last ``flush_s`` of ticks.
"""

from __future__ import annotations

import math
import threading
from pathlib import Path
from typing import Any

import numpy as np

from agpt.control.loop import Controller
from agpt.control.runlog import CONTROLLER_COLUMNS
from agpt.control.states import STATE_CODES
from agpt.data.schema import N_POSE, N_TACTILE

_NAMES = {v: k.value for k, v in STATE_CODES.items()}


class RunLogWriter:
    """Streams a controller's ticks to a run log; use as a context manager around ``run``."""

    def __init__(self, ctrl: Controller, path: Path, *, flush_s: float = 0.5, **meta: Any) -> None:
        from agpt.data.recorder import RunRecorder

        self.ctrl = ctrl
        self.path = Path(path)
        self.flush_s = flush_s
        self._sim = bool(ctrl.log.sim_columns)
        self.recorder = RunRecorder(
            self.path,
            extra_columns=CONTROLLER_COLUMNS,
            sim=self._sim,
            overwrite=True,
            info={"writer": "agpt-controller"},
            **meta,
        )
        self.recorder.begin_episode()
        self._done = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="agpt-runlog", daemon=True)
        self._lock = threading.Lock()

    def __enter__(self) -> RunLogWriter:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _loop(self) -> None:
        while not self._stop.wait(self.flush_s):
            self.write_pending()

    def write_pending(self) -> None:
        """Write the rows finished since the last call (thread-safe)."""
        with self._lock:
            n = self.ctrl.log.n  # rows < n are complete; the loop only writes row n onwards
            if n > self._done:
                self.recorder.write_rows(self._table(self._done, n))
                self._done = n

    def close(self) -> Path:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=5.0)
        self.write_pending()
        self.recorder.end_episode()
        self.recorder.close()
        return self.path

    def _table(self, a: int, b: int) -> Any:
        import pyarrow as pa

        log = self.ctrl.log
        cols = log.columns(a, b)
        n = b - a
        t0 = float(log.f64["timestamp"][0])
        data: dict[str, Any] = {
            "episode_index": np.zeros(n, np.int64),
            "frame_index": cols["frame_index"],
            "timestamp": cols["timestamp"] - t0,
            "observation.tactile": pa.FixedSizeListArray.from_arrays(
                pa.array(cols["observation.tactile"].reshape(-1)), N_TACTILE
            ),
            "observation.pose": pa.FixedSizeListArray.from_arrays(
                pa.array(cols["observation.pose"].reshape(-1)), N_POSE
            ),
            "action.sent": cols["action.sent"].astype(bool),
            "arm.moving": cols["arm.moving"].astype(bool),
            "phase": [_NAMES[int(c)] for c in cols["fsm.state"]],
            "label.stable": np.full(n, -1, np.int8),
            "label.segment": [""] * n,
            "label.target_opening": np.full(n, -1, np.int16),
            "label.dtheta": np.full(n, math.nan, np.float32),
            "label.dforce_n": np.full(n, math.nan, np.float32),
        }
        for name in self.recorder.schema.names:
            if name in data:
                continue
            if name in cols:
                data[name] = cols[name]
            elif name.startswith("sim."):
                data[name] = np.full(n, math.nan, np.float32)  # not part of SimTruth.as_columns
            else:
                raise KeyError(f"run log column {name!r} has no source in the tick log")
        return pa.table({k: data[k] for k in self.recorder.schema.names})


def write_run_log(ctrl: Controller, path: Path) -> Path:
    """Write a finished run's whole tick log (when it was not streamed); returns the directory."""
    w = RunLogWriter(ctrl, path)
    return w.close()

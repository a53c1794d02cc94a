"""The controller's run log on disk: the recorder's format (``agpt.data``), written while it runs.

The loop fills preallocated columns (:class:`~agpt.control.runlog.TickLog`); a background thread
takes the rows finished since its last look every ``flush_s`` and hands them to
:class:`agpt.data.recorder.RunRecorder`, which writes each batch as a complete Parquet chunk. So
the tick path does no file I/O, and a crash or Ctrl-C loses at most the last ``flush_s`` of ticks.

``meta.json`` carries what the run depended on beyond its rows, so that ``agpt-replay`` needs
nothing but the log (:func:`run_meta`, the ``controller`` key): the configuration, the gripper's
mechanics and profile, the object's width and the openings derived from it, when the place was
asked for (``release_tick``), and the models' paths and SHA-256 hashes.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
import shutil
import threading
from pathlib import Path
from typing import Any

import numpy as np

from agpt.control.loop import Controller
from agpt.control.runlog import CONTROLLER_COLUMNS
from agpt.control.states import STATE_CODES
from agpt.data.schema import N_POSE, N_TACTILE

_NAMES = {v: k.value for k, v in STATE_CODES.items()}


WRITER = "agpt-controller"


def file_sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def run_meta(ctrl: Controller, *, object_width_mm: float | None = None) -> dict[str, Any]:
    """What a replay of ``ctrl``'s run needs beyond the rows (``meta.json``'s ``controller``).

    ``object_width_mm``: the width the controller was given; without it, the simulator's
    object's, else it is read back from the pre-grasp opening (the openings themselves are
    kept exactly, so the replay does not depend on that arithmetic)."""
    gripper = ctrl.backend.gripper
    stroke_mm = float(gripper.stroke_mm)
    max_force_n = float(getattr(gripper, "max_force_n", ctrl.grip.max_force_n))
    profile = getattr(gripper, "profile", None) or getattr(
        getattr(gripper, "driver", None), "profile", None
    )
    fsm = ctrl.fsm
    gentle = bool(ctrl._gentle_touch)
    if object_width_mm is None and gentle:
        world = getattr(ctrl.backend, "world", None)
        if world is not None:
            object_width_mm = float(world.object.width_mm)
        elif fsm.pregrasp_opening < 1000.0:
            object_width_mm = (
                fsm.pregrasp_opening * stroke_mm / 1000.0 - ctrl.cfg.pregrasp_margin_mm
            )
        else:
            object_width_mm = fsm.slow_opening * stroke_mm / 1000.0 - ctrl.cfg.contact_zone_mm
    models = {}
    for kind, model in (
        ("stability", ctrl.engine.stability),
        ("adaptation", ctrl.engine.policy),
        ("initial_grasp", ctrl.engine.grasp),
    ):
        path = model.path
        models[kind] = {
            "path": None if path is None else str(path),
            "sha256": None if path is None or not Path(path).is_file() else file_sha256(path),
        }
    return {
        "config": dataclasses.asdict(ctrl.cfg),
        "gripper": {
            "profile": getattr(profile, "name", None),
            "max_force_n": max_force_n,
            "stroke_mm": stroke_mm,
        },
        "object_width_mm": object_width_mm,
        "pregrasp_opening": float(fsm.pregrasp_opening),
        "slow_opening": float(fsm.slow_opening),
        "calibration_ticks": int(ctrl.calibration_ticks),
        "release_tick": None,
        "models": models,
    }


class RunLogWriter:
    """Streams a controller's ticks to a run log; use as a context manager around ``run``.

    A run that raised before its first tick (a port that did not open) leaves no log behind:
    an empty directory marked complete would read as a run. One that raised later keeps its
    rows, with the error in ``meta.json``."""

    def __init__(
        self,
        ctrl: Controller,
        path: Path,
        *,
        flush_s: float = 0.5,
        object_width_mm: float | None = None,
        **meta: Any,
    ) -> None:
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
            # max_force_n: what the dataset builder reads for label.dforce_n (a run corrected
            # by a person, agpt.demo.takeover, is a demonstration).
            info={"writer": WRITER, "max_force_n": ctrl.shell.max_force_n},
            **meta,
        )
        self.recorder.meta["controller"] = run_meta(ctrl, object_width_mm=object_width_mm)
        # The first conversion of this table's columns happens now, before the run (see
        # RunRecorder.warm_up: a first flush during the run stalled the tactile reader).
        self.recorder.warm_up(self._table(0, 0))
        self.recorder.begin_episode()
        self._done = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="agpt-runlog", daemon=True)
        self._lock = threading.Lock()
        self._closed = False
        # What a tick read that the tick log does not see: the gripper state's age, the load
        # cue (the summary's "no_load" reads it), and the tick the place was first asked for.
        # Set right after the tick's row (see write_pending).
        self._age = ctrl.log.f64["replay.gripper_age_s"]
        self._shift = ctrl.log.f64["load.shift_mm"]
        self._raw_shift = ctrl.log.f64["load.raw_shift_mm"]
        # The learned grip's probe inputs as its core call read them (float32 in the features):
        # a grip layout's last two inputs; NaN on the other layouts.
        self._anchor_n = ctrl.log.f64["shell.anchor_n"]
        self._anchor_shift = ctrl.log.f64["shell.anchor_shift_mm"]
        self._teacher = ctrl.log.f64["shell.teacher_n"]
        self._grip_x = ctrl.features.policy_x if ctrl.features.layout.grip else None
        ctrl.on_tick.append(self._after_tick)
        #: What the episode's meta.json entry gets at the close (e.g. a takeover's ``marks``).
        self.episode_info: dict[str, Any] = {}

    def _after_tick(self, ctrl: Controller) -> None:
        """Real-time: after the row of the tick just run (row n - 1)."""
        k = ctrl.log.n - 1
        if k < 0:
            return
        self._age[k] = ctrl.backend.gripper.state_age_s()
        self._shift[k] = ctrl.fsm.inputs.load_shift_mm
        self._raw_shift[k] = ctrl.load.raw_shift_mm
        if self._grip_x is not None:
            self._anchor_shift[k] = self._grip_x[-2]
            self._anchor_n[k] = self._grip_x[-1]
            teacher = ctrl.shell.teacher_n
            self._teacher[k] = math.nan if teacher is None else teacher
        m = self.recorder.meta["controller"]
        if m["release_tick"] is None and ctrl.fsm.inputs.release_requested:
            m["release_tick"] = int(ctrl.log.i64["frame_index"][k])

    def __enter__(self) -> RunLogWriter:
        self._thread.start()
        return self

    def __exit__(self, exc_type: object, exc: object, tb: object) -> None:
        if exc is not None and self.ctrl.log.n == 0:
            self.discard()
            return
        if exc is not None:
            self.recorder.meta["error"] = f"{type(exc).__name__}: {exc}"
        self.close()

    def _loop(self) -> None:
        while not self._stop.wait(self.flush_s):
            self.write_pending()

    def write_pending(self, *, final: bool = False) -> None:
        """Write the rows finished since the last call (thread-safe). While the run goes on,
        the newest row is left for the next call: the tick hook fills its last fields after
        the loop has counted it."""
        with self._lock:
            n = self.ctrl.log.n  # rows < n are recorded; the loop only writes row n onwards
            if not final:
                n -= 1
            if n > self._done:
                self.recorder.write_rows(self._table(self._done, n))
                self._done = n

    def _stop_thread(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=5.0)
        if self._after_tick in self.ctrl.on_tick:
            self.ctrl.on_tick.remove(self._after_tick)

    def close(self) -> Path:
        if self._closed:
            return self.path
        self._closed = True
        self._stop_thread()
        self.write_pending(final=True)
        self.recorder.end_episode(**self.episode_info)
        self.recorder.close()
        return self.path

    def discard(self) -> None:
        """No tick ran: close the recorder and remove the log."""
        if self._closed:
            return
        self._closed = True
        self._stop_thread()
        self.recorder.close()
        shutil.rmtree(self.path, ignore_errors=True)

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
    """Write a finished run's whole tick log (when it was not streamed); returns the directory.
    (A replay of it does not see the gripper state's age, which only a streamed log records.)"""
    w = RunLogWriter(ctrl, path)
    return w.close()

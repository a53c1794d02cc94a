"""Replay a controller run log through the controller: the same features, core calls and
decisions, offline and deterministic (regression tests, debugging a hardware run).

    agpt-replay runs/sim_wine_bottle_adapt_seed0      # the command: agpt.cli.replay

The recorded observations (:class:`agpt.data.replay.ReplayBackend`, one row per tick) drive a
fresh :class:`~agpt.control.loop.Controller`; its commands are recorded, never executed, and
compared with what the run sent. A controller log carries what else the run depended on in its
``meta.json`` (``controller``: the configuration, the gripper, the object's width and the
openings from it, the tick the place was asked for, the models' hashes; written by
:mod:`agpt.control.runlog_io`), and the replay takes all of it from there.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from agpt.control.config import ControllerConfig, parse_config
from agpt.control.loop import Controller
from agpt.control.runlog_io import WRITER, file_sha256
from agpt.control.summary import EpisodeSummary
from agpt.core import TickEngine
from agpt.data.replay import ReplayBackend, ReplayError


@dataclass
class ReplayPlan:
    """What the replay is built from: the recorded run's (meta.json) unless overridden."""

    cfg: ControllerConfig
    object_width_mm: float | None = None
    openings: tuple[float, float] | None = None  # pregrasp, slow: exactly as the run had them
    release_at_s: float | None = None
    calibration_ticks: int = 16
    #: Differences between the run's models and the replay's, one line each.
    model_mismatches: list[str] = field(default_factory=list)


def plan_replay(
    backend: ReplayBackend,
    engine: TickEngine,
    cfg: ControllerConfig | None = None,
    *,
    release_at_s: float | None = None,
    where: str = "log",
) -> ReplayPlan:
    """The recorded run's settings (``backend.meta``); ``cfg`` and ``release_at_s`` override
    them (for logs written before meta.json carried them)."""
    meta = backend.meta
    writer = (meta.get("info") or {}).get("writer")
    if writer is not None and writer != WRITER:
        raise ReplayError(
            f"{where}: written by {writer}, not {WRITER}: its commands are a demonstrator's, "
            "and agpt-replay compares a controller's (agpt-dataset build reads such logs)"
        )
    rec: dict[str, Any] = meta.get("controller") or {}
    if cfg is None:
        cfg = (
            parse_config(rec["config"], f"{where}/meta.json controller.config")
            if "config" in rec
            else ControllerConfig()
        )
    plan = ReplayPlan(cfg=cfg, calibration_ticks=int(rec.get("calibration_ticks", 16)))
    plan.object_width_mm = rec.get("object_width_mm")
    if plan.object_width_mm is not None and "pregrasp_opening" in rec:
        plan.openings = (float(rec["pregrasp_opening"]), float(rec["slow_opening"]))
    if release_at_s is not None:
        plan.release_at_s = release_at_s
    elif rec.get("release_tick") is not None:
        # Asked for before the tick with that frame index: the row's own clock reading.
        tick = int(rec["release_tick"])
        ep = backend._ep
        rows = [i for i in range(ep.n) if int(ep.frame_index[i]) == tick]
        if not rows:
            raise ReplayError(f"{where}/meta.json: release_tick {tick} is not a row of the log")
        plan.release_at_s = float(ep.clock[rows[0]])
    for kind, model in (
        ("stability", engine.stability),
        ("adaptation", engine.policy),
        ("initial_grasp", engine.grasp),
    ):
        want = ((rec.get("models") or {}).get(kind) or {}).get("sha256")
        path = model.path
        have = file_sha256(Path(path)) if path is not None and Path(path).is_file() else None
        if want is not None and have != want:
            plan.model_mismatches.append(
                f"{kind}: replayed with {path} (sha256 {str(have)[:12]}), the run had "
                f"{rec['models'][kind].get('path')} (sha256 {want[:12]})"
            )
    return plan


def replay_run(
    path: str | Path,
    engine: TickEngine,
    cfg: ControllerConfig | None = None,
    *,
    release_at_s: float | None = None,
) -> tuple[Controller, EpisodeSummary]:
    """Replay with the run's configuration and task requests (from its meta.json; ``cfg`` and
    ``release_at_s`` override them)."""
    ctrl, summary, _ = replay_with_plan(path, engine, cfg, release_at_s=release_at_s)
    return ctrl, summary


def replay_with_plan(
    path: str | Path,
    engine: TickEngine,
    cfg: ControllerConfig | None = None,
    *,
    release_at_s: float | None = None,
) -> tuple[Controller, EpisodeSummary, ReplayPlan]:
    backend = ReplayBackend.open(path)
    plan = plan_replay(backend, engine, cfg, release_at_s=release_at_s, where=str(path))
    n = len(backend)
    ctrl = Controller(
        backend,
        engine,
        plan.cfg,
        object_width_mm=plan.object_width_mm,
        max_ticks=n + 16,
        calibration_ticks=plan.calibration_ticks,
    )
    if plan.openings is not None:
        ctrl.fsm.pregrasp_opening, ctrl.fsm.slow_opening = plan.openings
    summary = ctrl.run(1e9, release_at_s=plan.release_at_s, stop=lambda c: backend.done)
    return ctrl, summary, plan


def command_differences(ctrl: Controller) -> list[int]:
    """Frame indices where the replayed controller sent something other than the recorded run
    (or sent where it did not, or did not where it did)."""
    backend = ctrl.backend
    assert isinstance(backend, ReplayBackend)
    given = {r.frame_index: r for r in backend.compare_commands()}
    t = backend.table
    sent = t.column("action.sent").to_numpy(zero_copy_only=False)
    frames = t.column("frame_index").to_numpy()
    diffs = [int(f) for f, s in zip(frames, sent, strict=True) if bool(s) != (int(f) in given)]
    diffs += [f for f, r in given.items() if r.recorded_sent and r.given != r.recorded]
    return sorted(set(diffs))

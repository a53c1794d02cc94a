"""Replay a controller run log through the controller: the same features, core calls and
decisions, offline and deterministic (regression tests, debugging a hardware run).

    agpt-replay runs/sim_wine_bottle_adapt_seed0      # the command: agpt.cli.replay

The recorded observations (:class:`agpt.data.replay.ReplayBackend`, one row per tick) drive a
fresh :class:`~agpt.control.loop.Controller`; its commands are recorded, never executed, and
compared with what the run sent.
"""

from __future__ import annotations

from pathlib import Path

from agpt.control.config import ControllerConfig
from agpt.control.loop import Controller
from agpt.control.summary import EpisodeSummary
from agpt.core import TickEngine
from agpt.data.replay import ReplayBackend


def replay_run(
    path: str | Path,
    engine: TickEngine,
    cfg: ControllerConfig | None = None,
    *,
    release_at_s: float | None = None,
) -> tuple[Controller, EpisodeSummary]:
    """Replay with the run's configuration and task requests (the release time, if any)."""
    backend = ReplayBackend.open(path)
    n = len(backend)
    ctrl = Controller(backend, engine, cfg or ControllerConfig(), max_ticks=n + 16)
    summary = ctrl.run(1e9, release_at_s=release_at_s, stop=lambda c: backend.done)
    return ctrl, summary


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

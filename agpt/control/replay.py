"""Replay a controller run log through the controller: the same features, core calls and
decisions, offline and deterministic (regression tests, debugging a hardware run).

    agpt-replay runs/sim_wine_bottle_adapt_seed0      # python -m agpt.control.replay LOG

The recorded observations drive a fresh :class:`~agpt.control.loop.Controller`; its commands are
recorded, never executed, and compared with what the run sent.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from agpt.control.backend import Backend
from agpt.control.config import ControllerConfig, load_config
from agpt.control.loop import Controller
from agpt.control.summary import EpisodeSummary
from agpt.core import TickEngine
from agpt.hardware.base import ArmPose, Pose


class _ReplayArm(ArmPose):
    """The recorded pose, and whether the arm was moving (the guards read it)."""

    def __init__(self, inner: ArmPose, moving: np.ndarray, index: object) -> None:
        self._inner = inner
        self._moving = moving
        self._index = index

    def read_pose(self) -> Pose:
        return self._inner.read_pose()

    def is_moving(self) -> bool:
        i = int(self._index.index)  # type: ignore[attr-defined]
        return bool(self._moving[i]) if 0 <= i < len(self._moving) else False


class ReplayControlBackend(Backend):
    """A recorded run as the controller's backend (lock-step: one row per tick)."""

    lockstep = True

    def __init__(self, path: str | Path, episode: int | None = None) -> None:
        from agpt.data.reader import read_log
        from agpt.data.replay import ReplayBackend

        self.replay = ReplayBackend.open(path, episode=episode)
        self.replay_path = Path(path)
        table = read_log(path).table
        ep = table.column("episode_index").to_numpy()
        chosen = int(ep[0]) if episode is None else episode
        order = np.flatnonzero(ep == chosen)
        if "arm.moving" in table.column_names:
            moving = table.column("arm.moving").to_numpy(zero_copy_only=False)[order]
        else:
            moving = np.zeros(len(order), dtype=bool)
        self.gripper = self.replay.gripper
        self.tactile = self.replay.tactile
        self.arm = _ReplayArm(self.replay.arm, moving, self.replay)
        self._finished = False

    def connect(self) -> None:
        self.replay.connect()
        self.replay.tick()

    def now_s(self) -> float:
        return float(self.replay.t_s)

    def advance(self, period_s: float) -> None:
        if self.replay.done:
            self._finished = True  # the last row has been served and stepped
        else:
            self.replay.tick()

    @property
    def done(self) -> bool:
        return self._finished


def replay_run(
    path: str | Path,
    engine: TickEngine,
    cfg: ControllerConfig | None = None,
    *,
    release_at_s: float | None = None,
) -> tuple[Controller, EpisodeSummary]:
    """Replay with the run's configuration and task requests (the release time, if any)."""
    backend = ReplayControlBackend(path)
    n = len(backend.replay)
    ctrl = Controller(backend, engine, cfg or ControllerConfig(), max_ticks=n + 16)
    summary = ctrl.run(1e9, release_at_s=release_at_s, stop=lambda c: backend.done)
    return ctrl, summary


def main(argv: Sequence[str] | None = None) -> int:
    from agpt.core import MODELS_DIR, ModelError

    p = argparse.ArgumentParser(prog="agpt-replay", description=__doc__.splitlines()[0])
    p.add_argument("log", type=Path, help="a run log directory written by agpt-controller")
    p.add_argument("--models", type=Path, default=MODELS_DIR)
    p.add_argument("--config", type=Path, help="the run's [controller] TOML, if it had one")
    p.add_argument("--no-adapt", action="store_true")
    p.add_argument("--release-at", type=float, help="the run's --release-at, if it had one")
    args = p.parse_args(argv)
    try:
        from agpt.control.episode import load_engine

        cfg = load_config(args.config) if args.config else ControllerConfig()
        if args.no_adapt:
            cfg = cfg.replace(adapt=False)
        ctrl, summary = replay_run(
            args.log, load_engine(args.models), cfg, release_at_s=args.release_at
        )
    except (ModelError, ValueError, OSError) as exc:
        print(f"agpt-replay: error: {exc}", file=sys.stderr)
        return 2
    print(summary.format())
    diffs = command_differences(ctrl)
    print(f"ticks where the commands differ from the recorded run: {len(diffs)}")
    return 0 if not diffs else 1


def command_differences(ctrl: Controller) -> list[int]:
    """Frame indices where the replayed controller sent something other than the recorded run
    (or sent where it did not, or did not where it did)."""
    backend = ctrl.backend
    assert isinstance(backend, ReplayControlBackend)
    given = {r.frame_index: r for r in backend.replay.compare_commands()}
    from agpt.data.reader import read_log

    t = read_log(backend.replay_path).table
    sent = t.column("action.sent").to_numpy(zero_copy_only=False)
    frames = t.column("frame_index").to_numpy()
    diffs = [int(f) for f, s in zip(frames, sent, strict=True) if bool(s) != (int(f) in given)]
    diffs += [f for f, r in given.items() if r.recorded_sent and r.given != r.recorded]
    return sorted(set(diffs))


if __name__ == "__main__":
    raise SystemExit(main())

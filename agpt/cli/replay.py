"""``agpt-replay``: a controller run log replayed through a fresh controller, offline and
deterministic (:mod:`agpt.control.replay`); exits 1 when a tick's command differs from the
recorded run's::

    agpt-replay runs/sim_wine_bottle_adapt_seed0      # python -m agpt.cli.replay LOG
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from agpt.command_line import make_parser
from agpt.control.config import ControllerConfig, load_config
from agpt.control.replay import command_differences, replay_with_plan
from agpt.hardware.errors import HardwareError


def _parser(models_dir: Path) -> argparse.ArgumentParser:
    p = make_parser(
        "agpt-replay",
        "Replay a controller run log through the controller (offline, deterministic).",
    )
    p.add_argument("log", type=Path, help="a run log directory written by agpt-controller")
    p.add_argument("--models", type=Path, default=models_dir, help="directory of the model files")
    p.add_argument(
        "--config", type=Path, help="a [controller] TOML instead of the run's own (meta.json)"
    )
    p.add_argument(
        "--no-adapt", action="store_true", help="replay as hold-only (a log without its config)"
    )
    p.add_argument(
        "--release-at",
        type=float,
        help="request the place at this log time (s) instead of the run's own tick",
    )
    return p


def main(argv: Sequence[str] | None = None) -> int:
    from agpt.core import MODELS_DIR, ModelError

    p = _parser(MODELS_DIR)
    args = p.parse_args(argv)
    try:
        from agpt.control.episode import load_engine

        # The run's own configuration, gripper, width and release come from its meta.json;
        # these options override them (logs written before meta.json carried them).
        cfg = load_config(args.config) if args.config else None
        if args.no_adapt:
            cfg = (cfg or ControllerConfig()).replace(adapt=False)
        ctrl, summary, plan = replay_with_plan(
            args.log, load_engine(args.models), cfg, release_at_s=args.release_at
        )
    except (ModelError, HardwareError, ValueError, OSError) as exc:
        print(f"agpt-replay: error: {exc}", file=sys.stderr)
        return 2
    for line in plan.model_mismatches:
        print(f"agpt-replay: warning: models differ from the run's: {line}", file=sys.stderr)
    print(summary.format())
    diffs = command_differences(ctrl)
    print(f"ticks where the commands differ from the recorded run: {len(diffs)}")
    return 0 if not diffs else 1


if __name__ == "__main__":
    raise SystemExit(main())

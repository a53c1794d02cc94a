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
from agpt.control.replay import command_differences, replay_run


def _parser(models_dir: Path) -> argparse.ArgumentParser:
    p = make_parser(
        "agpt-replay",
        "Replay a controller run log through the controller (offline, deterministic).",
    )
    p.add_argument("log", type=Path, help="a run log directory written by agpt-controller")
    p.add_argument("--models", type=Path, default=models_dir, help="directory of the model files")
    p.add_argument("--config", type=Path, help="the run's [controller] TOML, if it had one")
    p.add_argument("--no-adapt", action="store_true", help="the run was a hold-only one")
    p.add_argument("--release-at", type=float, help="the run's --release-at, if it had one")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    from agpt.core import MODELS_DIR, ModelError

    p = _parser(MODELS_DIR)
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


if __name__ == "__main__":
    raise SystemExit(main())

"""agpt-dataset: the three training sets from demonstration run logs; LeRobot datasets.

    agpt-dataset build --logs runs/demos/ --out data/lab/
    agpt-dataset build --logs runs/cup-1 runs/cup-2 runs/jar-1 --out data/lab/ --overwrite
    agpt-dataset export --format lerobot --logs runs/demos/ --out lerobot/lab-demos
    agpt-dataset build --logs lerobot/lab-demos --out data/lab/

``--logs`` takes run logs (a directory with ``meta.json``) or directories holding them
(searched recursively, sorted): teleoperated on hardware or on the simulator
(``agpt-teleop``), or scripted trials (``agpt.demo.trial.record_trial``). Each episode is
labelled from its marks -- "grasp holds", "disturbance starts / ends", "slipped" and the
sensors' own (docs/data.md, agpt.demo.labels) -- by the same code ``tools/make_datasets.py``
labels the simulated trials with, so a set from the lab and one from the simulator are
interchangeable in ``agpt-train``. Writes ``out/{episodes,initial_grasp,stability,adaptation}``
and ``out/dataset_card.{md,json}``; nothing under those names until every log has been checked
and the build has finished. Exit status: 0 built (sets too small to train are reported), 2 a bad
log or bad arguments (the message names the log and what is missing; nothing written).

``export --format lerobot`` writes run logs (demonstrations, controller runs, simulated trials)
as one LeRobot v3.0 dataset (LeRobot's layout and field names; docs/data.md): LeRobot's
``LeRobotDataset(repo_id, root=DIR)`` opens it, and ``build --logs`` takes a LeRobot dataset root
like a log, so a set recorded or shared elsewhere trains the three models. Exit status as build.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, TextIO

from agpt.command_line import HelpFormatter, make_parser
from agpt.demo.datasets import (
    PAPER_COUNTS,
    SETS,
    BuildConfig,
    DatasetError,
    build_from_logs,
)


def summary_lines(card: Mapping[str, Any], out: Path) -> list[str]:
    """What a build prints: the counts against the paper's, what is too small, the card."""
    lines = [f"{s:14s} {card['counts'][s]:6d} points (paper {PAPER_COUNTS[s]})" for s in SETS]
    bal = card["label_balance"]["stability"]
    lines.append(
        f"stability labels: {bal.get('stable', 0)} stable, {bal.get('unstable', 0)} unstable; "
        "episodes: " + ", ".join(f"{k} {v}" for k, v in card["episode_outcomes"].items())
    )
    for w in card["too_small"]:
        lines.append(
            f"warning: too small to train: {w['set']}: {w['have']} {w['what']}, need at least "
            f"{w['need']} ({w['why']})"
        )
    if card.get("notes_total"):
        lines.append(f"{card['notes_total']} note(s) on the marks: see the card")
    lines.append(f"card: {out / 'dataset_card.md'}  ({card['time']['wall_s']:.1f} s)")
    return lines


def _exclude(spec: str | None) -> list[str]:
    if not spec:
        return []
    if spec in ("test", "train") or spec.endswith(".toml"):
        from agpt.sim.catalog import resolve_objects  # the simulator's catalogs

        return sorted(resolve_objects(spec))
    return [s for s in spec.split(",") if s]


def _parser() -> argparse.ArgumentParser:
    p = make_parser(
        "agpt-dataset",
        "The paper's three training sets from demonstration run logs",
        epilog=__doc__.split("\n\n", 1)[1] if __doc__ else None,
    )
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    b = sub.add_parser(
        "build",
        help="build the sets and the dataset card from run logs",
        description="Build the sets and the dataset card from run logs (docs/data.md).",
        formatter_class=HelpFormatter,
    )
    b.add_argument(
        "--logs", nargs="+", required=True, type=Path, metavar="DIR", help="run logs or folders"
    )
    b.add_argument("--out", required=True, type=Path, metavar="DIR", help="output directory")
    b.add_argument("--overwrite", action="store_true", help="replace the sets already in --out")
    b.add_argument(
        "--exclude-objects",
        metavar="NAMES|CATALOG",
        help="refuse logs of these objects: comma-separated names, or a catalog ('test', a "
        "TOML file) -- keep the objects you evaluate on out of training",
    )
    d = BuildConfig()
    pts = b.add_argument_group("points per segment (docs/data.md)")
    pts.add_argument(
        "--points-initial-grasp",
        type=int,
        default=d.points_initial_grasp,
        help="initial grasp points per grasp segment",
    )
    pts.add_argument(
        "--points-stable",
        type=int,
        default=d.points_stable,
        help="stability points per grasp (stable)",
    )
    pts.add_argument(
        "--points-held",
        type=int,
        default=d.points_held,
        help="stability points per lifted hold (labelled per tick)",
    )
    pts.add_argument(
        "--points-unstable",
        type=int,
        default=d.points_unstable,
        help="stability points per drop (unstable)",
    )
    pts.add_argument(
        "--points-adaptation",
        type=int,
        default=d.points_adaptation,
        help="adaptation points per adapt segment",
    )
    pts.add_argument("--settle-s", type=float, default=d.settle_s, help="adapt segment tail (s)")
    b.add_argument("--quiet", action="store_true", help="no progress line")
    x = sub.add_parser("export", help="write run logs as one LeRobot v3.0 dataset")
    x.add_argument(
        "--format", choices=("lerobot",), default="lerobot", help="dataset format (lerobot: v3.0)"
    )
    x.add_argument(
        "--logs", nargs="+", required=True, type=Path, metavar="DIR", help="run logs or folders"
    )
    x.add_argument("--out", required=True, type=Path, metavar="DIR", help="the dataset's root")
    x.add_argument(
        "--overwrite", action="store_true", help="replace a LeRobot dataset already in --out"
    )
    x.add_argument("--quiet", action="store_true", help="no progress line")
    return p


def _export(args: argparse.Namespace, stream: TextIO) -> int:
    from agpt.demo.lerobot_export import export_lerobot

    def progress(done: int, total: int) -> None:
        if not args.quiet and sys.stderr.isatty():
            print(f"\r{done}/{total} episodes", end="", file=sys.stderr, flush=True)

    try:
        info = export_lerobot(args.logs, args.out, overwrite=args.overwrite, progress=progress)
    except (DatasetError, ValueError, OSError) as exc:
        print(f"agpt-dataset: error: {exc}", file=sys.stderr)
        return 2
    finally:
        if not args.quiet and sys.stderr.isatty():
            print(file=sys.stderr)
    print(
        f"LeRobot {info['codebase_version']} dataset: {info['total_episodes']} episode(s), "
        f"{info['total_frames']} frames at {info['fps']} Hz, {info['total_tasks']} task(s), "
        f"{len(info['features'])} features -> {args.out}  ({info['agpt']['wall_s']:.1f} s)",
        file=stream,
    )
    return 0


def main(argv: Sequence[str] | None = None, *, out: TextIO | None = None) -> int:
    args = _parser().parse_args(argv)
    stream = out or sys.stdout
    if args.command == "export":
        return _export(args, stream)
    cfg = BuildConfig(
        points_initial_grasp=args.points_initial_grasp,
        points_stable=args.points_stable,
        points_held=args.points_held,
        points_unstable=args.points_unstable,
        points_adaptation=args.points_adaptation,
        settle_s=args.settle_s,
    )

    def progress(done: int, total: int) -> None:
        if not args.quiet and sys.stderr.isatty():
            print(f"\r{done}/{total} episodes", end="", file=sys.stderr, flush=True)

    try:
        card = build_from_logs(
            args.logs,
            args.out,
            cfg,
            overwrite=args.overwrite,
            exclude_objects=_exclude(args.exclude_objects),
            progress=progress,
        )
    except (DatasetError, ValueError, OSError) as exc:
        print(f"agpt-dataset: error: {exc}", file=sys.stderr)
        return 2
    finally:
        if not args.quiet and sys.stderr.isatty():
            print(file=sys.stderr)
    for line in summary_lines(card, args.out):
        print(line, file=stream)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

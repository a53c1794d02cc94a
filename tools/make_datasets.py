"""Build the paper's three datasets from scripted demonstrations on the simulator.

    .venv/bin/python tools/make_datasets.py --out data/            # 1200 trials, 2 workers
    .venv/bin/python tools/make_datasets.py --out /tmp/ds --trials 24
    .venv/bin/python tools/make_datasets.py --out data/ --executor ray --ray-address auto

This is ``agpt-dataset build`` plus the simulated trials: each trial's truth becomes the marks a
person would make (agpt.demo.trial), and the same builder as for recorded logs
(agpt.demo.builder.DatasetBuilder) labels and cuts them as they arrive. ``--trial-logs DIR``
also keeps every trial as its own run log; ``agpt-dataset build --logs DIR`` on them gives the
same sets row for row (tests/data/test_build.py).

Writes out/{episodes,initial_grasp,stability,adaptation}/ (run logs: meta.json + Parquet) and
out/dataset_card.{md,json}. Seeded: the same arguments give the same data, on either executor.
See docs/data.md.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from agpt.cli.dataset import summary_lines
from agpt.demo.datasets import SETS, DatasetConfig, DatasetError, build_datasets
from agpt.executors import ExecutorError, add_executor_args, make_executor
from agpt.progress import JobProgress


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--out", type=Path, default=Path("data"), help="output directory (data/)")
    p.add_argument("--trials", type=int, default=1200, help="number of trials (1200)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--workers", type=int, default=min(2, os.cpu_count() or 1), help="processes or Ray CPUs"
    )
    p.add_argument("--objects", default="train", help="training catalog: 'train' or a file")
    p.add_argument("--test-objects", default="test", help="catalog that must stay out of training")
    p.add_argument("--no-episodes", action="store_true", help="do not keep the full-rate episodes")
    p.add_argument(
        "--trial-logs", type=Path, help="also write each trial as a run log in this directory"
    )
    p.add_argument("--overwrite", action="store_true", help="replace existing sets in --out")
    p.add_argument("--quiet", action="store_true", help="no progress bar or per-trial lines")
    add_executor_args(p)
    args = p.parse_args(argv)
    cfg = DatasetConfig(
        n_trials=args.trials,
        seed=args.seed,
        objects=args.objects,
        test_objects=args.test_objects,
        store_episodes=not args.no_episodes,
    )
    try:
        # fork: the trials need the simulator the parent has already imported
        executor = make_executor(
            args.executor, jobs=args.workers, ray_address=args.ray_address, start_method="fork"
        )
    except ExecutorError as exc:
        print(f"make_datasets: error: {exc}", file=sys.stderr)
        return 2
    bar = JobProgress(args.trials, "demonstrations", unit="trial", quiet=args.quiet)

    def progress(n: int, counts: dict[str, int]) -> None:
        bar.update(f"trial {n}", " ".join(f"{s[:5]} {counts[s]}" for s in SETS))

    try:
        card = build_datasets(
            args.out,
            cfg,
            workers=executor.workers,
            progress=progress,
            overwrite=args.overwrite,
            executor=executor,
            trial_logs=args.trial_logs,
        )
    except (DatasetError, ExecutorError) as exc:
        print(f"make_datasets: error: {exc}", file=sys.stderr)
        return 2
    finally:
        bar.close()
        executor.close()
    for line in summary_lines(card, args.out):
        print(line)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""``agpt-train``: the three models from the datasets, exported to models/ with a training report
(:mod:`agpt.learning.train`); ``agpt-train stability`` fits a stability estimator from a table
(:mod:`agpt.learning.table`)::

    agpt-train --data data/ --test-data data_test/ --out models/ --report docs/training/
    agpt-train --data data/ --set adaptation.epochs=20 --set grasp.lr=0.01
    agpt-train --data data/ --config train.toml     # [grasp] / [stability] / [adaptation] tables
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from agpt.command_line import make_parser
from agpt.learning.sets import TrainingDataError
from agpt.learning.train import load_train_config, train_all


def _parser() -> argparse.ArgumentParser:
    p = make_parser(
        "agpt-train",
        "Train, evaluate and export the three models "
        "(agpt-train stability --help: a stability estimator from a CSV table)",
    )
    p.add_argument(
        "--data", type=Path, required=True, help="dataset directory (tools/make_datasets.py)"
    )
    p.add_argument("--test-data", type=Path, help="a dataset on the test objects, for figures only")
    p.add_argument("--out", type=Path, default=Path("models"), help="where the model files go")
    p.add_argument("--report", type=Path, default=Path("report/training"), help="report directory")
    p.add_argument("--config", type=Path, help="TOML with [grasp] [stability] [adaptation] tables")
    p.add_argument(
        "--set",
        action="append",
        default=[],  # shown as nothing: the defaults are the paper's hyper-parameters
        metavar="SECTION.FIELD=VALUE",
        help="override a hyper-parameter, e.g. --set adaptation.epochs=20",
    )
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args_in = list(sys.argv[1:] if argv is None else argv)
    if args_in[:1] == ["stability"]:  # a stability estimator from a table (agpt.learning.table)
        from agpt.learning.table import main as table_main

        return table_main(args_in[1:])
    if args_in[:1] == ["dagger"]:  # the learned grip by DAgger on the simulator
        from agpt.eval.dagger import main as dagger_main

        return dagger_main(args_in[1:])
    args = _parser().parse_args(argv)
    try:
        cfg = load_train_config(args.config, args.set)
        report = train_all(cfg, args.data, args.out, args.report, args.test_data)
    except (TrainingDataError, ValueError) as exc:
        print(f"agpt-train: error: {exc}", file=sys.stderr)
        return 2
    print((args.report / "report.md").read_text())
    print(
        f"trained in {report['train_seconds_total']:.0f} s; wrote {', '.join(report['exported'])}"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

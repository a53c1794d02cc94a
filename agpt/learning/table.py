"""A stability estimator from any table of grasps: ``agpt-train stability --csv FILE ...``.

For a lab that brings its own sensor: one row per grasp, a label column, a group column (the
object: figures are leave-objects-out) and the feature columns picked by a regular expression::

    agpt-train stability --csv bts3v2_palm_45.csv --label-column slipped --stable-value 0 \\
        --group-column object --features '_biotac_' --out stability.safetensors --report rep/

It evaluates the estimator by grouped k-fold cross-validation (whole groups held out; the
estimator's own model selection runs inside each training fold), with a random forest on the
same folds, fits the shipped model on every row and writes the report sections the simulated
training writes: ROC AUC and the ROC curve, the threshold and the accuracy at it, AUC per object.
"""

from __future__ import annotations

import argparse
import csv
import re
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import numpy.typing as npt

from agpt.learning.table_eval import (
    TABLE_GRID,
    Evaluation,
    Method,
    Table,
    TableError,
    auc,
    cross_validate,
    estimator_method,
    forest_method,
    group_folds,
    per_group_auc,
    shipped_settings,
    svm_method,
)
from agpt.learning.table_report import write_report

__all__ = [
    "TABLE_GRID",
    "Evaluation",
    "Method",
    "Table",
    "TableError",
    "auc",
    "cross_validate",
    "estimator_method",
    "forest_method",
    "group_folds",
    "load_table",
    "main",
    "per_group_auc",
    "shipped_settings",
    "svm_method",
    "write_report",
]

F64 = npt.NDArray[np.float64]


def load_table(
    path: str | Path,
    label_column: str,
    group_column: str,
    features: str,
    stable_value: str = "1",
    min_groups: int = 2,
) -> Table:
    """Read a CSV with a header row. ``features`` is a regular expression searched in each
    column name (the label and group columns never count); ``y`` is 1 where the label column
    equals ``stable_value``. Raises :class:`TableError` naming the file and column."""
    path = Path(path)
    try:
        with path.open(newline="") as fh:
            reader = csv.reader(fh)
            header = next(reader, None)
            rows = [r for r in reader if r]
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise TableError(f"{path}: cannot read the table ({exc})") from exc
    if not header:
        raise TableError(f"{path}: empty file (no header row)")
    header = [h.strip() for h in header]
    for role, col in (("label", label_column), ("group", group_column)):
        if col not in header:
            raise TableError(
                f"{path}: {role} column {col!r} not found (columns: {', '.join(header[:12])}"
                + (", ..." if len(header) > 12 else "")
                + ")"
            )
    try:
        pattern = re.compile(features)
    except re.error as exc:
        raise TableError(f"--features {features!r}: not a regular expression ({exc})") from exc
    feat = [h for h in header if pattern.search(h) and h not in (label_column, group_column)]
    if not feat:
        raise TableError(f"{path}: no column matches --features {features!r}")
    if not rows:
        raise TableError(f"{path}: no data rows")
    index = {h: i for i, h in enumerate(header)}
    for n, r in enumerate(rows):
        if len(r) != len(header):
            raise TableError(
                f"{path}: data row {n + 1} has {len(r)} fields, the header {len(header)}"
            )
    labels = np.array([r[index[label_column]].strip() for r in rows])
    groups = np.array([r[index[group_column]].strip() for r in rows])
    values = sorted(set(labels.tolist()))
    if "" in values:
        first = int(np.flatnonzero(labels == "")[0]) + 1
        raise TableError(f"{path}: label column {label_column!r} is empty in data row {first}")
    if len(values) != 2:
        what = "only one value" if len(values) == 1 else f"{len(values)} values"
        raise TableError(
            f"{path}: label column {label_column!r} holds {what} ({', '.join(values[:5])}): "
            "need exactly two, stable and unstable"
        )
    if stable_value not in values:
        raise TableError(
            f"{path}: label column {label_column!r} never equals --stable-value "
            f"{stable_value!r} (values: {', '.join(values)})"
        )
    n_groups = len(set(groups.tolist()))
    if n_groups < min_groups:
        raise TableError(
            f"{path}: group column {group_column!r} holds {n_groups} group(s): leave-groups-out "
            f"figures need at least {min_groups}"
        )
    X = np.empty((len(rows), len(feat)))
    for j, name in enumerate(feat):
        ci = index[name]
        for n, r in enumerate(rows):
            try:
                v = float(r[ci])
            except ValueError:
                v = float("nan")
            if not np.isfinite(v):
                raise TableError(
                    f"{path}: feature column {name!r}, data row {n + 1}: {r[ci]!r} is not a "
                    "finite number"
                )
            X[n, j] = v
    y = (labels == stable_value).astype(np.int64)
    return Table(X, y, groups, feat, path, label_column, group_column)


# -- leave-groups-out evaluation ---------------------------------------------------------------
# -- command line ----------------------------------------------------------------------------
def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="agpt-train stability",
        description="Fit and export a stability estimator from a CSV table of grasps",
    )
    p.add_argument("--csv", type=Path, required=True, help="the table (a header row, then rows)")
    p.add_argument("--label-column", required=True, help="column with the two class labels")
    p.add_argument("--stable-value", default="1", help="label value that means stable (1)")
    p.add_argument("--group-column", required=True, help="column naming the object of each row")
    p.add_argument("--features", required=True, help="regular expression picking the features")
    p.add_argument("--out", type=Path, default=Path("stability.safetensors"))
    p.add_argument("--report", type=Path, default=Path("stability_report"))
    p.add_argument("--folds", type=int, default=5, help="leave-objects-out folds (5)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--no-select", action="store_true", help="the estimator's defaults, no model selection"
    )
    args = p.parse_args(argv)
    from agpt.learning.export import data_hash
    from agpt.learning.stability import StabilityEstimator

    try:
        table = load_table(
            args.csv,
            args.label_column,
            args.group_column,
            args.features,
            args.stable_value,
            min_groups=args.folds,
        )
        settings = shipped_settings(len(table.features), args.seed)
        if args.no_select:
            settings = {"mode": "auto", "random_state": args.seed}
        folds = group_folds(table.y, table.groups, args.folds)
        evals = [
            cross_validate(
                "GMM estimator", estimator_method(**settings), table.X, table.y, table.groups, folds
            ),
            cross_validate(
                "random forest", forest_method(args.seed), table.X, table.y, table.groups, folds
            ),
        ]
        t0 = time.perf_counter()
        shipped = StabilityEstimator(**settings).fit(table.X, table.y, groups=table.groups)
        fit_s = time.perf_counter() - t0
        summ = evals[0].summary(table.y, table.groups)
        path = shipped.save(
            args.out,
            features=table.features,
            data_sha=data_hash(table.X, table.y),
            metrics={
                "table": str(args.csv),
                "leave_objects_out_auc": summ["auc"],
                "leave_objects_out_accuracy": summ["accuracy"],
                "fit_seconds": fit_s,
            },
        )
        write_report(
            args.report,
            table,
            evals,
            shipped,
            title="Stability estimator report",
            command="agpt-train stability " + " ".join(argv or sys.argv[2:]),
            extra_md=[f"Shipped model: `{path}`, fitted in {fit_s:.1f} s."],
        )
    except (TableError, ValueError) as exc:
        print(f"agpt-train stability: error: {exc}", file=sys.stderr)
        return 2
    print((args.report / "report.md").read_text())
    print(f"wrote {path}")
    return 0

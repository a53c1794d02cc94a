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
import json
import re
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

F64 = npt.NDArray[np.float64]


class TableError(ValueError):
    """The table cannot be trained on; the message names the file and the column."""


@dataclass
class Table:
    X: F64
    y: np.ndarray  # 1 stable, 0 unstable
    groups: np.ndarray  # str
    features: list[str]
    path: Path
    label_column: str
    group_column: str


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
@dataclass
class Evaluation:
    """Out-of-fold scores of one method on shared folds."""

    name: str
    scores: F64
    predictions: np.ndarray  # 1 stable at the method's own threshold
    fold_auc: list[float] = field(default_factory=list)
    seconds: float = 0.0
    extra: dict[str, Any] = field(default_factory=dict)

    def summary(self, y: np.ndarray, groups: np.ndarray) -> dict[str, Any]:
        return {
            "auc": auc(y, self.scores),
            "mean_fold_auc": float(np.mean(self.fold_auc)),
            "fold_auc": self.fold_auc,
            "accuracy": float(np.mean(self.predictions == y)),
            "per_group_auc": per_group_auc(y, self.scores, groups),
            "seconds": self.seconds,
            **self.extra,
        }


def auc(y: np.ndarray, s: np.ndarray) -> float:
    from sklearn.metrics import roc_auc_score

    return float(roc_auc_score(y, s)) if len(np.unique(y)) == 2 else float("nan")


def per_group_auc(y: np.ndarray, s: np.ndarray, groups: np.ndarray) -> dict[str, float]:
    """ROC AUC within each group that holds both classes (others are left out)."""
    out = {}
    for gname in sorted(set(groups.tolist())):
        m = groups == gname
        if len(np.unique(y[m])) == 2:
            out[str(gname)] = auc(y[m], s[m])
    return out


def group_folds(y: np.ndarray, groups: np.ndarray, n_folds: int) -> list[tuple[Any, Any]]:
    from sklearn.model_selection import GroupKFold

    n_groups = len(np.unique(groups))
    if n_groups < n_folds:
        raise TableError(
            f"{n_folds} folds need at least {n_folds} groups, the table has {n_groups}"
        )
    return list(GroupKFold(n_splits=n_folds).split(np.zeros(len(y)), y, groups))


#: fit(X_train, y_train, groups_train) -> (score(X) -> scores, threshold)
Method = Callable[[F64, np.ndarray, np.ndarray], tuple[Callable[[F64], F64], float]]


def cross_validate(
    name: str, method: Method, X: F64, y: np.ndarray, groups: np.ndarray, folds: Sequence[Any]
) -> Evaluation:
    t0 = time.perf_counter()
    scores = np.zeros(len(y))
    pred = np.zeros(len(y), dtype=np.int64)
    fold_auc = []
    for tr, te in folds:
        score, thr = method(X[tr], y[tr], groups[tr])
        scores[te] = score(X[te])
        pred[te] = (scores[te] > thr).astype(np.int64)
        fold_auc.append(auc(y[te], scores[te]))
    return Evaluation(name, scores, pred, fold_auc, time.perf_counter() - t0)


def estimator_method(**kwargs: Any) -> Method:
    """A :class:`StabilityEstimator` with these settings as a cross-validation method."""
    from agpt.learning.stability import StabilityEstimator

    def fit(X: F64, y: np.ndarray, g: np.ndarray) -> tuple[Callable[[F64], F64], float]:
        est = StabilityEstimator(**kwargs).fit(X, y, groups=g)
        return est.score, est.threshold

    return fit


def forest_method(seed: int = 0) -> Method:
    """The random forest of the simulated training's report (200 trees, leaves of 2)."""
    from sklearn.ensemble import RandomForestClassifier

    def fit(X: F64, y: np.ndarray, g: np.ndarray) -> tuple[Callable[[F64], F64], float]:
        rf = RandomForestClassifier(
            n_estimators=200, min_samples_leaf=2, n_jobs=1, random_state=seed
        ).fit(X, y)
        return (lambda x: rf.predict_proba(x)[:, 1]), 0.5

    return fit


def svm_method() -> Method:
    """An RBF SVM on standardised features (scikit-learn defaults: C = 1, gamma = 'scale');
    the threshold is its decision boundary."""
    from sklearn.pipeline import make_pipeline
    from sklearn.preprocessing import StandardScaler
    from sklearn.svm import SVC

    def fit(X: F64, y: np.ndarray, g: np.ndarray) -> tuple[Callable[[F64], F64], float]:
        m = make_pipeline(StandardScaler(), SVC(kernel="rbf")).fit(X, y)
        return m.decision_function, 0.0

    return fit


def shipped_settings(
    n_features: int, seed: int = 0, pressure_columns: Sequence[int] = ()
) -> dict[str, Any]:
    """The estimator a table gets: model selection on the estimator's default candidate space
    (:class:`agpt.learning.stability.SelectGrid`; log1p too when ``pressure_columns`` name
    heavy-tailed pressures), stacked and calibrated, k-means++ seeding."""
    return {
        "mode": "auto",
        "select": True,
        "init_params": "k-means++",
        "compress_columns": tuple(pressure_columns),
        "random_state": seed,
    }


# -- report --------------------------------------------------------------------------------------
def write_report(
    out: Path,
    table: Table,
    evals: Sequence[Evaluation],
    shipped: Any,
    *,
    title: str,
    command: str,
    extra_md: Sequence[str] = (),
    stem: str = "report",
    extra_json: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """{stem}.md, {stem}.json, {stem}_roc.png, {stem}_per_object.png in ``out``; evals[0] is
    the estimator, ``shipped`` the one fitted on every row."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from sklearn.metrics import roc_curve

    out.mkdir(parents=True, exist_ok=True)
    y, g = table.y, table.groups
    summ = {e.name: e.summary(y, g) for e in evals}
    rep: dict[str, Any] = {
        "table": str(table.path),
        "rows": len(y),
        "stable": int(y.sum()),
        "unstable": int((y == 0).sum()),
        "groups": len(set(g.tolist())),
        "features": len(table.features),
        "methods": summ,
        "shipped": {
            "mode": shipped.mode_,
            "threshold": shipped.threshold,
            "selection": shipped.selection_,
            "threshold_choice": shipped.threshold_choice_.__dict__
            if shipped.threshold_choice_
            else None,
        },
        **(extra_json or {}),
    }
    fig, ax = plt.subplots(figsize=(6, 5), layout="constrained")
    for e in evals:
        fpr, tpr, _ = roc_curve(y, e.scores)
        ax.plot(fpr, tpr, label=f"{e.name} (AUC {summ[e.name]['auc']:.3f})")
    first = evals[0]
    tp = float(np.mean(first.predictions[y == 1] == 1))
    fp = float(np.mean(first.predictions[y == 0] == 1))
    ax.plot(fp, tp, "ro", label=f"{first.name}: its thresholds")
    ax.plot([0, 1], [0, 1], "k:", lw=0.8)
    ax.set(
        title="stability ROC, leave-objects-out",
        xlabel="false positive rate",
        ylabel="true positive rate",
    )
    ax.legend(fontsize=8)
    fig.savefig(out / f"{stem}_roc.png", dpi=100)
    plt.close(fig)

    groups_sorted = sorted(summ[first.name]["per_group_auc"])
    fig, ax = plt.subplots(figsize=(max(8, 0.3 * len(groups_sorted)), 4), layout="constrained")
    width = 0.8 / len(evals)
    for k, e in enumerate(evals):
        vals = [summ[e.name]["per_group_auc"].get(o, np.nan) for o in groups_sorted]
        ax.bar(np.arange(len(groups_sorted)) + k * width, vals, width, label=e.name)
    ax.set_xticks(np.arange(len(groups_sorted)) + 0.4 - width / 2, groups_sorted, rotation=90)
    ax.set(title="ROC AUC per held-out object", ylim=(0, 1))
    ax.legend(fontsize=8)
    fig.savefig(out / f"{stem}_per_object.png", dpi=100)
    plt.close(fig)
    (out / f"{stem}.json").write_text(json.dumps(rep, indent=2, default=_json_default))

    def fmt(x: Any) -> str:
        return "–" if x is None or (isinstance(x, float) and not np.isfinite(x)) else f"{x:.3f}"

    n_folds = len(first.fold_auc)
    sel = shipped.selection_ or {}
    md = [
        f"# {title}",
        "",
        f"Generated by `{command}`.",
        "",
        f"Table `{table.path}`: {len(y)} rows ({rep['stable']} stable / {rep['unstable']} "
        f"unstable), {rep['groups']} groups (`{table.group_column}`), {len(table.features)} "
        f"features. Leave-objects-out: {n_folds} folds, whole groups held out "
        "(scikit-learn `GroupKFold`); every method is fitted on the same training folds, its "
        "model selection and threshold inside them.",
        "",
        "## ROC AUC, leave-objects-out",
        "",
        "| method | ROC AUC (pooled) | mean of folds | per fold | accuracy at its threshold | "
        "time (s) |",
        "|---|---|---|---|---|---|",
        *(
            f"| {e.name} | **{fmt(summ[e.name]['auc'])}** | {fmt(summ[e.name]['mean_fold_auc'])} "
            f"| {' '.join(f'{a:.3f}' for a in e.fold_auc)} | {fmt(summ[e.name]['accuracy'])} | "
            f"{e.seconds:.0f} |"
            for e in evals
        ),
        "",
        "Pooled: one ROC over all out-of-fold scores. Accuracy: each fold's model at its own "
        "threshold (the estimator's: chosen on its training folds; the forest's: probability "
        "0.5"
        + ("; the SVM's: its decision boundary)." if any("SVM" in e.name for e in evals) else ")."),
        "",
        f"![ROC]({stem}_roc.png)",
        "",
        "## Threshold",
        "",
        f"The shipped model (fitted on every row): mode **{shipped.mode_}**, threshold "
        f"{shipped.threshold:.4g}"
        + (
            f" (TPR {shipped.threshold_choice_.tpr:.2f}, FPR {shipped.threshold_choice_.fpr:.2f}"
            " on its training rows)."
            if shipped.threshold_choice_
            else "."
        ),
    ]
    if sel:
        md += [
            "",
            f"Settings chosen by its own grouped {sel['folds']}-fold cross-validation "
            f"(CV ROC AUC {sel['cv_auc']:.3f}, {len(sel['tried'])} settings tried in "
            f"{sel['seconds']:.0f} s): `{sel['label']}`, mode {sel['mode']}.",
        ]
    md += [
        "",
        "## ROC AUC per held-out object",
        "",
        "Objects whose rows hold both classes.",
        "",
        "| object | " + " | ".join(e.name for e in evals) + " |",
        "|---|" + "---|" * len(evals),
        *(
            f"| {o} | "
            + " | ".join(fmt(summ[e.name]["per_group_auc"].get(o)) for e in evals)
            + " |"
            for o in groups_sorted
        ),
        "",
        f"![per object]({stem}_per_object.png)",
        "",
        *extra_md,
    ]
    (out / f"{stem}.md").write_text("\n".join(md) + "\n")
    return rep


def _json_default(o: Any) -> Any:
    if isinstance(o, np.integer):
        return int(o)
    if isinstance(o, np.floating):
        return float(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, tuple):
        return list(o)
    return str(o)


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

"""A grasp table's records and their grouped cross-validation: the table, the out-of-fold
scores of a method on shared folds (whole groups held out), and the methods compared (the
stability estimator, a random forest, an RBF SVM)."""

from __future__ import annotations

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


#: How a table's selection combines its candidates (``SelectGrid`` fields): the equal-weight
#: average of the best candidate of each of the best transforms, not Platt-scaled. On the BioTac
#: table the cross-validated choice among the ways was mostly which objects shared an inner
#: fold, and the Platt step's slope and intercept, fitted on each training set's out-of-fold
#: scores, put models of different training sets on different scales (docs/training/
#: real_data.md, "What each choice does to the AUC").
TABLE_GRID: dict[str, Any] = {"combine": "average", "calibrate_average": False}


def shipped_settings(
    n_features: int, seed: int = 0, pressure_columns: Sequence[int] = ()
) -> dict[str, Any]:
    """The estimator a table gets: model selection on the estimator's default candidate space
    (:class:`agpt.learning.stability.SelectGrid`; log1p too when ``pressure_columns`` name
    heavy-tailed pressures), combined as :data:`TABLE_GRID` says, k-means++ seeding."""
    from agpt.learning.stability import SelectGrid

    return {
        "mode": "auto",
        "select": True,
        "init_params": "k-means++",
        "compress_columns": tuple(pressure_columns),
        "random_state": seed,
        "select_grid": SelectGrid(**TABLE_GRID),
    }

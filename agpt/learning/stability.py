"""Grasp stability estimator: Gaussian mixtures over the stability vector X = (S, theta, P).

Two forms, both scored by the C++ core after :meth:`StabilityEstimator.save`:

* ``density`` -- the paper's one-class model: a mixture fitted on stable grasps only, stable when
  log p(x) is above a threshold chosen on the ROC curve inside the paper's range [a, b]
  (a, b = min, max over components of log Lik_2sigma(i) = -d/2 log 2pi - 1/2 log|Sigma_i| - 2,
  searched in log space because in d = 40 the linear values underflow).
* ``ratio`` -- class-conditional: one mixture for stable, one for unstable grasps, scored by the
  log-likelihood ratio. On real tactile data the one-class density alone scored at chance while the
  ratio reached about 0.9 ROC AUC (DESIGN §4), so ``mode="auto"`` picks by validation AUC.

Heavy-tailed features (tactile pressures: a median of a few tens of counts, a 99th percentile in
the hundreds) can be compressed first, x <- log1p(max(x, 0) / c) with c = ``compress_factor`` x
the median positive training value of those columns (``compress_columns``; the file's
``input.log1p_scale``, applied by the core). Without it a Gaussian on the raw values is shaped by
the few large readings: on our held-out objects it lifted the one-class density's ROC AUC from
0.72 to about 0.9, above a random forest on the raw features.

Works for any feature dimension: nothing here assumes d = 40 or our sensor (the pressure
columns are passed in).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

Mode = Literal["density", "ratio", "auto"]


@dataclass
class ThresholdChoice:
    """How the threshold was chosen, for the training report."""

    threshold: float
    tpr: float
    fpr: float
    search_range: tuple[float, float] | None = None  # the paper's [a, b] (log space), density mode
    degenerate: bool = False
    note: str = ""


@dataclass
class StabilityEstimator:
    mode: Mode = "auto"
    n_components: int = 2
    max_iter: int = 100
    init_params: str = "kmeans"
    covariance_type: str = "full"
    reg_covar: float = 1e-3  # on standardised features; keeps covariances well conditioned
    n_splits: int = 3  # validation folds for mode="auto"
    random_state: int = 0
    #: Columns compressed with log1p(max(x, 0) / c) before standardising (e.g. the taxels);
    #: empty = none (the paper's raw features).
    compress_columns: tuple[int, ...] = ()
    compress_factor: float = 0.5  # c = this x the median positive value of those columns
    #: Density mode: the paper's range [a, b] counts as degenerate when its best ROC point has
    #: less than this fraction of the unconstrained best Youden J (0 = always take the range).
    range_min_j: float = 0.5

    # Fitted state.
    mode_: Literal["density", "ratio"] | None = field(default=None, init=False)
    log1p_scale_: np.ndarray | None = field(default=None, init=False)  # c per column, 0 = raw
    mean_: np.ndarray | None = field(default=None, init=False)
    scale_: np.ndarray | None = field(default=None, init=False)
    stable_: Any = field(default=None, init=False)
    unstable_: Any = field(default=None, init=False)
    threshold_: float | None = field(default=None, init=False)
    threshold_choice_: ThresholdChoice | None = field(default=None, init=False)
    validation_auc_: dict[str, float] = field(default_factory=dict, init=False)

    # -- fitting -------------------------------------------------------------------------------
    def fit(
        self,
        X: npt.ArrayLike,
        y: npt.ArrayLike,
        groups: npt.ArrayLike | None = None,
    ) -> StabilityEstimator:
        """Fit on features X [n, d] and labels y (1 stable, 0 unstable); groups (e.g. object ids)
        make the auto-mode validation leave whole groups out."""
        Xa, ya = _check_xy(X, y)
        if self.mode not in ("density", "ratio", "auto"):
            raise ValueError(f"mode={self.mode!r}: expected 'density', 'ratio' or 'auto'")
        need = max(self.n_components, 2)
        for label, name in ((1, "stable"), (0, "unstable")):
            count = int((ya == label).sum())
            if count < need:
                raise ValueError(
                    f"need at least {need} {name} samples (label {label}) to fit "
                    f"{self.n_components} components and a threshold, got {count}"
                )
        g = None if groups is None else np.asarray(groups)
        if g is not None and g.shape[0] != Xa.shape[0]:
            raise ValueError(f"groups has {g.shape[0]} entries, X has {Xa.shape[0]} rows")

        mode: Literal["density", "ratio"]
        if self.mode == "auto":
            auc = {m: self._cv_auc(Xa, ya, g, m) for m in ("density", "ratio")}
            self.validation_auc_ = auc
            # NaN (a fold without both classes) never wins.
            mode = "density" if auc["density"] > auc["ratio"] or np.isnan(auc["ratio"]) else "ratio"
        else:
            mode = self.mode
        self.mode_ = mode
        self._fit_mixtures(Xa, ya, mode)
        self.threshold_choice_ = self._choose_threshold(self.score(Xa), ya)
        self.threshold_ = self.threshold_choice_.threshold
        return self

    def _compress(self, X: np.ndarray) -> np.ndarray:
        c = self.log1p_scale_
        if c is None or not c.any():
            return X
        on = c > 0
        out = X.copy()
        out[:, on] = np.log1p(np.maximum(X[:, on], 0.0) / c[on])
        return out

    def _standardise(self, X: np.ndarray) -> np.ndarray:
        assert self.mean_ is not None and self.scale_ is not None
        out: np.ndarray = (self._compress(X) - self.mean_) / self.scale_
        return out

    def _fit_mixtures(self, X: np.ndarray, y: np.ndarray, mode: str) -> None:
        from sklearn.mixture import GaussianMixture

        d = X.shape[1]
        cols = np.asarray(self.compress_columns, dtype=np.int64)
        if cols.size and (cols.min() < 0 or cols.max() >= d):
            raise ValueError(f"compress_columns {self.compress_columns} out of range for d={d}")
        if cols.size and not self.compress_factor > 0:
            raise ValueError(f"compress_factor={self.compress_factor}: must be positive")
        self.log1p_scale_ = np.zeros(d)
        if cols.size:
            vals = X[:, cols]
            pos = vals[vals > 0]
            # One scale for all compressed columns: a dead taxel cannot give a zero divisor.
            self.log1p_scale_[cols] = self.compress_factor * (
                float(np.median(pos)) if pos.size else 1.0
            )
        X = self._compress(X)
        self.mean_ = X.mean(axis=0)
        std = X.std(axis=0)
        # A constant feature (a dead taxel) gets scale 1 instead of a division by zero.
        self.scale_ = np.where(std > 1e-9 * max(1.0, float(np.abs(X).max())), std, 1.0)
        Z = (X - self.mean_) / self.scale_

        def gmm(data: np.ndarray) -> Any:
            m = GaussianMixture(
                n_components=min(self.n_components, data.shape[0]),
                covariance_type=self.covariance_type,
                max_iter=self.max_iter,
                init_params=self.init_params,
                reg_covar=self.reg_covar,
                random_state=self.random_state,
            )
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # ConvergenceWarning is reported through metrics
                return m.fit(data)

        self.stable_ = gmm(Z[y == 1])
        self.unstable_ = gmm(Z[y == 0]) if mode == "ratio" else None

    def _cv_auc(self, X: np.ndarray, y: np.ndarray, groups: np.ndarray | None, mode: str) -> float:
        from sklearn.metrics import roc_auc_score
        from sklearn.model_selection import GroupKFold, StratifiedKFold

        splitter: Any
        if groups is not None and len(np.unique(groups)) >= self.n_splits:
            splitter = GroupKFold(n_splits=self.n_splits)
            splits = splitter.split(X, y, groups)
        else:
            splitter = StratifiedKFold(self.n_splits, shuffle=True, random_state=self.random_state)
            splits = splitter.split(X, y)
        scores = np.full(len(y), np.nan)
        for train, test in splits:
            if len(np.unique(y[train])) < 2 or (y[train] == 1).sum() < self.n_components:
                continue
            if mode == "ratio" and (y[train] == 0).sum() < self.n_components:
                continue
            fold = replace(self, mode=mode)  # type: ignore[arg-type]  # same settings, unfitted
            fold.mode_ = mode  # type: ignore[assignment]
            fold._fit_mixtures(X[train], y[train], mode)
            scores[test] = fold.score(X[test])
        ok = np.isfinite(scores)
        if ok.sum() < 2 or len(np.unique(y[ok])) < 2:
            return float("nan")
        return float(roc_auc_score(y[ok], scores[ok]))

    def _choose_threshold(self, scores: np.ndarray, y: np.ndarray) -> ThresholdChoice:
        from sklearn.metrics import roc_curve

        fpr, tpr, thr = roc_curve(y, scores)
        finite = np.isfinite(thr)
        fpr, tpr, thr = fpr[finite], tpr[finite], thr[finite]
        j = tpr - fpr  # Youden's J: the ROC point farthest above chance
        best = int(np.argmax(j))
        if self.mode_ != "density":
            return ThresholdChoice(float(thr[best]), float(tpr[best]), float(fpr[best]))
        lo, hi = self.paper_range()
        inside = (thr >= lo) & (thr <= hi)
        if inside.any():
            idx = np.flatnonzero(inside)[int(np.argmax(j[inside]))]
            if j[idx] >= self.range_min_j * j[best]:
                return ThresholdChoice(float(thr[idx]), float(tpr[idx]), float(fpr[idx]), (lo, hi))
            # The range holds thresholds, but only poor ones (in high d it sits in the far tail
            # of the stable scores: a controller would flag most stable grasps).
            why = (
                f"the best ROC point inside the paper's range [a, b] = [{lo:.3g}, {hi:.3g}] "
                f"(TPR {tpr[idx]:.2f}, FPR {fpr[idx]:.2f}, Youden J {j[idx]:.2f}) is below "
                f"{self.range_min_j:g} x the unconstrained optimum (J {j[best]:.2f})"
            )
        else:
            why = (
                f"no ROC threshold lies inside the paper's range [a, b] = [{lo:.3g}, {hi:.3g}] "
                f"(log-likelihood; scores span [{scores.min():.3g}, {scores.max():.3g}])"
            )
        return ThresholdChoice(
            float(thr[best]),
            float(tpr[best]),
            float(fpr[best]),
            (lo, hi),
            degenerate=True,
            note=why + ": used the unconstrained Youden-optimal threshold instead",
        )

    def paper_range(self) -> tuple[float, float]:
        """The paper's [a, b] in log space: min and max over components of log Lik_2sigma(i)."""
        from agpt.learning.export import gmm_full_parameters

        if self.stable_ is None:
            raise RuntimeError("fit() first")
        _, mu, pc = gmm_full_parameters(self.stable_)
        d = mu.shape[1]
        # log|Sigma_i|^(-1/2) = log|U_i| for the precision Cholesky factor U_i.
        vals = [
            -0.5 * d * math.log(2 * math.pi) + float(np.log(np.diag(pc[i])).sum()) - 2.0
            for i in range(pc.shape[0])
        ]
        return min(vals), max(vals)

    # -- inference (training side; the controller uses the C++ core) -----------------------------
    def score(self, X: npt.ArrayLike) -> np.ndarray:
        """Higher = more stable: log p_stable(z), minus log p_unstable(z) in ratio mode."""
        if self.stable_ is None:
            raise RuntimeError("StabilityEstimator is not fitted")
        Xa = np.asarray(X, dtype=np.float64)
        if Xa.ndim != 2 or Xa.shape[1] != self.stable_.means_.shape[1]:
            raise ValueError(
                f"X must have shape (n, {self.stable_.means_.shape[1]}), got {Xa.shape}"
            )
        Z = self._standardise(Xa)
        s: np.ndarray = self.stable_.score_samples(Z)
        if self.unstable_ is not None:
            s = s - self.unstable_.score_samples(Z)
        return s

    @property
    def threshold(self) -> float:
        if self.threshold_ is None:
            raise RuntimeError("StabilityEstimator is not fitted")
        return self.threshold_

    def predict(self, X: npt.ArrayLike) -> np.ndarray:
        """1 where stable (score above the threshold), else 0."""
        return (self.score(X) > self.threshold).astype(np.int64)

    def save(
        self,
        path: str | Path,
        *,
        features: list[str] | None = None,
        data_sha: str | None = None,
        metrics: dict[str, Any] | None = None,
    ) -> Path:
        """Write the model file the C++ core loads (``agpt.core.load_stability``)."""
        from agpt.learning.export import export_stability

        if self.stable_ is None or self.threshold_ is None:
            raise RuntimeError("StabilityEstimator is not fitted")
        choice = self.threshold_choice_
        extra = {}
        if choice is not None and choice.search_range is not None:
            extra["agpt.stability.paper_range"] = repr(list(choice.search_range))
            extra["agpt.stability.range_degenerate"] = "1" if choice.degenerate else "0"
        all_metrics = {"validation_auc": self.validation_auc_, **(metrics or {})}
        return export_stability(
            self.stable_,
            path,
            threshold=self.threshold_,
            unstable_gmm=self.unstable_,
            mean=self.mean_,
            scale=self.scale_,
            features=features,
            data_sha=data_sha,
            metrics=all_metrics,
            extra=extra,
            log1p_scale=self.log1p_scale_,
        )


def _check_xy(X: npt.ArrayLike, y: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    Xa = np.asarray(X, dtype=np.float64)
    ya = np.asarray(y)
    if Xa.ndim != 2 or Xa.shape[0] == 0 or Xa.shape[1] == 0:
        raise ValueError(
            f"X must be a non-empty 2-D array (n_samples, n_features), got shape {Xa.shape}"
        )
    if ya.shape != (Xa.shape[0],):
        raise ValueError(f"y must have shape ({Xa.shape[0]},), got {ya.shape}")
    bad_rows = np.flatnonzero(~np.isfinite(Xa).all(axis=1))
    if bad_rows.size:
        raise ValueError(
            f"X has {bad_rows.size} rows with NaN or infinity (first: row {int(bad_rows[0])})"
        )
    labels = set(np.unique(ya).tolist())
    if not labels <= {0, 1}:
        raise ValueError(f"y must hold labels 1 (stable) and 0 (unstable), got {sorted(labels)}")
    return Xa, ya.astype(np.int64)

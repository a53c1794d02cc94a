"""Grasp stability estimator: Gaussian mixtures over the stability vector X = (S, theta, P).

Two forms, both scored by the C++ core after :meth:`StabilityEstimator.save`:

* ``density`` -- the paper's one-class model: a mixture fitted on stable grasps only, stable when
  log p(x) is above a threshold chosen on the ROC curve inside the paper's range [a, b]
  (a, b = min, max over components of log Lik_2sigma(i) = -d/2 log 2pi - 1/2 log|Sigma_i| - 2,
  searched in log space because in d = 40 the linear values underflow).
* ``ratio`` -- class-conditional: one mixture for stable, one for unstable grasps, scored by the
  log-likelihood ratio. On real tactile data the one-class density alone scored at chance while the
  ratio reached about 0.9 ROC AUC (docs/training/real_data.md), so ``mode="auto"`` picks by
  validation AUC.

Heavy-tailed features (tactile pressures: a median of a few tens of counts, a 99th percentile in
the hundreds) can be compressed first, x <- log1p(max(x, 0) / c) with c = ``compress_factor`` x
the median positive training value of those columns (``compress_columns``; the file's
``input.log1p_scale``, applied by the core). Without it a Gaussian on the raw values is shaped by
the few large readings: on our held-out objects it lifted the one-class density's ROC AUC from
0.72 to about 0.9, above a random forest on the raw features.

Two more optional stages, both computed by the core too (model format version 3):

* ``quantiles=q`` -- Gaussianise every feature through q quantile knots of its training values
  (a monotone piecewise-linear map onto standard-normal quantiles, bounded at the ends:
  ``input.quantile_x`` / ``input.quantile_z``). A mixture on skewed, bimodal or saturating
  sensor values is shaped by their marginals; a random forest is blind to them. The same
  tensors carry the ``woe`` compression of model selection: each feature mapped to the binned
  log-odds of stable on the training rows (:func:`fit_log_odds`).
* ``projection`` -- a learned linear map of the standardised vector onto p = ``n_projection``
  directions before the mixtures (``input.projection``): ``pca`` (whitened principal
  components), ``pls`` (partial least squares directions on the labels), ``discriminant`` (the
  LDA direction plus the directions along which the two classes' covariances differ most). A
  projection followed by mixtures is still a Gaussian mixture stability model, in fewer and
  better-estimated dimensions.

``select=True`` chooses the model by grouped cross-validation inside
:meth:`StabilityEstimator.fit` (``groups=`` the object; within ``select_seconds``): every input
transform (compression x projection) is screened, the mixture grid (components, ``reg_covar``,
covariance type) is crossed with the best transforms, and the candidates' out-of-fold scores are
combined: stacked (a non-negative logistic regression picks at most ``max_members`` of them and
their weights), the single best taken, or the best of each of the ``max_members`` best
transforms averaged with equal weights, whichever ranks highest when the combining is itself
cross-validated (``SelectGrid.combine``), and a logistic fit (Platt) maps the sum to a log-odds
of stable. The model is then

    score(x) = bias + sum_i w_i [log p_stable,i(u_i) - log p_unstable,i(u_i)],  u_i = stage_i(x)

(density mode: without the unstable term) -- an ensemble of Gaussian-mixture likelihood ratios
over a few input stages, scored by the core in one call (model format version 4). Density
against ratio (``mode="auto"``) is decided with the way of combining, on the same
cross-validated combining. ``select_grid``
(:class:`SelectGrid`) says why each axis is there; ``selection_`` keeps every candidate's
cross-validated ROC AUC, the members and their weights, and goes into the model file.

Works for any feature dimension: nothing here assumes d = 40 or our sensor (the pressure
columns are passed in).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

from agpt.learning.selection import SelectGrid, select
from agpt.learning.stages import (
    COMPRESSIONS,
    PROJECTIONS,
    InputStage,
    Member,
    Settings,
    apply_quantiles,
    fit_gmm,
    fit_log_odds,
    fit_projection,
    fit_quantiles,
)
from agpt.learning.thresholds import ThresholdChoice, choose_threshold, paper_range, youden

__all__ = [
    "COMPRESSIONS",
    "PROJECTIONS",
    "InputStage",
    "Member",
    "Mode",
    "SelectGrid",
    "Settings",
    "StabilityEstimator",
    "ThresholdChoice",
    "apply_quantiles",
    "fit_gmm",
    "fit_log_odds",
    "fit_projection",
    "fit_quantiles",
]

Mode = Literal["density", "ratio", "auto"]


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
    #: > 0: Gaussianise every feature through this many quantile knots (after any log1p).
    quantiles: int = 0
    #: Linear projection before the mixtures: none | pca | pls | discriminant, onto
    #: n_projection directions.
    projection: str = "none"
    n_projection: int = 8
    #: Choose the model by grouped cross-validation inside fit() over ``select_grid`` (input
    #: transform, components, reg_covar, covariance type and, with mode="auto", density against
    #: ratio), combining the best candidates as ``select_grid.combine`` says; the fields above
    #: are then only the fallback.
    select: bool = False
    select_folds: int = 5
    select_seconds: float = 60.0  # stop trying new candidates after this long
    select_quantiles: int = 50  # knots when selection tries compress=quantile
    #: How candidates are ranked for the staged search: "pooled" = one ROC AUC over all
    #: out-of-fold scores, or "mean_fold" = the mean of the folds' AUCs.
    select_metric: str = "pooled"
    woe_bins: int = 6  # compress=woe: bins (quantile knots) per feature
    woe_prior: float = 2.0  # compress=woe: pseudo-count added to each class in each bin
    select_grid: SelectGrid = field(default_factory=SelectGrid)

    # Fitted state: input stages, members (score = bias + sum of weight x member score).
    mode_: Literal["density", "ratio"] | None = field(default=None, init=False)
    stages_: list[InputStage] = field(default_factory=list, init=False)
    members_: list[Member] = field(default_factory=list, init=False)
    bias_: float = field(default=0.0, init=False)
    threshold_: float | None = field(default=None, init=False)
    threshold_choice_: ThresholdChoice | None = field(default=None, init=False)
    validation_auc_: dict[str, float] = field(default_factory=dict, init=False)
    #: select=True: {"members": [...], "mode": ..., "cv_auc": ..., "tried": [...], ...}
    selection_: dict[str, Any] = field(default_factory=dict, init=False)
    settings_: Settings | None = field(default=None, init=False)  # the (first) member's

    # -- the single-member view (select=False, and the first member otherwise) -----------------
    @property
    def stable_(self) -> Any:
        return self.members_[0].stable if self.members_ else None

    @property
    def unstable_(self) -> Any:
        return self.members_[0].unstable if self.members_ else None

    def _stage0(self) -> InputStage | None:
        return self.stages_[0] if self.stages_ else None

    @property
    def log1p_scale_(self) -> np.ndarray | None:
        s = self._stage0()
        return None if s is None else s.log1p_scale

    @property
    def quantile_x_(self) -> np.ndarray | None:
        s = self._stage0()
        return None if s is None else s.quantile_x

    @property
    def quantile_z_(self) -> np.ndarray | None:
        s = self._stage0()
        return None if s is None else s.quantile_z

    @property
    def mean_(self) -> np.ndarray | None:
        s = self._stage0()
        return None if s is None else s.mean

    @property
    def scale_(self) -> np.ndarray | None:
        s = self._stage0()
        return None if s is None else s.scale

    @property
    def projection_(self) -> np.ndarray | None:
        s = self._stage0()
        return None if s is None else s.projection

    @property
    def is_ensemble(self) -> bool:
        """More than one member, or a weight/bias other than 1/0 (a format-4 file)."""
        return len(self.members_) != 1 or self.members_[0].weight != 1.0 or self.bias_ != 0.0

    # -- fitting -------------------------------------------------------------------------------
    def fit(
        self,
        X: npt.ArrayLike,
        y: npt.ArrayLike,
        groups: npt.ArrayLike | None = None,
    ) -> StabilityEstimator:
        """Fit on features X [n, d] and labels y (1 stable, 0 unstable); groups (e.g. object ids)
        make the validation and the model selection leave whole groups out."""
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
        if self.projection not in PROJECTIONS:
            raise ValueError(f"projection={self.projection!r}: expected one of {PROJECTIONS}")
        self._check_compression(Xa.shape[1])
        self.settings_ = None
        self.selection_ = {}
        self.stages_, self.members_, self.bias_ = [], [], 0.0
        if self.select:
            from threadpoolctl import threadpool_limits  # type: ignore[import-untyped]

            # One BLAS thread: the many small fits thrash when BLAS spreads each over the cores
            # (20-50x slower on the 2-core machine with another job running).
            with threadpool_limits(limits=1):
                select(self, Xa, ya, g)
            return self
        mode: Literal["density", "ratio"]
        if self.mode == "auto":
            auc = {m: self._cv_auc(Xa, ya, g, m) for m in ("density", "ratio")}
            self.validation_auc_ = auc
            # NaN (a fold without both classes) never wins.
            mode = "density" if auc["density"] > auc["ratio"] or np.isnan(auc["ratio"]) else "ratio"
        else:
            mode = self.mode
        self.mode_ = mode
        self._fit_single(Xa, ya, mode, self._settings())
        self.threshold_choice_ = self._choose_threshold(self.score(Xa), ya)
        self.threshold_ = self.threshold_choice_.threshold
        return self

    def _check_compression(self, d: int) -> None:
        cols = np.asarray(self.compress_columns, dtype=np.int64)
        if cols.size and (cols.min() < 0 or cols.max() >= d):
            raise ValueError(f"compress_columns {self.compress_columns} out of range for d={d}")
        if cols.size and not self.compress_factor > 0:
            raise ValueError(f"compress_factor={self.compress_factor}: must be positive")

    def _settings(self) -> Settings:
        """The settings the fields ask for (select=False), in selection terms."""
        compress = "log1p" if self.compress_columns else "none"
        if self.quantiles > 0:
            compress = "quantile"
        return Settings(
            compress,
            self.projection,
            self.n_projection if self.projection != "none" else 0,
            self.n_components,
            self.reg_covar,
            self.covariance_type,
        )

    def _fit_stage(self, X: np.ndarray, y: np.ndarray, st: Settings) -> tuple[InputStage, Any]:
        """Fit the input stage of settings ``st`` on X; returns it and the mixtures' data."""
        d = X.shape[1]
        cols = np.asarray(self.compress_columns, dtype=np.int64)
        log1p_scale = np.zeros(d)
        if cols.size and st.compress == "log1p":
            vals = X[:, cols]
            pos = vals[vals > 0]
            # One scale for all compressed columns: a dead taxel cannot give a zero divisor.
            log1p_scale[cols] = self.compress_factor * (float(np.median(pos)) if pos.size else 1.0)
        stage = InputStage(log1p_scale, None, None, np.zeros(d), np.ones(d), None)
        X = stage.compress(X)
        if st.compress == "quantile":
            q = self.quantiles if self.quantiles > 0 else self.select_quantiles
            stage.quantile_x, stage.quantile_z = fit_quantiles(X, q)
        elif st.compress == "woe":
            stage.quantile_x, stage.quantile_z = fit_log_odds(X, y, self.woe_bins, self.woe_prior)
        if stage.quantile_x is not None and stage.quantile_z is not None:
            X = apply_quantiles(X, stage.quantile_x, stage.quantile_z)
        stage.mean = X.mean(axis=0)
        std = X.std(axis=0)
        # A constant feature (a dead taxel) gets scale 1 instead of a division by zero.
        stage.scale = np.where(std > 1e-9 * max(1.0, float(np.abs(X).max())), std, 1.0)
        Z: np.ndarray = (X - stage.mean) / stage.scale
        if st.projection != "none":
            stage.projection = fit_projection(Z, y, st.projection, st.n_projection)
            Z = Z @ stage.projection.T
        return stage, Z

    def _fit_member(
        self, Z: np.ndarray, y: np.ndarray, st: Settings, mode: str, stage: int, weight: float
    ) -> Member:
        return Member(
            stage,
            self._gmm(Z[y == 1], st),
            self._gmm(Z[y == 0], st) if mode == "ratio" else None,
            weight,
            st,
        )

    def _fit_single(self, X: np.ndarray, y: np.ndarray, mode: str, st: Settings) -> None:
        self.settings_ = st
        stage, Z = self._fit_stage(X, y, st)
        self.stages_ = [stage]
        self.members_ = [self._fit_member(Z, y, st, mode, 0, 1.0)]
        self.bias_ = 0.0

    def _gmm(self, data: np.ndarray, st: Settings) -> Any:
        return fit_gmm(
            data,
            st.n_components,
            st.covariance_type,
            st.reg_covar,
            self.max_iter,
            self.init_params,
            self.random_state,
        )

    # -- model selection ---------------------------------------------------------------------
    def _folds(self, X: np.ndarray, y: np.ndarray, groups: np.ndarray | None, n: int) -> list[Any]:
        from sklearn.model_selection import GroupKFold, StratifiedKFold

        if groups is not None and len(np.unique(groups)) >= n:
            return list(GroupKFold(n_splits=n).split(X, y, groups))
        splitter = StratifiedKFold(n, shuffle=True, random_state=self.random_state)
        return list(splitter.split(X, y))

    def _cv_auc(self, X: np.ndarray, y: np.ndarray, groups: np.ndarray | None, mode: str) -> float:
        from sklearn.metrics import roc_auc_score

        splits = self._folds(X, y, groups, self.n_splits)
        scores = np.full(len(y), np.nan)
        st = self._settings()
        for train, test in splits:
            if len(np.unique(y[train])) < 2 or (y[train] == 1).sum() < self.n_components:
                continue
            if mode == "ratio" and (y[train] == 0).sum() < self.n_components:
                continue
            fold = replace(self, mode=mode, select=False)  # type: ignore[arg-type]  # unfitted
            fold.mode_ = mode  # type: ignore[assignment]
            fold._fit_single(X[train], y[train], mode, st)
            scores[test] = fold.score(X[test])
        ok = np.isfinite(scores)
        if ok.sum() < 2 or len(np.unique(y[ok])) < 2:
            return float("nan")
        return float(roc_auc_score(y[ok], scores[ok]))

    def _youden(self, scores: np.ndarray, y: np.ndarray) -> ThresholdChoice:
        return youden(scores, y)

    def _choose_threshold(self, scores: np.ndarray, y: np.ndarray) -> ThresholdChoice:
        return choose_threshold(
            scores,
            y,
            density=self.mode_ == "density",
            stable_gmm=self.stable_,
            range_min_j=self.range_min_j,
        )

    def paper_range(self) -> tuple[float, float]:
        """The paper's [a, b] in log space: min and max over components of log Lik_2sigma(i)."""
        if self.stable_ is None:
            raise RuntimeError("fit() first")
        return paper_range(self.stable_)

    # -- inference (training side; the controller uses the C++ core) -----------------------------
    def score(self, X: npt.ArrayLike) -> np.ndarray:
        """Higher = more stable: bias + sum over members of weight x (log p_stable(z), minus
        log p_unstable(z) in ratio mode); one member of weight 1 and bias 0 unless selected."""
        if not self.members_:
            raise RuntimeError("StabilityEstimator is not fitted")
        Xa = np.asarray(X, dtype=np.float64)
        d = self.stages_[0].dim
        if Xa.ndim != 2 or Xa.shape[1] != d:
            raise ValueError(f"X must have shape (n, {d}), got {Xa.shape}")
        Z = [stage.apply(Xa) for stage in self.stages_]
        s = np.full(Xa.shape[0], self.bias_)
        for m in self.members_:
            s = s + m.weight * m.score(Z[m.stage])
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
        """Write the model file the C++ core loads (``agpt.core.load_stability``): the format-2/3
        layout for one member of weight 1, the format-4 ensemble layout otherwise."""
        from agpt.learning.stability_file import save_estimator

        return save_estimator(self, path, features=features, data_sha=data_sha, metrics=metrics)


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

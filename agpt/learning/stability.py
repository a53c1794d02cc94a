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

``select=True`` chooses all of these (compression, projection, components, ``reg_covar``,
covariance type and, for ``mode="auto"``, density against ratio) by grouped cross-validation
inside :meth:`StabilityEstimator.fit`, within ``select_seconds``; the tried settings and their
cross-validated ROC AUCs are kept in ``selection_`` and written to the model file.

Works for any feature dimension: nothing here assumes d = 40 or our sensor (the pressure
columns are passed in).
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
import warnings
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

Mode = Literal["density", "ratio", "auto"]
PROJECTIONS = ("none", "pca", "pls", "discriminant")
COMPRESSIONS = ("none", "log1p", "quantile", "woe")


@dataclass(frozen=True)
class Settings:
    """One point of the model selection: what the estimator's fields would be set to."""

    #: none | log1p (the compress_columns) | quantile (every feature Gaussianised) | woe (every
    #: feature mapped to its binned log-odds of stable on the training rows)
    compress: str = "none"
    projection: str = "none"
    n_projection: int = 0
    n_components: int = 2
    reg_covar: float = 1e-3
    covariance_type: str = "full"

    def label(self) -> str:
        proj = "none" if self.projection == "none" else f"{self.projection}{self.n_projection}"
        return (
            f"compress={self.compress} projection={proj} K={self.n_components} "
            f"reg={self.reg_covar:g} cov={self.covariance_type}"
        )


@dataclass
class SelectGrid:
    """The settings model selection tries: every compression x projection with the ``base``
    mixture, then a coordinate search from the best, one choice at a time (components,
    reg_covar, covariance type, projection), ``rounds`` times."""

    compressions: tuple[str, ...] = ("none", "log1p", "quantile", "woe")
    projections: tuple[tuple[str, int], ...] = (
        ("none", 0),
        ("pca", 8),
        ("pls", 4),
        ("pls", 6),
        ("pls", 8),
        ("discriminant", 4),
    )
    n_components: tuple[int, ...] = (1, 2, 4)
    reg_covar: tuple[float, ...] = (0.03, 0.3, 1.0)
    covariance_types: tuple[str, ...] = ("full", "diag")
    base: Settings = field(
        default_factory=lambda: Settings(
            projection="pls", n_projection=8, n_components=2, reg_covar=0.3
        )
    )
    rounds: int = 2
    #: Above this many features the unprojected mixtures are not tried (full covariances in
    #: d = 72 cost most of the selection's time and did not beat the projections).
    max_unprojected_dim: int = 40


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
    #: > 0: Gaussianise every feature through this many quantile knots (after any log1p).
    quantiles: int = 0
    #: Linear projection before the mixtures: none | pca | pls | discriminant, onto
    #: n_projection directions.
    projection: str = "none"
    n_projection: int = 8
    #: Choose compression, projection, components, reg_covar, covariance type (and the mode,
    #: when mode="auto") by grouped cross-validation in fit(); the fields above are the fallback
    #: and are overwritten by the chosen settings.
    select: bool = False
    select_folds: int = 5
    select_seconds: float = 60.0  # stop trying new settings after this long (the best so far wins)
    select_quantiles: int = 50  # knots when selection tries compress=quantile
    #: What selection maximises: "pooled" = one ROC AUC over all out-of-fold scores, or
    #: "mean_fold" = the mean of the folds' AUCs (blind to score offsets between folds).
    select_metric: str = "pooled"
    woe_bins: int = 6  # compress=woe: bins (quantile knots) per feature
    woe_prior: float = 2.0  # compress=woe: pseudo-count added to each class in each bin
    select_grid: SelectGrid = field(default_factory=SelectGrid)

    # Fitted state.
    mode_: Literal["density", "ratio"] | None = field(default=None, init=False)
    log1p_scale_: np.ndarray | None = field(default=None, init=False)  # c per column, 0 = raw
    quantile_x_: np.ndarray | None = field(default=None, init=False)  # [d, q] knots, or None
    quantile_z_: np.ndarray | None = field(default=None, init=False)
    projection_: np.ndarray | None = field(default=None, init=False)  # [p, d], or None
    mean_: np.ndarray | None = field(default=None, init=False)
    scale_: np.ndarray | None = field(default=None, init=False)
    stable_: Any = field(default=None, init=False)
    unstable_: Any = field(default=None, init=False)
    threshold_: float | None = field(default=None, init=False)
    threshold_choice_: ThresholdChoice | None = field(default=None, init=False)
    validation_auc_: dict[str, float] = field(default_factory=dict, init=False)
    #: select=True: {"chosen": ..., "mode": ..., "cv_auc": ..., "tried": [...], "seconds": ...}
    selection_: dict[str, Any] = field(default_factory=dict, init=False)
    settings_: Settings | None = field(default=None, init=False)  # what fit() used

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

        if self.projection not in PROJECTIONS:
            raise ValueError(f"projection={self.projection!r}: expected one of {PROJECTIONS}")
        self.settings_ = None
        self.selection_ = {}
        if self.select:
            from threadpoolctl import threadpool_limits  # type: ignore[import-untyped]

            # One BLAS thread: the many small fits thrash when BLAS spreads each over the cores
            # (20-50x slower on the 2-core machine with another job running).
            with threadpool_limits(limits=1):
                self._select(Xa, ya, g)
        mode: Literal["density", "ratio"]
        if self.select and self.mode == "auto":
            mode = self.selection_["mode"]
        elif self.mode == "auto":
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

    def _compress(self, X: np.ndarray) -> np.ndarray:
        c = self.log1p_scale_
        if c is not None and c.any():
            on = c > 0
            X = X.copy()
            X[:, on] = np.log1p(np.maximum(X[:, on], 0.0) / c[on])
        if self.quantile_x_ is not None and self.quantile_z_ is not None:
            X = apply_quantiles(X, self.quantile_x_, self.quantile_z_)
        return X

    def _standardise(self, X: np.ndarray) -> np.ndarray:
        """Raw features -> what the mixtures see (compressed, standardised, projected)."""
        assert self.mean_ is not None and self.scale_ is not None
        out: np.ndarray = (self._compress(X) - self.mean_) / self.scale_
        if self.projection_ is not None:
            out = out @ self.projection_.T
        return out

    def _fit_transform(self, X: np.ndarray, y: np.ndarray, st: Settings) -> np.ndarray:
        """Fit the input stages for settings ``st`` on X; returns the mixtures' training data."""
        d = X.shape[1]
        cols = np.asarray(self.compress_columns, dtype=np.int64)
        if cols.size and (cols.min() < 0 or cols.max() >= d):
            raise ValueError(f"compress_columns {self.compress_columns} out of range for d={d}")
        if cols.size and not self.compress_factor > 0:
            raise ValueError(f"compress_factor={self.compress_factor}: must be positive")
        self.log1p_scale_ = np.zeros(d)
        if cols.size and st.compress == "log1p":
            vals = X[:, cols]
            pos = vals[vals > 0]
            # One scale for all compressed columns: a dead taxel cannot give a zero divisor.
            self.log1p_scale_[cols] = self.compress_factor * (
                float(np.median(pos)) if pos.size else 1.0
            )
        self.quantile_x_ = self.quantile_z_ = None
        X = self._compress(X)
        if st.compress == "quantile":
            q = self.quantiles if self.quantiles > 0 else self.select_quantiles
            self.quantile_x_, self.quantile_z_ = fit_quantiles(X, q)
            X = apply_quantiles(X, self.quantile_x_, self.quantile_z_)
        elif st.compress == "woe":
            self.quantile_x_, self.quantile_z_ = fit_log_odds(X, y, self.woe_bins, self.woe_prior)
            X = apply_quantiles(X, self.quantile_x_, self.quantile_z_)
        self.mean_ = X.mean(axis=0)
        std = X.std(axis=0)
        # A constant feature (a dead taxel) gets scale 1 instead of a division by zero.
        self.scale_ = np.where(std > 1e-9 * max(1.0, float(np.abs(X).max())), std, 1.0)
        Z: np.ndarray = (X - self.mean_) / self.scale_
        self.projection_ = None
        if st.projection != "none":
            self.projection_ = fit_projection(Z, y, st.projection, st.n_projection)
            Z = Z @ self.projection_.T
        return Z

    def _fit_mixtures(self, X: np.ndarray, y: np.ndarray, mode: str) -> None:
        st = self.settings_ if self.settings_ is not None else self._settings()
        self.settings_ = st
        Z = self._fit_transform(X, y, st)
        self.stable_ = self._gmm(Z[y == 1], st)
        self.unstable_ = self._gmm(Z[y == 0], st) if mode == "ratio" else None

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

    def _select(self, X: np.ndarray, y: np.ndarray, groups: np.ndarray | None) -> None:
        """Grouped cross-validation over ``select_grid`` (staged, see :class:`SelectGrid`)."""
        from sklearn.metrics import roc_auc_score

        t0 = time.perf_counter()
        grid = self.select_grid
        n_folds = self.select_folds
        if n_folds < 2:
            raise ValueError(f"select_folds={n_folds}: need at least 2")
        folds = self._folds(X, y, groups, n_folds)
        grouped = groups is not None and len(np.unique(groups)) >= n_folds
        d = X.shape[1]
        compressions = [
            c for c in grid.compressions if c != "log1p" or len(self.compress_columns) > 0
        ]
        for c in compressions:
            if c not in COMPRESSIONS:
                raise ValueError(f"select_grid.compressions: {c!r} not in {COMPRESSIONS}")
        projections = []
        for kind, k in grid.projections:
            if kind not in PROJECTIONS:
                raise ValueError(f"select_grid.projections: {kind!r} not in {PROJECTIONS}")
            if kind == "none" and d <= grid.max_unprojected_dim:
                projections.append((kind, 0))
            elif kind != "none" and k < d:  # a projection onto d or more dimensions adds nothing
                projections.append((kind, k))
        if not projections:
            raise ValueError(f"select_grid.projections: none applies to d={d}")
        cache: dict[tuple[str, str, int], list[tuple[np.ndarray, np.ndarray]]] = {}

        def fold_data(st: Settings) -> list[tuple[np.ndarray, np.ndarray]]:
            key = (st.compress, st.projection, st.n_projection)
            if key not in cache:
                out = []
                for tr, te in folds:
                    f = replace(self, select=False)
                    ztr = f._fit_transform(X[tr], y[tr], st)
                    out.append((ztr, f._standardise(X[te])))
                cache[key] = out
            return cache[key]

        tried: list[dict[str, Any]] = []
        best: tuple[float, Settings, str] | None = None
        modes = ("density", "ratio") if self.mode == "auto" else (self.mode,)

        def evaluate(st: Settings) -> None:
            nonlocal best
            if any(t["settings"] == st for t in tried):
                return
            if time.perf_counter() - t0 > self.select_seconds and best is not None:
                return
            scores = {m: np.full(len(y), np.nan) for m in modes}
            for (tr, te), (ztr, zte) in zip(folds, fold_data(st), strict=True):
                ytr = y[tr]
                if min((ytr == 1).sum(), (ytr == 0).sum()) < max(2, st.n_components):
                    continue
                ll_s = self._gmm(ztr[ytr == 1], st).score_samples(zte)
                if "density" in modes:
                    scores["density"][te] = ll_s
                if "ratio" in modes:
                    scores["ratio"][te] = ll_s - self._gmm(ztr[ytr == 0], st).score_samples(zte)
            aucs: dict[str, float] = {}
            for m, sc in scores.items():
                if self.select_metric == "mean_fold":
                    per = [
                        float(roc_auc_score(y[te], sc[te]))
                        for _, te in folds
                        if np.isfinite(sc[te]).all() and len(np.unique(y[te])) == 2
                    ]
                    aucs[m] = float(np.mean(per)) if per else float("nan")
                    continue
                ok = np.isfinite(sc)
                aucs[m] = (
                    float(roc_auc_score(y[ok], sc[ok]))
                    if ok.sum() > 1 and len(np.unique(y[ok])) == 2
                    else float("nan")
                )
            tried.append({"settings": st, "cv_auc": aucs})
            for m, a in aucs.items():
                if np.isfinite(a) and (best is None or a > best[0]):
                    best = (a, st, m)

        # Compression x projection with the base mixture, then a coordinate search: one choice
        # at a time from the best settings so far (components, reg_covar, covariance type,
        # then the projection again), ``rounds`` times; settings scored once are not rescored.
        joint: list[dict[str, Any]] = [
            {"compress": c, "projection": kind, "n_projection": k}
            for c in compressions
            for kind, k in projections
        ]
        mixture_axes: list[list[dict[str, Any]]] = [
            [{"n_components": k} for k in grid.n_components],
            [{"reg_covar": r} for r in grid.reg_covar],
            [{"covariance_type": c} for c in grid.covariance_types],
        ]
        proj_axis: list[dict[str, Any]] = [
            {"projection": kind, "n_projection": k} for kind, k in projections
        ]
        base = grid.base
        for change in joint:
            evaluate(replace(base, **change))
        for r in range(grid.rounds):
            for axis in [*mixture_axes, proj_axis] if r == 0 else [proj_axis, *mixture_axes]:
                current = best[1] if best is not None else base
                for change in axis:
                    evaluate(replace(current, **change))
        if best is None:
            raise ValueError(
                "model selection: no setting could be scored (too few samples of a class per fold)"
            )
        auc, chosen, mode = best
        at_chosen = next(t["cv_auc"] for t in tried if t["settings"] == chosen)
        self.settings_ = chosen
        self.validation_auc_ = dict(at_chosen)
        self.selection_ = {
            "chosen": dataclasses.asdict(chosen),
            "label": chosen.label(),
            "mode": mode,
            "cv_auc": auc,
            "folds": len(folds),
            "grouped": grouped,
            "seconds": time.perf_counter() - t0,
            "budget_exhausted": time.perf_counter() - t0 > self.select_seconds,
            "tried": [
                {"label": t["settings"].label(), **{f"auc_{m}": v for m, v in t["cv_auc"].items()}}
                for t in tried
            ],
        }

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
            fold = replace(self, mode=mode, select=False)  # type: ignore[arg-type]  # unfitted
            fold.mode_ = mode  # type: ignore[assignment]
            fold.settings_ = self.settings_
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
        assert self.mean_ is not None
        d = self.mean_.shape[0]
        if Xa.ndim != 2 or Xa.shape[1] != d:
            raise ValueError(f"X must have shape (n, {d}), got {Xa.shape}")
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
        all_metrics: dict[str, Any] = {"validation_auc": self.validation_auc_}
        if self.settings_ is not None:
            extra["agpt.stability.settings"] = json.dumps(dataclasses.asdict(self.settings_))
        if self.selection_:
            sel = {k: v for k, v in self.selection_.items() if k != "tried"}
            all_metrics["selection"] = {**sel, "tried": len(self.selection_["tried"])}
        all_metrics.update(metrics or {})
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
            quantile_x=self.quantile_x_,
            quantile_z=self.quantile_z_,
            projection=self.projection_,
        )


def fit_gmm(
    data: np.ndarray,
    n_components: int,
    covariance_type: str,
    reg_covar: float,
    max_iter: int = 100,
    init_params: str = "kmeans",
    random_state: int = 0,
) -> Any:
    """A scikit-learn GaussianMixture fitted on data (ConvergenceWarning silenced)."""
    from sklearn.mixture import GaussianMixture

    m = GaussianMixture(
        n_components=min(n_components, data.shape[0]),
        covariance_type=covariance_type,
        max_iter=max_iter,
        init_params=init_params,
        reg_covar=reg_covar,
        random_state=random_state,
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # ConvergenceWarning is reported through metrics
        return m.fit(data)


def fit_quantiles(X: np.ndarray, q: int) -> tuple[np.ndarray, np.ndarray]:
    """Knots (qx, qz) [d, q] that Gaussianise each column of X: qx = the empirical quantiles at
    p_j = (j + 1/2) / q, qz = the standard-normal quantiles there. Tied knots (a value held by
    many samples) share the mean of their qz, so the map is continuous and a tied value lands in
    the middle of its probability mass."""
    from scipy.stats import norm

    if q < 2:
        raise ValueError(f"quantiles={q}: need at least 2 knots")
    probs = (np.arange(q) + 0.5) / q
    qx = np.quantile(X, probs, axis=0).T.copy()  # [d, q]
    z = norm.ppf(probs)
    qz = np.tile(z, (X.shape[1], 1))
    for i in range(X.shape[1]):
        row = qx[i]
        start = 0
        for j in range(1, q + 1):
            if j == q or row[j] != row[start]:
                if j - start > 1:
                    qz[i, start:j] = z[start:j].mean()
                start = j
    return np.ascontiguousarray(qx), np.ascontiguousarray(qz)


def fit_log_odds(
    X: np.ndarray, y: np.ndarray, bins: int, prior: float
) -> tuple[np.ndarray, np.ndarray]:
    """Knots (qx, qz) [d, bins] that map each feature to its log-odds of stable: qx = the
    quantile knots of :func:`fit_quantiles`, qz[i, j] = log((stable + prior) / (unstable +
    prior)) over the training rows nearest to knot j (tied knots pool their rows). The weight
    of evidence of credit scoring: a supervised, per-feature, piecewise-linear map (the core's
    quantile map with other knot values)."""
    if prior <= 0:
        raise ValueError(f"woe_prior={prior}: must be positive")
    qx, _ = fit_quantiles(X, bins)
    qz = np.zeros_like(qx)
    stable = y == 1
    for i in range(X.shape[1]):
        kx = qx[i]
        seg = np.searchsorted((kx[1:] + kx[:-1]) / 2, X[:, i])  # the nearest knot
        a = np.bincount(seg[stable], minlength=bins).astype(np.float64)
        b = np.bincount(seg[~stable], minlength=bins).astype(np.float64)
        start = 0
        for j in range(1, bins + 1):  # tied knots: every member gets the pooled counts
            if j == bins or kx[j] != kx[start]:
                a[start:j], b[start:j] = a[start:j].sum(), b[start:j].sum()
                start = j
        qz[i] = np.log((a + prior) / (b + prior))
    return np.ascontiguousarray(qx), np.ascontiguousarray(qz)


def apply_quantiles(X: np.ndarray, qx: np.ndarray, qz: np.ndarray) -> np.ndarray:
    """The core's quantile map, column by column: qz[i, 0] up to qx[i, 0], qz[i, -1] from
    qx[i, -1] on, linear inside the segment that starts at the last knot <= x (the same
    arithmetic as cpp/src/gmm.cpp, so the two agree to rounding)."""
    out = np.empty_like(X, dtype=np.float64)
    q = qx.shape[1]
    for i in range(X.shape[1]):
        kx, kz, v = qx[i], qz[i], X[:, i]
        j = np.clip(np.searchsorted(kx, v, side="right") - 1, 0, q - 2)
        with np.errstate(divide="ignore", invalid="ignore"):
            inner = kz[j] + (v - kx[j]) * (kz[j + 1] - kz[j]) / (kx[j + 1] - kx[j])
        out[:, i] = np.where(v <= kx[0], kz[0], np.where(v >= kx[-1], kz[-1], inner))
    return out


def fit_projection(Z: np.ndarray, y: np.ndarray, kind: str, p: int) -> np.ndarray:
    """A learned linear map P [p, d] of standardised features Z [n, d]; each row scaled so the
    projected training data has unit variance.

    ``pca``: the p leading principal directions (whitened PCA). ``pls``: p partial least squares
    directions on the labels. ``discriminant``: the LDA direction and the p - 1 directions along
    which the stable and unstable covariances differ most (generalised eigenvectors of the two,
    by |log eigenvalue|: where a ratio of Gaussians separates the classes by spread)."""
    import scipy.linalg as sl

    n, d = Z.shape
    p = max(1, min(p, d))
    if kind == "pca":
        _, V = np.linalg.eigh(np.cov(Z, rowvar=False))
        W = V[:, ::-1][:, :p]
    elif kind == "pls":
        from sklearn.cross_decomposition import PLSRegression

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            W = PLSRegression(n_components=min(p, n - 1), scale=False).fit(Z, y).x_rotations_
    elif kind == "discriminant":
        shrink = 0.1 * np.eye(d)
        s1 = np.cov(Z[y == 1], rowvar=False) + shrink
        s0 = np.cov(Z[y == 0], rowvar=False) + shrink
        lda = np.linalg.solve((s1 + s0) / 2, Z[y == 1].mean(axis=0) - Z[y == 0].mean(axis=0))
        ev, V = sl.eigh(s1, s0)
        order = np.argsort(-np.abs(np.log(ev)))[: p - 1]
        W = np.column_stack([lda, V[:, order]])
    else:
        raise ValueError(f"projection={kind!r}: expected one of {PROJECTIONS[1:]}")
    sd = (Z @ W).std(axis=0)
    W = W / np.where(sd > 1e-12, sd, 1.0)
    return np.ascontiguousarray(W.T)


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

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
stacked: a non-negative logistic regression picks at most ``max_members`` of them and their
weights, and a logistic fit (Platt) maps the sum to a log-odds of stable. The model is then

    score(x) = bias + sum_i w_i [log p_stable,i(u_i) - log p_unstable,i(u_i)],  u_i = stage_i(x)

(density mode: without the unstable term) -- an ensemble of Gaussian-mixture likelihood ratios
over a few input stages, scored by the core in one call (model format version 4). Density
against ratio (``mode="auto"``) is decided by the combined out-of-fold AUC. ``select_grid``
(:class:`SelectGrid`) says why each axis is there; ``selection_`` keeps every candidate's
cross-validated ROC AUC, the members and their weights, and goes into the model file.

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
    """One candidate of the model selection: an input transform and a mixture."""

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

    def transform(self) -> tuple[str, str, int]:
        return (self.compress, self.projection, self.n_projection)


@dataclass
class SelectGrid:
    """The candidate space of ``select=True`` and how the candidates are combined.

    Every axis is there for a reason that does not depend on one data set (docs/model_files.md,
    docs/training/real_data.md):

    * ``compressions`` -- the shape of each feature's marginal: ``none`` (features already near
      Gaussian), ``quantile`` (skewed, bounded or saturating sensor values Gaussianised without
      the labels), ``woe`` (each feature's own evidence, the binned log-odds of stable: a
      non-monotone or saturating relation to the label that no Gaussian on the raw value
      captures); ``log1p`` joins when pressure columns are named.
    * ``projections`` -- the dimension the mixtures see: ``none`` (only up to
      ``max_unprojected_dim`` features: full covariances in more dimensions than that cannot be
      estimated from a few thousand rows), ``pca`` (the data's own directions), ``pls`` onto 2,
      4, 8 or 16 directions (the label's directions, a doubling grid), ``discriminant`` (the LDA
      direction plus where the two classes' spreads differ most).
    * ``n_components`` 1, 2, 4 (a doubling grid: one blob per class, or several grasp types),
      ``reg_covar`` one decade apart from 1e-3 to 10 on unit-variance inputs (from almost
      unregularised to almost spherical), ``covariance_types`` full or diagonal.

    The search is staged so that it fits ``select_seconds``: (1) every transform with the
    ``screen`` mixtures; (2) the mixture grid on the ``top_transforms`` best transforms; (3) the
    candidates' out-of-fold scores are combined (``combine``): ``stack`` = non-negative
    L2-penalised logistic regression of the label on the standardised scores, keeping at most
    ``max_members`` (Breiman's stacking: a weighted product of the mixtures' likelihood
    ratios, an ensemble of Gaussian mixtures); ``best`` = the single best candidate. With
    ``calibrate`` the combined score is mapped to a log-odds of stable by a logistic fit on the
    same out-of-fold scores (Platt): each training set's selection ends on one scale."""

    compressions: tuple[str, ...] = ("none", "quantile", "woe")
    projections: tuple[tuple[str, int], ...] = (
        ("none", 0),
        ("pca", 8),
        ("pls", 2),
        ("pls", 4),
        ("pls", 8),
        ("pls", 16),
        ("discriminant", 4),
    )
    screen: tuple[tuple[int, float, str], ...] = ((1, 0.01, "full"), (1, 1.0, "full"))
    top_transforms: int = 3
    n_components: tuple[int, ...] = (1, 2, 4)
    reg_covar: tuple[float, ...] = (1e-3, 1e-2, 0.1, 1.0, 10.0)
    covariance_types: tuple[str, ...] = ("full", "diag")
    #: Above this many features the unprojected mixtures are not tried.
    max_unprojected_dim: int = 40
    combine: str = "stack"  # stack | best
    max_members: int = 8
    #: L2 penalty on the stacking weights (per row of the mean log-loss; scores standardised).
    stack_penalty: float = 1e-2
    calibrate: bool = True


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
class InputStage:
    """Raw features -> what a mixture sees: log1p of the pressure columns (c > 0), the knot map
    (quantile or woe), standardisation, the projection. The core computes the same
    (``input.*`` tensors, or ``stage{j}.input.*`` in an ensemble file)."""

    log1p_scale: np.ndarray  # [d], 0 = not compressed
    quantile_x: np.ndarray | None  # [d, q]
    quantile_z: np.ndarray | None
    mean: np.ndarray  # [d]
    scale: np.ndarray  # [d]
    projection: np.ndarray | None  # [p, d]

    def compress(self, X: np.ndarray) -> np.ndarray:
        c = self.log1p_scale
        if c.any():
            on = c > 0
            X = X.copy()
            X[:, on] = np.log1p(np.maximum(X[:, on], 0.0) / c[on])
        if self.quantile_x is not None and self.quantile_z is not None:
            X = apply_quantiles(X, self.quantile_x, self.quantile_z)
        return X

    def apply(self, X: np.ndarray) -> np.ndarray:
        out: np.ndarray = (self.compress(X) - self.mean) / self.scale
        if self.projection is not None:
            out = out @ self.projection.T
        return out

    @property
    def dim(self) -> int:
        return int(self.mean.shape[0])


@dataclass
class Member:
    """One mixture (density) or pair (ratio) on an input stage, with its weight in the sum."""

    stage: int
    stable: Any
    unstable: Any | None
    weight: float
    settings: Settings

    def score(self, Z: np.ndarray) -> np.ndarray:
        s: np.ndarray = self.stable.score_samples(Z)
        if self.unstable is not None:
            s = s - self.unstable.score_samples(Z)
        return s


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
                self._select(Xa, ya, g)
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

    def _transforms(self, d: int) -> list[tuple[str, str, int]]:
        grid = self.select_grid
        compressions = [c for c in grid.compressions if c != "log1p"]
        if self.compress_columns:
            compressions = ["log1p", *compressions]  # named pressure columns: log1p too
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
        if not compressions:
            raise ValueError("select_grid.compressions: empty")
        return [(c, kind, k) for c in compressions for kind, k in projections]

    def _select(self, X: np.ndarray, y: np.ndarray, groups: np.ndarray | None) -> None:
        """Staged grouped cross-validation over ``select_grid``, then the combination of the
        candidates' out-of-fold scores (see :class:`SelectGrid`); fits the chosen members."""
        from sklearn.metrics import roc_auc_score

        t0 = time.perf_counter()
        grid = self.select_grid
        if grid.combine not in ("stack", "best"):
            raise ValueError(f"select_grid.combine={grid.combine!r}: expected 'stack' or 'best'")
        if self.select_metric not in ("pooled", "mean_fold"):
            raise ValueError(f"select_metric={self.select_metric!r}: expected pooled or mean_fold")
        n_folds = self.select_folds
        if n_folds < 2:
            raise ValueError(f"select_folds={n_folds}: need at least 2")
        folds = self._folds(X, y, groups, n_folds)
        grouped = groups is not None and len(np.unique(groups)) >= n_folds
        transforms = self._transforms(X.shape[1])
        modes: tuple[str, ...] = ("density", "ratio") if self.mode == "auto" else (self.mode,)
        cache: dict[tuple[str, str, int], list[tuple[np.ndarray, np.ndarray]]] = {}

        def fold_data(st: Settings) -> list[tuple[np.ndarray, np.ndarray]]:
            key = st.transform()
            if key not in cache:
                out = []
                for tr, te in folds:
                    stage, ztr = self._fit_stage(X[tr], y[tr], st)
                    out.append((ztr, stage.apply(X[te])))
                cache[key] = out
            return cache[key]

        def auc_of(sc: np.ndarray) -> float:
            ok = np.isfinite(sc)
            if self.select_metric == "mean_fold":
                per = [
                    float(roc_auc_score(y[te], sc[te]))
                    for _, te in folds
                    if ok[te].all() and len(np.unique(y[te])) == 2
                ]
                return float(np.mean(per)) if per else float("nan")
            if ok.sum() < 2 or len(np.unique(y[ok])) < 2:
                return float("nan")
            return float(roc_auc_score(y[ok], sc[ok]))

        tried: list[dict[str, Any]] = []
        oof: dict[tuple[Settings, str], np.ndarray] = {}
        seen: set[Settings] = set()
        exhausted = False

        def evaluate(st: Settings) -> None:
            nonlocal exhausted
            if st in seen:
                return
            if time.perf_counter() - t0 > self.select_seconds and tried:
                exhausted = True
                return
            seen.add(st)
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
            aucs = {m: auc_of(sc) for m, sc in scores.items()}
            tried.append({"settings": st, "cv_auc": aucs})
            for m, sc in scores.items():
                if np.isfinite(sc).all() and np.isfinite(aucs[m]):
                    oof[(st, m)] = sc

        def best_auc(st: Settings) -> float:
            t = next((t for t in tried if t["settings"] == st), None)
            vals = [v for v in (t["cv_auc"].values() if t else ()) if np.isfinite(v)]
            return max(vals) if vals else float("-inf")

        # (1) every transform with the screening mixtures.
        for tkey in transforms:
            for k, reg, cov in grid.screen:
                evaluate(Settings(*tkey, k, reg, cov))
        # (2) the mixture grid on the best transforms.
        rank = sorted(
            transforms,
            key=lambda tk: (
                -max(best_auc(Settings(tk[0], tk[1], tk[2], k, r, c)) for k, r, c in grid.screen)
            ),
        )
        for tkey in rank[: max(1, grid.top_transforms)]:
            for k in grid.n_components:
                for reg in grid.reg_covar:
                    for cov in grid.covariance_types:
                        evaluate(Settings(*tkey, k, reg, cov))
        if not oof:
            raise ValueError(
                "model selection: no setting could be scored (too few samples of a class per fold)"
            )
        # (3) combine, per mode; the mode with the better combined out-of-fold AUC wins.
        combos = {}
        for m in modes:
            cands = [st for (st, mm) in oof if mm == m]
            if cands:
                combos[m] = self._combine(cands, [oof[(st, m)] for st in cands], y)
        mode = max(combos, key=lambda m: combos[m]["cv_auc"])
        combo = combos[mode]
        self.mode_ = mode  # type: ignore[assignment]

        # Fit the chosen members on every row (one input stage per distinct transform).
        stage_of: dict[tuple[str, str, int], int] = {}
        data: list[np.ndarray] = []
        members: list[Member] = []
        for st, w in zip(combo["settings"], combo["weights"], strict=True):
            key = st.transform()
            if key not in stage_of:
                stage, Z = self._fit_stage(X, y, st)
                stage_of[key] = len(self.stages_)
                self.stages_.append(stage)
                data.append(Z)
            j = stage_of[key]
            members.append(self._fit_member(data[j], y, st, mode, j, w))
        self.members_ = members
        self.bias_ = combo["bias"]
        self.settings_ = members[0].settings
        at_first = next(t["cv_auc"] for t in tried if t["settings"] == self.settings_)
        self.validation_auc_ = {**at_first, "combined": combo["cv_auc"]}
        # Threshold: Youden-optimal on the combined out-of-fold scores (held-out objects).
        self.threshold_choice_ = self._youden(combo["oof"], y)
        self.threshold_choice_.note = (
            "Youden-optimal on the combined out-of-fold scores of the model selection"
        )
        self.threshold_ = self.threshold_choice_.threshold
        self.selection_ = {
            "label": " + ".join(
                f"{w:.3g} x [{st.label()}]"
                for st, w in zip(combo["settings"], combo["weights"], strict=True)
            ),
            "members": [
                {"settings": dataclasses.asdict(st), "label": st.label(), "weight": w}
                for st, w in zip(combo["settings"], combo["weights"], strict=True)
            ],
            "bias": combo["bias"],
            "combine": grid.combine,
            "calibrated": grid.calibrate,
            "mode": mode,
            "cv_auc": combo["cv_auc"],
            "cv_auc_by_mode": {m: c["cv_auc"] for m, c in combos.items()},
            "best_single_cv_auc": combo["best_single"],
            "folds": len(folds),
            "grouped": grouped,
            "top_transforms": [
                Settings(*tk).label().split(" K=")[0] for tk in rank[: grid.top_transforms]
            ],
            "seconds": time.perf_counter() - t0,
            "budget_exhausted": exhausted,
            "tried": [
                {"label": t["settings"].label(), **{f"auc_{m}": v for m, v in t["cv_auc"].items()}}
                for t in tried
            ],
        }

    def _combine(
        self, cands: list[Settings], scores: list[np.ndarray], y: np.ndarray
    ) -> dict[str, Any]:
        """Combine candidates' out-of-fold scores: weights and bias of score = bias + sum w_i
        s_i, the chosen candidates, the combined out-of-fold scores and their ROC AUC."""
        from sklearn.metrics import roc_auc_score

        grid = self.select_grid
        S = np.column_stack(scores)
        sd = S.std(axis=0)
        sd = np.where(sd > 0, sd, 1.0)
        single = np.array([roc_auc_score(y, S[:, i]) for i in range(S.shape[1])])
        if grid.combine == "best":
            keep = [int(np.argmax(single))]
            w_std = np.ones(1)
            b = 0.0
        else:
            Zs = S / sd
            w_all, _ = _nonneg_logistic(Zs, y, grid.stack_penalty)
            order = np.argsort(-w_all, kind="stable")
            keep = [int(i) for i in order[: grid.max_members] if w_all[i] > 1e-6 * w_all.max()]
            if not keep:  # every weight zero: the best single candidate
                keep = [int(np.argmax(single))]
            w_std, b = _nonneg_logistic(Zs[:, keep], y, grid.stack_penalty)
            if not (w_std > 0).any():
                keep, w_std, b = [int(np.argmax(single))], np.ones(1), 0.0
        weights = w_std / sd[keep] if grid.combine == "stack" else w_std
        comb = S[:, keep] @ weights + b
        if grid.calibrate:
            a, c = _platt(comb, y)
            weights, b, comb = a * weights, a * b + c, a * comb + c
        nz = weights > 0
        chosen = [cands[i] for i, z in zip(keep, nz, strict=True) if z]
        return {
            "settings": chosen,
            "weights": [float(w) for w in weights[nz]],
            "bias": float(b),
            "oof": comb,
            "cv_auc": float(roc_auc_score(y, comb)),
            "best_single": float(single.max()),
        }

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
        from sklearn.metrics import roc_curve

        fpr, tpr, thr = roc_curve(y, scores)
        finite = np.isfinite(thr)
        fpr, tpr, thr = fpr[finite], tpr[finite], thr[finite]
        best = int(np.argmax(tpr - fpr))  # Youden's J: the ROC point farthest above chance
        return ThresholdChoice(float(thr[best]), float(tpr[best]), float(fpr[best]))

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
        from agpt.learning.export import export_stability, export_stability_ensemble

        if not self.members_ or self.threshold_ is None:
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
        if self.is_ensemble:
            extra["agpt.stability.members"] = json.dumps(
                [dataclasses.asdict(m.settings) for m in self.members_]
            )
            return export_stability_ensemble(
                self.stages_,
                [(m.stage, m.stable, m.unstable, m.weight) for m in self.members_],
                path,
                bias=self.bias_,
                threshold=self.threshold_,
                features=features,
                data_sha=data_sha,
                metrics=all_metrics,
                extra=extra,
            )
        stage = self.stages_[0]
        return export_stability(
            self.stable_,
            path,
            threshold=self.threshold_,
            unstable_gmm=self.unstable_,
            mean=stage.mean,
            scale=stage.scale,
            features=features,
            data_sha=data_sha,
            metrics=all_metrics,
            extra=extra,
            log1p_scale=stage.log1p_scale,
            quantile_x=stage.quantile_x,
            quantile_z=stage.quantile_z,
            projection=stage.projection,
        )


def _nonneg_logistic(Z: np.ndarray, y: np.ndarray, penalty: float) -> tuple[np.ndarray, float]:
    """Weights w >= 0 and a free intercept b minimising the mean log-loss of P(stable) =
    sigmoid(b + Z w) plus ``penalty`` x |w|^2 (L-BFGS-B; deterministic)."""
    from scipy.optimize import minimize

    n, m = Z.shape
    t = 2.0 * y - 1.0  # +1 stable, -1 unstable

    def f(theta: np.ndarray) -> tuple[float, np.ndarray]:
        w, b = theta[:m], theta[m]
        margin = t * (Z @ w + b)
        loss = np.logaddexp(0.0, -margin)
        r = -t * _sigmoid(-margin) / n  # d loss / d (Z w + b), per row
        grad = np.concatenate([Z.T @ r + 2.0 * penalty * w, [r.sum()]])
        return float(loss.mean() + penalty * w @ w), grad

    x0 = np.zeros(m + 1)
    res = minimize(
        f,
        x0,
        jac=True,
        method="L-BFGS-B",
        bounds=[(0.0, None)] * m + [(None, None)],
        options={"maxiter": 500},
    )
    return np.asarray(res.x[:m]), float(res.x[m])


def _platt(s: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    """(a, c) of P(stable) = sigmoid(a s + c) by maximum likelihood, a kept > 0 (a ranking is
    never reversed: a flat or inverted score keeps its scale, a = 1)."""
    sd = float(s.std()) or 1.0
    z = s / sd
    w, c = _nonneg_logistic(z[:, None], y, 1e-6)
    a = float(w[0]) / sd
    return (a, c) if a > 0 else (1.0, 0.0)


def _sigmoid(x: np.ndarray) -> np.ndarray:
    out: np.ndarray = np.exp(-np.logaddexp(0.0, -x))
    return out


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

"""Model selection of the stability estimator (``select=True``): the candidate space, the staged
grouped cross-validation over it, and the fit of the chosen members.

See :class:`SelectGrid` for why each axis is there and :mod:`agpt.learning.stacking` for how the
candidates are combined.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from agpt.learning.stacking import combine
from agpt.learning.stages import COMPRESSIONS, PROJECTIONS, Member, Settings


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
    ratios, an ensemble of Gaussian mixtures); ``best`` = the single best candidate;
    ``average`` = the equal-weight sum of the standardised scores of the best candidate of
    each of the ``max_members`` best transforms (no weights fitted, so nothing that can fit a
    few objects' particulars; one per transform, because the mixtures of one transform differ
    little); ``auto``
    = whichever of the three (and, with mode auto, of density and ratio) scores the higher ROC
    AUC when the combining itself is cross-validated over the same folds (the weights or the
    best candidate chosen on the other folds' out-of-fold scores, then applied to the fold's).
    A stack fitted and judged on the same scores is optimistic: on a few objects it fits their
    particulars, and on the simulated sets (nine training objects) the single best candidate
    generalises better. The figure ranks the ways; it is not an unbiased estimate (a fold's
    out-of-fold scores come from mixtures that saw the other folds, and the candidates were
    screened on every fold). Each way is Platt-scaled inside every fold of that check, so that
    an uncalibrated single best is not penalised for its folds' different scales. With
    ``calibrate`` the combined score is mapped to a log-odds of stable
    by a logistic fit on the same out-of-fold scores (Platt): each training set's selection
    ends on one scale. The average only with ``calibrate_average``: its scale is fixed by its
    construction already (a table's default leaves it off, ``agpt.learning.table.TABLE_GRID``)."""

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
    combine: str = "auto"  # auto | stack | best | average
    max_members: int = 8
    #: L2 penalty on the stacking weights (per row of the mean log-loss; scores standardised).
    stack_penalty: float = 1e-2
    calibrate: bool = True
    #: The average is Platt-scaled too (with ``calibrate``). Off: its members are standardised
    #: and equally weighted, so its scale is fixed by construction and its zero is the
    #: mixtures' own (equal likelihoods); a slope and an intercept fitted on each training
    #: set's out-of-fold scores only put that set's noise between models fitted on different
    #: sets (docs/training/real_data.md). Off only with ``combine="average"``: with ``auto``,
    #: models of one training set and another could then end on different scales.
    calibrate_average: bool = True


def candidate_transforms(est: Any, d: int) -> list[tuple[str, str, int]]:
    """The (compression, projection, directions) transforms ``est.select_grid`` offers for d
    features (log1p too when ``est.compress_columns`` name pressure columns)."""
    grid = est.select_grid
    compressions = [c for c in grid.compressions if c != "log1p"]
    if est.compress_columns:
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


def select(est: Any, X: np.ndarray, y: np.ndarray, groups: np.ndarray | None) -> None:
    """Staged grouped cross-validation over ``est.select_grid``, then the combination of the
    candidates' out-of-fold scores (see :class:`SelectGrid`); fits the chosen members into
    ``est`` (a :class:`~agpt.learning.stability.StabilityEstimator`)."""
    from sklearn.metrics import roc_auc_score

    t0 = time.perf_counter()
    grid = est.select_grid
    if grid.combine not in ("auto", "stack", "best", "average"):
        raise ValueError(
            f"select_grid.combine={grid.combine!r}: expected 'auto', 'stack', 'best' or 'average'"
        )
    if not grid.calibrate_average and grid.combine != "average":
        raise ValueError(
            f"select_grid.calibrate_average=False needs combine='average', not "
            f"{grid.combine!r}: models whose ways differ would end on different scales"
        )
    if est.select_metric not in ("pooled", "mean_fold"):
        raise ValueError(f"select_metric={est.select_metric!r}: expected pooled or mean_fold")
    n_folds = est.select_folds
    if n_folds < 2:
        raise ValueError(f"select_folds={n_folds}: need at least 2")
    folds = est._folds(X, y, groups, n_folds)
    grouped = groups is not None and len(np.unique(groups)) >= n_folds
    transforms = candidate_transforms(est, X.shape[1])
    modes: tuple[str, ...] = ("density", "ratio") if est.mode == "auto" else (est.mode,)
    cache: dict[tuple[str, str, int], list[tuple[np.ndarray, np.ndarray]]] = {}

    def fold_data(st: Settings) -> list[tuple[np.ndarray, np.ndarray]]:
        key = st.transform()
        if key not in cache:
            out = []
            for tr, te in folds:
                stage, ztr = est._fit_stage(X[tr], y[tr], st)
                out.append((ztr, stage.apply(X[te])))
            cache[key] = out
        return cache[key]

    def auc_of(sc: np.ndarray) -> float:
        ok = np.isfinite(sc)
        if est.select_metric == "mean_fold":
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
        if time.perf_counter() - t0 > est.select_seconds and tried:
            exhausted = True
            return
        seen.add(st)
        scores = {m: np.full(len(y), np.nan) for m in modes}
        for (tr, te), (ztr, zte) in zip(folds, fold_data(st), strict=True):
            ytr = y[tr]
            if min((ytr == 1).sum(), (ytr == 0).sum()) < max(2, st.n_components):
                continue
            ll_s = est._gmm(ztr[ytr == 1], st).score_samples(zte)
            if "density" in modes:
                scores["density"][te] = ll_s
            if "ratio" in modes:
                scores["ratio"][te] = ll_s - est._gmm(ztr[ytr == 0], st).score_samples(zte)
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
    # (3) combine, per mode and way; the pair whose combining scores the higher ROC AUC when
    # it is cross-validated itself wins (with one way and one mode there is nothing to choose).
    hows = ("stack", "best", "average") if grid.combine == "auto" else (grid.combine,)
    pairs = [(m, how) for m in modes for how in hows if any(mm == m for _, mm in oof)]
    cands = {m: [st for (st, mm) in oof if mm == m] for m in modes}

    def platt(how: str, calibrate: bool) -> bool:
        return calibrate and (how != "average" or grid.calibrate_average)

    def combined(
        m: str, how: str, rows: np.ndarray | None = None, calibrate: bool = grid.calibrate
    ) -> dict[str, Any]:
        return combine(
            range(len(cands[m])),
            [oof[(st, m)] if rows is None else oof[(st, m)][rows] for st in cands[m]],
            y if rows is None else y[rows],
            how=how,
            max_members=grid.max_members,
            penalty=grid.stack_penalty,
            calibrate=platt(how, calibrate),
            keys=[st.transform() for st in cands[m]],
        )

    def crossvalidated(m: str, how: str) -> float:
        out = np.full(len(y), np.nan)
        for tr, te in folds:
            c = combined(m, how, tr, calibrate=True)
            out[te] = c["bias"] + sum(
                w * oof[(cands[m][i], m)][te]
                for i, w in zip(c["settings"], c["weights"], strict=True)
            )
        return auc_of(out)

    honest = {p: crossvalidated(*p) for p in pairs} if len(pairs) > 1 else {}
    # A NaN (an out-of-fold score that is not finite) never wins.
    mode, how = max(pairs, key=lambda p: np.nan_to_num(honest.get(p, 0.0), nan=-np.inf))
    combos = {m: combined(m, h) for m, h in pairs if h == how}
    combo = combos[mode]
    combo["settings"] = [cands[mode][i] for i in combo["settings"]]
    est.mode_ = mode

    # Fit the chosen members on every row (one input stage per distinct transform).
    stage_of: dict[tuple[str, str, int], int] = {}
    data: list[np.ndarray] = []
    members: list[Member] = []
    for st, w in zip(combo["settings"], combo["weights"], strict=True):
        key = st.transform()
        if key not in stage_of:
            stage, Z = est._fit_stage(X, y, st)
            stage_of[key] = len(est.stages_)
            est.stages_.append(stage)
            data.append(Z)
        j = stage_of[key]
        members.append(est._fit_member(data[j], y, st, mode, j, w))
    est.members_ = members
    est.bias_ = combo["bias"]
    est.settings_ = members[0].settings
    at_first = next(t["cv_auc"] for t in tried if t["settings"] == est.settings_)
    est.validation_auc_ = {**at_first, "combined": combo["cv_auc"]}
    # Threshold: Youden-optimal on the combined out-of-fold scores (held-out objects).
    est.threshold_choice_ = est._youden(combo["oof"], y)
    est.threshold_choice_.note = (
        "Youden-optimal on the combined out-of-fold scores of the model selection"
    )
    est.threshold_ = est.threshold_choice_.threshold
    est.selection_ = {
        "label": " + ".join(
            f"{w:.3g} x [{st.label()}]"
            for st, w in zip(combo["settings"], combo["weights"], strict=True)
        ),
        "members": [
            {"settings": dataclasses.asdict(st), "label": st.label(), "weight": w}
            for st, w in zip(combo["settings"], combo["weights"], strict=True)
        ],
        "bias": combo["bias"],
        "combine": how,
        "combine_cv_auc": {f"{m} {h}": v for (m, h), v in honest.items()},
        "calibrated": platt(how, grid.calibrate),
        "mode": mode,
        "cv_auc": combo["cv_auc"],
        # In-sample (combined and judged on the same scores), for the chosen way; the figures
        # that chose the mode and the way are combine_cv_auc.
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

"""Writer of the stability model (kind ``stability``): one mixture or a stable/unstable pair
(format 2/3), or an ensemble of mixtures over several input stages (format 4); tensor names and
metadata in docs/model_files.md."""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from agpt.layout import STABILITY_FEATURES
from agpt.learning.model_file import (
    BASE_FORMAT_VERSION,
    ENSEMBLE_FORMAT_VERSION,
    FORMAT_VERSION,
    base_metadata,
    write_model_file,
)


def gmm_full_parameters(gmm: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(weights [K], means [K, d], precisions_cholesky [K, d, d]) of a fitted scikit-learn
    GaussianMixture of any covariance type, as full upper-triangular factors."""
    for attr in ("weights_", "means_", "precisions_cholesky_", "covariance_type"):
        if not hasattr(gmm, attr):
            raise ValueError(f"not a fitted GaussianMixture: missing {attr}")
    w = np.asarray(gmm.weights_, dtype=np.float64)
    mu = np.asarray(gmm.means_, dtype=np.float64)
    pc = np.asarray(gmm.precisions_cholesky_, dtype=np.float64)
    k, d = mu.shape
    kind = gmm.covariance_type
    if kind == "full":
        full = pc
    elif kind == "tied":
        full = np.broadcast_to(pc, (k, d, d)).copy()
    elif kind == "diag":
        full = np.stack([np.diag(pc[i]) for i in range(k)])
    elif kind == "spherical":
        full = np.stack([np.eye(d) * pc[i] for i in range(k)])
    else:
        raise ValueError(f"unknown covariance_type {kind!r}")
    return w, mu, np.ascontiguousarray(full)


def _stability_metadata(
    d: int,
    features: Sequence[str] | None,
    threshold: float,
    mode: str,
    data_sha: str | None,
    metrics: Mapping[str, Any] | None,
    placeholder: bool,
    extra: Mapping[str, str] | None,
    version: int,
) -> dict[str, str]:
    """The metadata every stability file carries (one mixture or an ensemble): checks the
    threshold and the feature names against the input dimension ``d``."""
    if not np.isfinite(threshold):
        raise ValueError(f"threshold {threshold} is not finite")
    if features is None:
        features = (
            STABILITY_FEATURES if d == len(STABILITY_FEATURES) else [f"x{i}" for i in range(d)]
        )
    if len(features) != d:
        raise ValueError(f"{len(features)} feature names for d={d}")
    return base_metadata(
        "stability",
        features,
        ("score",),
        data_sha=data_sha,
        metrics=metrics,
        placeholder=placeholder,
        extra={
            "agpt.stability.mode": mode,
            "agpt.threshold": repr(float(threshold)),
            **(extra or {}),
        },
        version=version,
    )


def _checked_knots(
    quantile_x: npt.ArrayLike | None, quantile_z: npt.ArrayLike | None, d: int
) -> tuple[np.ndarray, np.ndarray] | None:
    """The quantile-map knots (qx, qz) [d, q] of a stage as float64, checked; None without."""
    if (quantile_x is None) != (quantile_z is None):
        raise ValueError("quantile_x and quantile_z go together")
    if quantile_x is None:
        return None
    qx = np.asarray(quantile_x, dtype=np.float64)
    qz = np.asarray(quantile_z, dtype=np.float64)
    if qx.ndim != 2 or qx.shape[0] != d or qz.shape != qx.shape or qx.shape[1] < 2:
        raise ValueError(
            f"quantile_x/quantile_z must both have shape ({d}, q >= 2), got "
            f"{qx.shape} and {qz.shape}"
        )
    if (np.diff(qx, axis=1) < 0).any():
        raise ValueError("quantile_x knots must be non-decreasing along each row")
    return qx, qz


def _checked_log1p_scale(log1p_scale: npt.ArrayLike, d: int) -> np.ndarray:
    """The log1p divisors c [d] of a stage as float64, checked (finite, >= 0; 0 = off)."""
    c = np.asarray(log1p_scale, dtype=np.float64)
    if c.shape != (d,) or not np.isfinite(c).all() or (c < 0).any():
        raise ValueError(f"log1p_scale must have shape ({d},) with finite entries >= 0")
    return c


def export_stability(
    stable_gmm: Any,
    path: str | Path,
    *,
    threshold: float,
    unstable_gmm: Any | None = None,
    mean: npt.ArrayLike | None = None,
    scale: npt.ArrayLike | None = None,
    features: Sequence[str] | None = None,
    data_sha: str | None = None,
    metrics: Mapping[str, Any] | None = None,
    placeholder: bool = False,
    extra: Mapping[str, str] | None = None,
    log1p_scale: npt.ArrayLike | None = None,
    quantile_x: npt.ArrayLike | None = None,
    quantile_z: npt.ArrayLike | None = None,
    projection: npt.ArrayLike | None = None,
) -> Path:
    """Write a stability model: density mode (one mixture) or ratio mode (stable and unstable).

    ``mean``/``scale`` standardise the raw feature vector before the mixtures (identity when not
    given); the mixtures must have been fitted on standardised features. ``log1p_scale`` [d]
    (optional) compresses features first: x <- log1p(max(x, 0) / c) where c > 0, unchanged
    where c = 0 (tensor ``input.log1p_scale``). ``quantile_x``/``quantile_z`` [d, q] (optional)
    then map each feature through its monotone piecewise-linear knots (see
    ``agpt.learning.stability.apply_quantiles``). ``projection`` [p, d] (optional) maps the
    standardised vector to the mixtures' p dimensions, u = projection @ z. A file with a
    quantile table or a projection is format version 3."""
    w, mu, pc = gmm_full_parameters(stable_gmm)
    p = mu.shape[1]
    d = p
    version = BASE_FORMAT_VERSION
    new_tensors: dict[str, np.ndarray] = {}
    if projection is not None:
        proj = np.asarray(projection, dtype=np.float64)
        if proj.ndim != 2 or proj.shape[0] != p:
            raise ValueError(f"projection must have shape ({p}, d), got {proj.shape}")
        d = proj.shape[1]
        new_tensors["input.projection"] = proj
    knots = _checked_knots(quantile_x, quantile_z, d)
    if knots is not None:
        new_tensors["input.quantile_x"], new_tensors["input.quantile_z"] = knots
    if new_tensors:
        version = FORMAT_VERSION
    tensors: dict[str, np.ndarray] = {
        "stable.weights": w,
        "stable.means": mu,
        "stable.precisions_cholesky": pc,
        "input.mean": np.zeros(d) if mean is None else np.asarray(mean, dtype=np.float64),
        "input.scale": np.ones(d) if scale is None else np.asarray(scale, dtype=np.float64),
        **new_tensors,
    }
    if tensors["input.mean"].shape != (d,) or tensors["input.scale"].shape != (d,):
        raise ValueError(f"mean/scale must have shape ({d},)")
    if log1p_scale is not None:
        c = _checked_log1p_scale(log1p_scale, d)
        if c.any():
            tensors["input.log1p_scale"] = c
    mode = "density"
    if unstable_gmm is not None:
        uw, umu, upc = gmm_full_parameters(unstable_gmm)
        if umu.shape[1] != p:
            raise ValueError(f"unstable mixture has d={umu.shape[1]}, stable mixture d={p}")
        tensors.update(
            {"unstable.weights": uw, "unstable.means": umu, "unstable.precisions_cholesky": upc}
        )
        mode = "ratio"
    meta = _stability_metadata(
        d, features, threshold, mode, data_sha, metrics, placeholder, extra, version
    )
    if "input.quantile_x" in tensors:
        meta["agpt.normalisation"] = (
            "x <- quantile map (input.quantile_x -> input.quantile_z); "
            + (meta["agpt.normalisation"])
        )
    if "input.projection" in tensors:
        meta["agpt.normalisation"] += "; u = input.projection @ z"
    return write_model_file(path, tensors, meta)


def _stage_tensors(
    prefix: str,
    d: int,
    p: int,
    mean: Any,
    scale: Any,
    log1p_scale: Any,
    quantile_x: Any,
    quantile_z: Any,
    projection: Any,
) -> dict[str, np.ndarray]:
    """The checked input tensors of one stage (``{prefix}input.*``) for d features onto the
    mixtures' p dimensions."""
    out: dict[str, np.ndarray] = {}
    if projection is not None:
        proj = np.asarray(projection, dtype=np.float64)
        if proj.shape != (p, d):
            raise ValueError(f"projection must have shape ({p}, {d}), got {proj.shape}")
        out[f"{prefix}input.projection"] = proj
    elif p != d:
        raise ValueError(f"no projection: the mixtures have d={p}, the stage {d} features")
    knots = _checked_knots(quantile_x, quantile_z, d)
    if knots is not None:
        out[f"{prefix}input.quantile_x"], out[f"{prefix}input.quantile_z"] = knots
    out[f"{prefix}input.mean"] = np.asarray(mean, dtype=np.float64)
    out[f"{prefix}input.scale"] = np.asarray(scale, dtype=np.float64)
    if out[f"{prefix}input.mean"].shape != (d,) or out[f"{prefix}input.scale"].shape != (d,):
        raise ValueError(f"mean/scale must have shape ({d},)")
    if log1p_scale is not None:
        c = _checked_log1p_scale(log1p_scale, d)
        if c.any():
            out[f"{prefix}input.log1p_scale"] = c
    return out


def export_stability_ensemble(
    stages: Sequence[Any],
    members: Sequence[tuple[int, Any, Any | None, float]],
    path: str | Path,
    *,
    bias: float,
    threshold: float,
    features: Sequence[str] | None = None,
    data_sha: str | None = None,
    metrics: Mapping[str, Any] | None = None,
    extra: Mapping[str, str] | None = None,
) -> Path:
    """Write a stability ensemble (format version 4): score = bias + sum_i w_i s_i(u_i), s_i the
    member's log p_stable (density) or log p_stable - log p_unstable (ratio) on the output u_i
    of its input stage. ``stages``: objects with log1p_scale, quantile_x, quantile_z, mean,
    scale, projection (:class:`agpt.learning.stability.InputStage`); ``members``: (stage index,
    stable mixture, unstable mixture or None, weight). Every member has the same mode."""
    if not stages or not members:
        raise ValueError("an ensemble needs at least one stage and one member")
    d = int(np.asarray(stages[0].mean).shape[0])
    tensors: dict[str, np.ndarray] = {}
    dims: list[int] = []
    for j, st in enumerate(stages):
        proj = st.projection
        p = d if proj is None else int(np.asarray(proj).shape[0])
        if int(np.asarray(st.mean).shape[0]) != d:
            raise ValueError(f"stage {j} has {np.asarray(st.mean).shape[0]} features, stage 0 {d}")
        tensors.update(
            _stage_tensors(
                f"stage{j}.",
                d,
                p,
                st.mean,
                st.scale,
                st.log1p_scale,
                st.quantile_x,
                st.quantile_z,
                proj,
            )
        )
        dims.append(p)
    modes = {unstable is not None for _, _, unstable, _ in members}
    if len(modes) != 1:
        raise ValueError("every member of an ensemble must have the same mode")
    mode = "ratio" if modes.pop() else "density"
    weights, stage_index = [], []
    for i, (j, stable, unstable, w) in enumerate(members):
        if not 0 <= j < len(stages):
            raise ValueError(f"member {i}: stage {j} out of range (0..{len(stages) - 1})")
        if not (np.isfinite(w) and w > 0):
            raise ValueError(f"member {i}: weight {w} must be positive and finite")
        for name, gmm in (("stable", stable), ("unstable", unstable)):
            if gmm is None:
                continue
            gw, gmu, gpc = gmm_full_parameters(gmm)
            if gmu.shape[1] != dims[j]:
                raise ValueError(
                    f"member {i}: {name} mixture has d={gmu.shape[1]}, stage {j} gives {dims[j]}"
                )
            tensors[f"member{i}.{name}.weights"] = gw
            tensors[f"member{i}.{name}.means"] = gmu
            tensors[f"member{i}.{name}.precisions_cholesky"] = gpc
        weights.append(float(w))
        stage_index.append(float(j))
    tensors["ensemble.weights"] = np.asarray(weights, dtype=np.float64)
    tensors["ensemble.stage"] = np.asarray(stage_index, dtype=np.float64)
    tensors["ensemble.bias"] = np.asarray([float(bias)], dtype=np.float64)
    meta = _stability_metadata(
        d, features, threshold, mode, data_sha, metrics, False, extra, ENSEMBLE_FORMAT_VERSION
    )
    meta["agpt.normalisation"] = (
        "per stage j: x <- log1p(max(x, 0) / stage{j}.input.log1p_scale) where > 0; x <- knot "
        "map (stage{j}.input.quantile_x -> quantile_z); z = (x - stage{j}.input.mean) / "
        "stage{j}.input.scale; u_j = stage{j}.input.projection @ z; score = ensemble.bias + "
        "sum_i ensemble.weights[i] * member{i}(u_{ensemble.stage[i]})"
    )
    return write_model_file(path, tensors, meta)


def save_estimator(
    est: Any,
    path: str | Path,
    *,
    features: list[str] | None = None,
    data_sha: str | None = None,
    metrics: dict[str, Any] | None = None,
) -> Path:
    """Write a fitted :class:`~agpt.learning.stability.StabilityEstimator` ``est``: the
    format-2/3 layout for one member of weight 1, the format-4 ensemble layout otherwise, with
    its threshold choice, settings and model selection in the metadata."""
    if not est.members_ or est.threshold_ is None:
        raise RuntimeError("StabilityEstimator is not fitted")
    choice = est.threshold_choice_
    extra = {}
    if choice is not None and choice.search_range is not None:
        extra["agpt.stability.paper_range"] = repr(list(choice.search_range))
        extra["agpt.stability.range_degenerate"] = "1" if choice.degenerate else "0"
    all_metrics: dict[str, Any] = {"validation_auc": est.validation_auc_}
    if est.settings_ is not None:
        extra["agpt.stability.settings"] = json.dumps(dataclasses.asdict(est.settings_))
    if est.selection_:
        sel = {k: v for k, v in est.selection_.items() if k != "tried"}
        all_metrics["selection"] = {**sel, "tried": len(est.selection_["tried"])}
    all_metrics.update(metrics or {})
    if est.is_ensemble:
        extra["agpt.stability.members"] = json.dumps(
            [dataclasses.asdict(m.settings) for m in est.members_]
        )
        return export_stability_ensemble(
            est.stages_,
            [(m.stage, m.stable, m.unstable, m.weight) for m in est.members_],
            path,
            bias=est.bias_,
            threshold=est.threshold_,
            features=features,
            data_sha=data_sha,
            metrics=all_metrics,
            extra=extra,
        )
    stage = est.stages_[0]
    return export_stability(
        est.stable_,
        path,
        threshold=est.threshold_,
        unstable_gmm=est.unstable_,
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

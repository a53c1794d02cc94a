"""Training: the three models from the datasets, exported to models/ with a training report
(the command ``agpt-train``: :mod:`agpt.cli.train`).

Features come from :mod:`agpt.features` (the definition the controller runs), computed per
episode from ``episodes/`` with the calibration the controller takes: the first
``calibration_ticks`` frames, pads unloaded. Splits are by object: ``--val-objects`` training
objects are held out of every fit (leave-objects-out figures); the shipped models are the ones
trained without them. ``--test-data`` (a dataset built on the 7 test objects) adds figures on
objects no model saw.
"""

from __future__ import annotations

import dataclasses
import time
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from agpt.layout import LAYOUT, Layout
from agpt.learning.fit import (
    AdaptTrainConfig,
    GraspTrainConfig,
    StabilityTrainConfig,
    fit_adaptation,
    fit_initial_grasp,
    fit_stability,
    random_forest_auc,
)
from agpt.learning.sets import (
    ADAPT_TARGETS,
    EpisodeFeatures,
    Sets,
    TrainingDataError,
    contact_rows,
    contact_tick,
    load_episode_features,
    load_sets,
)
from agpt.learning.train_report import write_report
from agpt.profiles import EG2_SIM

__all__ = [
    "ADAPT_TARGETS",
    "EpisodeFeatures",
    "Sets",
    "TrainConfig",
    "TrainingDataError",
    "choose_val_objects",
    "contact_rows",
    "contact_tick",
    "load_episode_features",
    "load_sets",
    "load_train_config",
    "train_all",
    "write_report",
]
OPENING_MM = EG2_SIM.mm_per_unit  # mm per opening unit (the simulated EG2's stroke)


@dataclass
class TrainConfig:
    grasp: GraspTrainConfig = field(default_factory=GraspTrainConfig)
    stability: StabilityTrainConfig = field(default_factory=StabilityTrainConfig)
    adaptation: AdaptTrainConfig = field(default_factory=AdaptTrainConfig)
    val_objects: int = 3  # training objects held out for the leave-objects-out figures
    calibration_ticks: int = 16
    seed: int = 0


# -- training ------------------------------------------------------------------------------------
def choose_val_objects(objects: Sequence[str], n: int, seed: int) -> list[str]:
    uniq = sorted(set(objects))
    if n >= len(uniq):
        raise TrainingDataError(
            f"cannot hold out {n} of {len(uniq)} training objects ({', '.join(uniq)})"
        )
    rng = np.random.default_rng(seed)
    return sorted(rng.choice(uniq, size=n, replace=False).tolist())


def _mae_by_object(err: np.ndarray, objs: np.ndarray) -> dict[str, float]:
    return {o: float(np.mean(np.abs(err[objs == o]))) for o in sorted(set(objs.tolist()))}


def _auc(y: np.ndarray, s: np.ndarray) -> float:
    from sklearn.metrics import roc_auc_score

    return float(roc_auc_score(y, s)) if len(np.unique(y)) == 2 else float("nan")


def train_all(
    cfg: TrainConfig,
    data_dir: Path,
    out_dir: Path,
    report_dir: Path,
    test_dir: Path | None = None,
) -> dict[str, Any]:
    """Train, evaluate and export the three models; write the report. Returns the report dict.

    Nothing is written to ``out_dir`` unless all three models trained (exports are atomic)."""
    import torch

    from agpt.learning.export import data_hash, export_adaptation, export_initial_grasp
    from agpt.learning.stability import StabilityEstimator

    # One thread: on a shared 2-core machine two intra-op threads thrash when a core is busy.
    torch.set_num_threads(1)
    t_all = time.perf_counter()
    sc = cfg.stability
    layout = Layout.of(LAYOUT.pad, skin_change=sc.skin_change)
    feats = load_episode_features(data_dir, cfg.calibration_ticks, layout)
    gc = cfg.grasp

    def sets_of(directory: Path, features: EpisodeFeatures) -> Sets:  # training and test alike
        return load_sets(
            directory,
            features,
            cfg.adaptation.window_steps,
            sc.negatives,
            sc.slip_mm_s,
            gc,
            adapt_target=cfg.adaptation.target,
        )

    sets = sets_of(data_dir, feats)
    val_objs = choose_val_objects(list(feats.objects.values()), cfg.val_objects, cfg.seed)
    report: dict[str, Any] = {
        "data": str(data_dir),
        "val_objects": val_objs,
        "train_objects": sorted(set(feats.objects.values()) - set(val_objs)),
        "config": dataclasses.asdict(cfg),
        "counts": {
            "initial_grasp": len(sets.grasp_y),
            "stability": len(sets.stab_y),
            "adaptation": len(sets.adapt_y),
        },
    }
    test = None
    if test_dir is not None:
        tf = load_episode_features(test_dir, cfg.calibration_ticks, layout)
        test = sets_of(test_dir, tf)
        report["test_objects"] = sorted(set(tf.objects.values()))

    # Initial grasp: validation = held-out objects (the groups given to the fit are episodes,
    # inside the training objects; the held-out objects never reach it).
    t0 = time.perf_counter()
    tr = ~np.isin(sets.grasp_obj, val_objs)
    grasp_cfg = dataclasses.replace(cfg.grasp, val_fraction=0.0)
    grasp, g_curves, _ = fit_initial_grasp(
        sets.grasp_x[tr], sets.grasp_y[tr], sets.grasp_ep[tr], grasp_cfg
    )
    with torch.no_grad():
        pred_val = grasp(torch.from_numpy(sets.grasp_x[~tr])).numpy()[:, 0]
    err = pred_val - sets.grasp_y[~tr]
    g_rep: dict[str, Any] = {
        "seconds": time.perf_counter() - t0,
        "loss_curve": g_curves.train_loss,
        "val_mae_opening": float(np.mean(np.abs(err))),
        "val_mae_by_object_mm": {
            k: v * OPENING_MM for k, v in _mae_by_object(err, sets.grasp_obj[~tr]).items()
        },
        "baseline_mean_mae_mm": float(
            np.mean(np.abs(sets.grasp_y[~tr] - sets.grasp_y[tr].mean())) * OPENING_MM
        ),
    }
    g_rep["val_mae_mm"] = g_rep["val_mae_opening"] * OPENING_MM  # opening units -> mm
    if test is not None:
        with torch.no_grad():
            pt = grasp(torch.from_numpy(test.grasp_x)).numpy()[:, 0]
        g_rep["test_mae_mm"] = float(np.mean(np.abs(pt - test.grasp_y)) * OPENING_MM)
        g_rep["test_mae_by_object_mm"] = {
            k: v * OPENING_MM for k, v in _mae_by_object(pt - test.grasp_y, test.grasp_obj).items()
        }
    report["initial_grasp"] = g_rep

    # Stability: both modes on the same split, the random-forest baseline beside them.
    t0 = time.perf_counter()
    tr = ~np.isin(sets.stab_obj, val_objs)
    xs_tr, ys_tr, xs_va, ys_va = (
        sets.stab_x[tr],
        sets.stab_y[tr],
        sets.stab_x[~tr],
        sets.stab_y[~tr],
    )
    s_rep: dict[str, Any] = {"modes": {}}
    for mode in ("density", "ratio"):
        est_m = fit_stability(
            xs_tr, ys_tr, sets.stab_obj[tr], dataclasses.replace(cfg.stability, mode=mode)
        )
        s_rep["modes"][mode] = {"val_auc": _auc(ys_va, est_m.score(xs_va))}
        if test is not None:
            s_rep["modes"][mode]["test_auc"] = _auc(test.stab_y, est_m.score(test.stab_x))
    rf_auc, _ = random_forest_auc(xs_tr, ys_tr, xs_va, ys_va, cfg.seed)
    s_rep["random_forest"] = {"val_auc": rf_auc}
    if test is not None:
        s_rep["random_forest"]["test_auc"] = random_forest_auc(
            xs_tr, ys_tr, test.stab_x, test.stab_y, cfg.seed
        )[0]
    est: StabilityEstimator = fit_stability(xs_tr, ys_tr, sets.stab_obj[tr], cfg.stability)
    choice = est.threshold_choice_
    va_scores = est.score(xs_va)
    s_rep.update(
        {
            "seconds": time.perf_counter() - t0,
            "mode": est.mode_,
            "auto_cv_auc": est.validation_auc_,
            "threshold": est.threshold,
            "val_auc": _auc(ys_va, va_scores),
            "val_accuracy": float(np.mean((va_scores > est.threshold) == (ys_va == 1))),
            "threshold_choice": dataclasses.asdict(choice) if choice else None,
            "balance": {
                "stable": int((sets.stab_y == 1).sum()),
                "unstable": int((sets.stab_y == 0).sum()),
            },
        }
    )
    report["stability"] = s_rep
    report["_roc"] = (ys_va, va_scores, est.threshold)

    # Adaptation policy.
    t0 = time.perf_counter()
    tr = ~np.isin(sets.adapt_obj, val_objs)
    a_cfg = dataclasses.replace(cfg.adaptation, val_fraction=0.0)
    policy, a_curves, _ = fit_adaptation(
        sets.adapt_w[tr], sets.adapt_y[tr], sets.adapt_ep[tr], a_cfg
    )
    with torch.no_grad():
        pa_ = policy.forward_last(torch.from_numpy(sets.adapt_w[~tr])).numpy()
    aerr = pa_ - sets.adapt_y[~tr]
    a_rep: dict[str, Any] = {
        "seconds": time.perf_counter() - t0,
        "loss_curve": a_curves.train_loss,
        "val_mae_opening": float(np.mean(np.abs(aerr))),
        "val_mae_by_object": _mae_by_object(aerr, sets.adapt_obj[~tr]),
        "baseline_zero_mae_opening": float(np.mean(np.abs(sets.adapt_y[~tr]))),
        "baseline_mean_mae_opening": float(
            np.mean(np.abs(sets.adapt_y[~tr] - sets.adapt_y[tr].mean()))
        ),
    }
    if test is not None:
        with torch.no_grad():
            pt = policy.forward_last(torch.from_numpy(test.adapt_w)).numpy()
        a_rep["test_mae_opening"] = float(np.mean(np.abs(pt - test.adapt_y)))
        a_rep["test_baseline_zero_mae_opening"] = float(np.mean(np.abs(test.adapt_y)))
    report["adaptation"] = a_rep
    report["train_seconds_total"] = time.perf_counter() - t_all

    # Export (atomic per file; only after all three trained).
    metrics_g = {k: v for k, v in g_rep.items() if k != "loss_curve"}
    # Which state the generator was trained to be asked in (the controller's contact guard).
    metrics_g["trained_at"] = {
        "inputs": gc.inputs,
        "contact_counts": gc.contact_counts,
        "contact_ticks": gc.contact_ticks,
        "contact_window": gc.contact_window,
    }
    metrics_a = {k: v for k, v in a_rep.items() if k != "loss_curve"}
    paths = [
        export_initial_grasp(
            grasp,
            out_dir / "initial_grasp.safetensors",
            data_sha=data_hash(sets.grasp_x, sets.grasp_y),
            metrics=metrics_g,
        ),
        est.save(
            out_dir / "stability.safetensors",
            features=list(layout.stability_features),
            data_sha=data_hash(xs_tr, ys_tr),
            metrics={k: v for k, v in s_rep.items() if k != "threshold_choice"},
        ),
        export_adaptation(
            policy,
            out_dir / "adaptation.safetensors",
            outputs=(cfg.adaptation.target,),
            data_sha=data_hash(sets.adapt_w, sets.adapt_y),
            metrics=metrics_a,
        ),
    ]
    report["exported"] = [str(p) for p in paths]
    write_report(report, g_curves, a_curves, report_dir)
    return report


# -- command line --------------------------------------------------------------------------------
def _apply_overrides(cfg: TrainConfig, items: Sequence[str], source: str) -> TrainConfig:
    for item in items:
        if "=" not in item:
            raise ValueError(f"{source}: expected section.field=value, got {item!r}")
        key, raw = item.split("=", 1)
        parts = key.split(".")
        target: Any = cfg
        for p in parts[:-1]:
            if not hasattr(target, p):
                raise ValueError(f"{source}: unknown section {p!r} in {key!r}")
            target = getattr(target, p)
        name = parts[-1]
        fields = {f.name: f for f in dataclasses.fields(target)}
        if name not in fields:
            raise ValueError(f"{source}: unknown field {key!r} (known: {', '.join(fields)})")
        current = getattr(target, name)
        try:
            value: Any
            if isinstance(current, bool):
                value = raw.lower() in ("1", "true", "yes")
            elif isinstance(current, int):
                value = int(raw)
            elif isinstance(current, float):
                value = float(raw)
            elif isinstance(current, tuple):
                value = tuple(int(v) for v in raw.split(",") if v)
            else:
                value = raw
        except ValueError as exc:
            raise ValueError(f"{source}: {key}={raw!r}: {exc}") from exc
        setattr(target, name, value)
    return cfg


def load_train_config(path: Path | None, overrides: Sequence[str]) -> TrainConfig:
    cfg = TrainConfig()
    if path is not None:
        try:
            data = tomllib.loads(path.read_text())
        except (OSError, tomllib.TOMLDecodeError) as exc:
            raise ValueError(f"{path}: {exc}") from exc
        items = []
        for section, table in data.items():
            if isinstance(table, dict):
                items += [
                    f"{section}.{k}={','.join(map(str, v)) if isinstance(v, list) else v}"
                    for k, v in table.items()
                ]
            else:
                items.append(f"{section}={table}")
        cfg = _apply_overrides(cfg, items, str(path))
    return _apply_overrides(cfg, overrides, "--set")

"""agpt-train: the three models from the datasets, exported to models/ with a training report.

    agpt-train --data data/ --test-data data_test/ --out models/ --report docs/training/
    agpt-train --data data/ --set adaptation.epochs=20 --set grasp.lr=0.01
    agpt-train --data data/ --config train.toml     # [grasp] / [stability] / [adaptation] tables

Features come from :mod:`agpt.features` (the definition the controller runs), computed per
episode from ``episodes/`` with the calibration the controller takes: the first
``calibration_ticks`` frames, pads unloaded. Splits are by object: ``--val-objects`` training
objects are held out of every fit (leave-objects-out figures); the shipped models are the ones
trained without them. ``--test-data`` (a dataset built on the 7 test objects) adds figures on
objects no model saw.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from agpt.layout import INITIAL_GRASP_FEATURES, N_TAXELS
from agpt.learning.fit import (
    AdaptTrainConfig,
    GraspTrainConfig,
    StabilityTrainConfig,
    fit_adaptation,
    fit_initial_grasp,
    fit_stability,
    random_forest_auc,
)

F64 = npt.NDArray[np.float64]
F32 = npt.NDArray[np.float32]
OPENING_MM = 70.0 / 1000.0  # mm per opening unit (the EG2 stroke)


class TrainingDataError(ValueError):
    """The dataset cannot be trained on; the message names the file, set or column."""


#: Adaptation labels the policy can learn (``adaptation.target``; docs/data.md).
ADAPT_TARGETS = ("dforce_n", "dtheta")


@dataclass
class TrainConfig:
    grasp: GraspTrainConfig = field(default_factory=GraspTrainConfig)
    stability: StabilityTrainConfig = field(default_factory=StabilityTrainConfig)
    adaptation: AdaptTrainConfig = field(default_factory=AdaptTrainConfig)
    val_objects: int = 3  # training objects held out for the leave-objects-out figures
    calibration_ticks: int = 16
    seed: int = 0


# -- data ----------------------------------------------------------------------------------------
@dataclass
class EpisodeFeatures:
    stability: dict[int, F64]
    policy: dict[int, F32]
    grasp: dict[int, F32]
    objects: dict[int, str]


def _fixed_list(table: Any, name: str, width: int) -> np.ndarray:
    col = table.column(name).combine_chunks()
    return np.asarray(col.flatten().to_numpy(zero_copy_only=False)).reshape(-1, width)


def load_episode_features(data_dir: Path, calibration_ticks: int = 16) -> EpisodeFeatures:
    from agpt.data.reader import LogSchemaError, read_log
    from agpt.features import features_from_log
    from agpt.hardware.tactile import Calibration

    path = data_dir / "episodes"
    try:
        log = read_log(path)
    except (LogSchemaError, OSError, FileNotFoundError) as exc:
        raise TrainingDataError(f"{path}: cannot read the episodes ({exc})") from exc
    t = log.table
    for col in (
        "episode_index",
        "frame_index",
        "observation.tactile",
        "observation.opening",
        "observation.pose",
    ):
        if col not in t.column_names:
            raise TrainingDataError(f"{path}: column {col!r} missing")
    ep = t.column("episode_index").to_numpy()
    frame = t.column("frame_index").to_numpy()
    counts = _fixed_list(t, "observation.tactile", 32)
    opening = t.column("observation.opening").to_numpy().astype(np.float64)
    pose = _fixed_list(t, "observation.pose", 7).astype(np.float64)
    objects = {
        int(e["episode_index"]): str(e.get("object", "?")) for e in log.meta.get("episodes", [])
    }
    out = EpisodeFeatures({}, {}, {}, objects)
    order = np.lexsort((frame, ep))
    ep, frame = ep[order], frame[order]
    counts, opening, pose = counts[order], opening[order], pose[order]
    bounds = np.flatnonzero(np.diff(ep)) + 1
    for rows in np.split(np.arange(len(ep)), bounds):
        if not len(rows):
            continue
        e = int(ep[rows[0]])
        if not np.array_equal(frame[rows], np.arange(len(rows))):
            raise TrainingDataError(f"{path}: episode {e} has missing or repeated frames")
        try:
            cal = Calibration.fit(counts[rows[:calibration_ticks]], min_frames=calibration_ticks)
        except ValueError as exc:
            raise TrainingDataError(
                f"{path}: episode {e}: tactile calibration failed: {exc}"
            ) from exc
        s, p, g = features_from_log(counts[rows], opening[rows], pose[rows], cal)
        out.stability[e], out.policy[e], out.grasp[e] = s, p, g
    if not out.stability:
        raise TrainingDataError(f"{path}: no episodes")
    return out


@dataclass
class Sets:
    grasp_x: F32
    grasp_y: F64
    grasp_obj: np.ndarray
    grasp_ep: np.ndarray
    stab_x: F64
    stab_y: np.ndarray
    stab_obj: np.ndarray
    adapt_w: F32
    adapt_y: F64
    adapt_obj: np.ndarray
    adapt_ep: np.ndarray


def load_sets(
    data_dir: Path,
    feats: EpisodeFeatures,
    window_steps: int,
    negatives: str = "paper",
    slip_mm_s: float = 1.0,
    grasp: GraspTrainConfig | None = None,
    adapt_target: str = "dforce_n",
) -> Sets:
    from agpt.data.dataset import DatasetError, load_set

    def rows(name: str) -> tuple[Any, np.ndarray, np.ndarray]:
        try:
            log = load_set(data_dir, name)
        except DatasetError as exc:
            raise TrainingDataError(str(exc)) from exc
        t = log.table
        if t.num_rows == 0:
            raise TrainingDataError(f"{data_dir / name}: the set is empty")
        return t, t.column("episode_index").to_numpy(), t.column("frame_index").to_numpy()

    def obj(eps: np.ndarray) -> np.ndarray:
        return np.array([feats.objects.get(int(e), "?") for e in eps])

    def pick(
        table: dict[int, np.ndarray], eps: np.ndarray, frames: np.ndarray, where: str
    ) -> np.ndarray:
        try:
            return np.stack([table[int(e)][int(f)] for e, f in zip(eps, frames, strict=True)])
        except (KeyError, IndexError) as exc:
            raise TrainingDataError(
                f"{where}: a row points at a tick not in episodes/ ({exc})"
            ) from exc

    t, e, f = rows("initial_grasp")
    gy = t.column("label.target_opening").to_numpy().astype(np.float64)
    keep = gy >= 0
    gc = grasp or GraspTrainConfig()
    if gc.contact_window < 0 or gc.contact_ticks < 1:
        raise TrainingDataError(
            f"grasp.contact_window={gc.contact_window}, grasp.contact_ticks={gc.contact_ticks}: "
            "expected contact_window >= 0 and contact_ticks >= 1"
        )
    if gc.inputs == "contact":
        g_rows = contact_rows(
            feats,
            e[keep],
            f[keep],
            gy[keep],
            gc.contact_window,
            gc.contact_counts,
            gc.contact_ticks,
        )
        if not len(g_rows[1]):
            raise TrainingDataError(
                f"{data_dir / 'initial_grasp'}: no episode reaches the controller's contact "
                "condition (both pads above contact_counts): check the tactile calibration"
            )
    elif gc.inputs == "segment":
        gx = pick(feats.grasp, e[keep], f[keep], "initial_grasp")
        g_rows = (gx, gy[keep], obj(e[keep]), e[keep])
    else:
        raise TrainingDataError(f"grasp.inputs={gc.inputs!r}: expected contact or segment")

    t, e, f = rows("stability")
    sy = t.column("label.stable").to_numpy().astype(np.int64)
    keep = sy >= 0
    if negatives == "slipping":
        if "sim.slip_velocity_mm_s" not in t.column_names:
            raise TrainingDataError(
                f"{data_dir / 'stability'}: stability.negatives=slipping needs the sim.* truth "
                "columns (simulated data)"
            )
        slip = t.column("sim.slip_velocity_mm_s").to_numpy(zero_copy_only=False)
        keep &= (sy == 1) | (np.nan_to_num(slip) > slip_mm_s)
    elif negatives != "paper":
        raise TrainingDataError(f"stability.negatives={negatives!r}: expected paper or slipping")
    sx = pick(feats.stability, e[keep], f[keep], "stability")
    stab = (sx, sy[keep], obj(e[keep]))
    if len(np.unique(stab[1])) < 2:
        raise TrainingDataError(f"{data_dir / 'stability'}: needs both stable and unstable rows")

    t, e, f = rows("adaptation")
    label = f"label.{adapt_target}"
    if adapt_target not in ADAPT_TARGETS or label not in t.column_names:
        raise TrainingDataError(
            f"{data_dir / 'adaptation'}: adaptation.target={adapt_target!r} needs the column "
            f"{label!r} (targets: {', '.join(ADAPT_TARGETS)}; rebuild the set if it is missing)"
        )
    ay = t.column(label).to_numpy().astype(np.float64)
    keep = np.isfinite(ay) & (f >= window_steps - 1)
    if not keep.any():
        raise TrainingDataError(
            f"{data_dir / 'adaptation'}: no row with a full {window_steps}-tick history"
        )
    windows = np.stack(
        [
            feats.policy[int(ep_)][int(fr) - window_steps + 1 : int(fr) + 1]
            for ep_, fr in zip(e[keep], f[keep], strict=True)
        ]
    )
    return Sets(*g_rows, *stab, windows, ay[keep], obj(e[keep]), e[keep])


def contact_tick(grasp_x: np.ndarray, start: int, counts: float, ticks: int) -> int | None:
    """The tick at which the controller's contact guard fires in an episode (``None``: never).

    The same rule as the controller (agpt.control.guards.contact on the loop's contact run):
    both pads' summed calibrated counts above ``counts`` for ``ticks`` consecutive ticks, here
    searched from ``start`` (the demonstration's first touch) on. ``grasp_x`` [n, 33] holds the
    initial grasp inputs (S, theta) per tick."""
    pads = grasp_x[:, :N_TAXELS].reshape(len(grasp_x), 2, -1).sum(axis=2)
    run = 0
    for k in range(max(0, start), len(grasp_x)):
        run = run + 1 if pads[k].min() > counts else 0
        if run >= ticks:
            return k
    return None


def contact_rows(
    feats: EpisodeFeatures,
    eps: np.ndarray,
    frames: np.ndarray,
    target: np.ndarray,
    window: int,
    contact_counts: float,
    contact_ticks: int,
) -> tuple[F32, F64, np.ndarray, np.ndarray]:
    """Initial grasp rows at the state the controller shows the generator: per episode, the
    ticks within ``window`` of where its contact guard fires, labelled with that episode's
    stable opening. (The dataset's points spread over the whole squeeze, states the controller
    never asks about; trained on them the generator missed stiff objects by a few units.)"""
    first: dict[int, tuple[int, float]] = {}
    for e_, f_, y_ in zip(eps.tolist(), frames.tolist(), target.tolist(), strict=True):
        if e_ not in first or f_ < first[e_][0]:
            first[e_] = (f_, y_)
    xs, ys, objs, groups = [], [], [], []
    for e_, (f0, y_) in sorted(first.items()):
        g = feats.grasp[e_]
        k = contact_tick(g, f0, contact_counts, contact_ticks)
        if k is None:
            continue
        lo, hi = max(f0, k - window), min(len(g) - 1, k + window)
        xs.append(g[lo : hi + 1])
        n = hi - lo + 1
        ys.append(np.full(n, y_))
        objs.append(np.full(n, feats.objects.get(e_, "?"), dtype=object))
        groups.append(np.full(n, e_))
    if not xs:
        d = len(INITIAL_GRASP_FEATURES)
        return (np.zeros((0, d), np.float32), np.zeros(0), np.zeros(0, object), np.zeros(0, int))
    return (
        np.concatenate(xs).astype(np.float32),
        np.concatenate(ys).astype(np.float64),
        np.concatenate(objs).astype(str),
        np.concatenate(groups),
    )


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
    feats = load_episode_features(data_dir, cfg.calibration_ticks)
    sc = cfg.stability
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
        tf = load_episode_features(test_dir, cfg.calibration_ticks)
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


def _target_words(report: dict[str, Any]) -> str:
    """How the report names the policy's target and its unit."""
    target = report.get("config", {}).get("adaptation", {}).get("target", "dtheta")
    if target == "dforce_n":
        return "the grip decision dforce_n (N)"
    return "Δθ (opening units)"


# -- report --------------------------------------------------------------------------------------
def write_report(report: dict[str, Any], g_curves: Any, a_curves: Any, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from sklearn.metrics import roc_curve

    out.mkdir(parents=True, exist_ok=True)
    ys, scores, thr = report.pop("_roc")
    fig, axes = plt.subplots(1, 3, figsize=(15, 4), layout="constrained")
    axes[0].plot(g_curves.train_loss)
    axes[0].set(
        title="initial grasp: training loss (MSE, standardised)", xlabel="epoch", yscale="log"
    )
    axes[1].plot(a_curves.train_loss)
    axes[1].set(title="adaptation: training loss (MSE, standardised)", xlabel="epoch", yscale="log")
    fpr, tpr, t = roc_curve(ys, scores)
    axes[2].plot(
        fpr, tpr, label=f"{report['stability']['mode']} (AUC {report['stability']['val_auc']:.3f})"
    )
    k = int(np.argmin(np.abs(t - thr)))
    axes[2].plot(fpr[k], tpr[k], "ro", label=f"threshold {thr:.3g}")
    axes[2].plot([0, 1], [0, 1], "k:", lw=0.8)
    axes[2].set(
        title="stability ROC, held-out objects",
        xlabel="false positive rate",
        ylabel="true positive rate",
    )
    axes[2].legend()
    fig.savefig(out / "training.png", dpi=100)
    plt.close(fig)

    g, s, a = report["initial_grasp"], report["stability"], report["adaptation"]
    fig, axes = plt.subplots(1, 2, figsize=(12, 3.5), layout="constrained")
    objs = list(g["val_mae_by_object_mm"]) + list(g.get("test_mae_by_object_mm", {}))
    vals = list(g["val_mae_by_object_mm"].values()) + list(
        g.get("test_mae_by_object_mm", {}).values()
    )
    colours = ["tab:blue"] * len(g["val_mae_by_object_mm"]) + ["tab:orange"] * len(
        g.get("test_mae_by_object_mm", {})
    )
    axes[0].bar(objs, vals, color=colours)
    axes[0].set(
        title="initial grasp MAE per object (mm): blue held-out train, orange test", ylabel="mm"
    )
    axes[0].tick_params(axis="x", rotation=45)
    aobj = list(a["val_mae_by_object"])
    axes[1].bar(aobj, [a["val_mae_by_object"][o] for o in aobj])
    axes[1].set(title="adaptation MAE per held-out object (opening units)")
    axes[1].tick_params(axis="x", rotation=45)
    fig.savefig(out / "per_object.png", dpi=100)
    plt.close(fig)

    (out / "report.json").write_text(json.dumps(report, indent=2, default=float))
    modes = s["modes"]

    def fmt(x: Any) -> str:
        return "–" if x is None or (isinstance(x, float) and not np.isfinite(x)) else f"{x:.3f}"

    md = [
        "# Training report",
        "",
        f"Generated by `agpt-train` from `{report['data']}`; held-out training objects "
        f"(leave-objects-out): {', '.join(report['val_objects'])}."
        + (
            f" Test objects: {', '.join(report['test_objects'])}."
            if "test_objects" in report
            else ""
        ),
        "",
        f"Points: initial grasp {report['counts']['initial_grasp']}, stability "
        f"{report['counts']['stability']} ({s['balance']['stable']} stable / "
        f"{s['balance']['unstable']} unstable), adaptation {report['counts']['adaptation']}. "
        f"Training time, all three models: **{report['train_seconds_total']:.0f} s**. "
        f"Stability negatives: `{report['config']['stability']['negatives']}`.",
        "",
        "## Initial grasp generator",
        "",
        f"Held-out objects: MAE {g['val_mae_opening']:.1f} opening units = "
        f"**{g['val_mae_mm']:.2f} mm** "
        f"(predicting the training mean: {g['baseline_mean_mae_mm']:.2f} mm)"
        + (f"; test objects: **{g['test_mae_mm']:.2f} mm**." if "test_mae_mm" in g else "."),
        "",
        "## Stability estimator (ROC AUC)",
        "",
        "| model | held-out objects | test objects |",
        "|---|---|---|",
        *(
            f"| {label} | {fmt(m['val_auc'])} | {fmt(m.get('test_auc'))} |"
            for label, m in (
                ("GMM density (paper's one-class)", modes["density"]),
                ("GMM ratio (stable vs unstable)", modes["ratio"]),
                ("random forest (baseline)", s["random_forest"]),
            )
        ),
        "",
        f"Shipped: mode **{s['mode']}** (auto, grouped CV AUC "
        f"{json.dumps({k: round(v, 3) for k, v in s['auto_cv_auc'].items()})}), "
        f"threshold {s['threshold']:.4g}, held-out accuracy {s['val_accuracy']:.3f}.",
    ]
    tc = s.get("threshold_choice") or {}
    if tc.get("note"):
        md += ["", f"Threshold note: {tc['note']}"]
    md += [
        "",
        "## Adaptation policy",
        "",
        f"Held-out objects: MAE of {_target_words(report)} {a['val_mae_opening']:.2f} "
        f"(predicting 0: "
        f"{a['baseline_zero_mae_opening']:.2f}; "
        f"predicting the mean: {a['baseline_mean_mae_opening']:.2f})"
        + (
            f"; test objects: {a['test_mae_opening']:.2f} "
            f"(predicting 0: {a['test_baseline_zero_mae_opening']:.2f})."
            if "test_mae_opening" in a
            else "."
        ),
        "",
        "![curves and ROC](training.png)",
        "",
        "![per object](per_object.png)",
        "",
    ]
    (out / "report.md").write_text("\n".join(md))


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


def main(argv: Sequence[str] | None = None) -> int:
    args_in = list(sys.argv[1:] if argv is None else argv)
    if args_in[:1] == ["stability"]:  # a stability estimator from a table (agpt.learning.table)
        from agpt.learning.table import main as table_main

        return table_main(args_in[1:])
    p = argparse.ArgumentParser(
        prog="agpt-train",
        description="Train, evaluate and export the three models "
        "(agpt-train stability --help: a stability estimator from a CSV table)",
    )
    p.add_argument(
        "--data", type=Path, required=True, help="dataset directory (tools/make_datasets.py)"
    )
    p.add_argument("--test-data", type=Path, help="a dataset on the test objects, for figures only")
    p.add_argument("--out", type=Path, default=Path("models"), help="where the model files go")
    p.add_argument("--report", type=Path, default=Path("report/training"), help="report directory")
    p.add_argument("--config", type=Path, help="TOML with [grasp] [stability] [adaptation] tables")
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="SECTION.FIELD=VALUE",
        help="override a hyper-parameter, e.g. --set adaptation.epochs=20",
    )
    args = p.parse_args(argv)
    try:
        cfg = load_train_config(args.config, args.set)
        report = train_all(cfg, args.data, args.out, args.report, args.test_data)
    except (TrainingDataError, ValueError) as exc:
        print(f"agpt-train: error: {exc}", file=sys.stderr)
        return 2
    print((args.report / "report.md").read_text())
    print(
        f"trained in {report['train_seconds_total']:.0f} s; wrote {', '.join(report['exported'])}"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

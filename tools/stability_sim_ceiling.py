#!/usr/bin/env python3
"""What the stability vector X = (S, theta, P) carries about slip on the simulated sets.

The same rows and split as ``tools/stability_sim_check.py`` (``agpt-train --set
stability.negatives=slipping``: unstable = the object slipping in the grasp by simulator truth).
Each row of the table is a classifier fitted on the training objects and scored on the held-out
training objects and on the test objects (ROC AUC):

* a random forest and gradient-boosted trees on X, the estimator's input (DESIGN: d = 40);
* gradient-boosted trees on X plus the skin's frame-to-frame change (``agpt.layout.SKIN_CHANGE``,
  what ``stability.skin_change`` adds: the controller has it every tick, X does not);
* the physical margin alone, simulator truth no controller has: the pads' normal force over
  the Coulomb minimum |load| / (2 mu), and gradient-boosted trees on X plus it.

::

    python tools/stability_sim_ceiling.py --data data --test-data data_test

writes docs/training/sim_ceiling.{md,json}. The datasets come from tools/make_datasets.py
(README, "Reproducing the shipped models").
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from agpt.data.dataset import load_set
from agpt.layout import LAYOUT, LAYOUT_SKIN
from agpt.learning.fit import random_forest_auc
from agpt.learning.sets import stability_rows_kept
from agpt.learning.train import (
    TrainConfig,
    _auc,
    choose_val_objects,
    load_episode_features,
    load_sets,
)
from agpt.sim.catalog import load_builtin_objects


def _rows(data: Path, cfg: TrainConfig, negatives: str, slip_mm_s: float) -> dict[str, Any]:
    """The stability rows of ``data`` as load_sets keeps them: X, the skin's change at the same
    ticks (agpt.layout.SKIN_CHANGE), and the physical margin from the simulator's truth."""
    feats = load_episode_features(data, cfg.calibration_ticks, LAYOUT_SKIN)
    sets = load_sets(data, feats, cfg.adaptation.window_steps, negatives, slip_mm_s, cfg.grasp)
    t = load_set(data, "stability").table
    need = ("sim.normal_force_n.0", "sim.normal_force_n.1", "sim.load_force_n")
    missing = [c for c in need if c not in t.column_names]
    if missing:
        raise SystemExit(f"{data / 'stability'}: no column {', '.join(missing)} (simulated sets)")
    keep = stability_rows_kept(t, negatives, slip_mm_s, data / "stability")  # load_sets' rows
    objects = load_builtin_objects("train") | load_builtin_objects("test")
    mu = np.array([objects[str(o)].friction for o in sets.stab_obj])
    normal = sum(t.column(c).to_numpy(zero_copy_only=False)[keep] for c in need[:2])
    load = t.column("sim.load_force_n").to_numpy(zero_copy_only=False)[keep]
    margin = np.log(np.maximum(normal, 1e-6) / np.maximum(load / (2.0 * mu), 1e-6))
    if len(margin) != len(sets.stab_y):
        raise SystemExit(f"{data}: {len(margin)} rows here against load_sets' {len(sets.stab_y)}")
    d = len(LAYOUT.stability_features)
    return {
        "x": sets.stab_x[:, :d],
        "y": sets.stab_y,
        "obj": sets.stab_obj,
        "skin": sets.stab_x[:, d:],
        "m": margin,
    }


def _boosted_auc(x_tr: np.ndarray, y_tr: np.ndarray, x_te: np.ndarray, y_te: np.ndarray) -> float:
    from sklearn.ensemble import HistGradientBoostingClassifier

    gb = HistGradientBoostingClassifier(max_iter=300, learning_rate=0.05, random_state=0)
    gb.fit(x_tr, y_tr)
    return _auc(y_te, gb.predict_proba(x_te)[:, 1])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=Path("data"))
    ap.add_argument("--test-data", type=Path, default=Path("data_test"))
    ap.add_argument("--negatives", default="slipping")
    ap.add_argument("--report", type=Path, default=Path("docs/training"))
    args = ap.parse_args()

    t0 = time.perf_counter()
    cfg = TrainConfig()
    sc = dataclasses.replace(cfg.stability, negatives=args.negatives)
    a = _rows(args.data, cfg, sc.negatives, sc.slip_mm_s)
    te = _rows(args.test_data, cfg, sc.negatives, sc.slip_mm_s)
    val = choose_val_objects(sorted({str(o) for o in a["obj"]}), cfg.val_objects, cfg.seed)
    tr = ~np.isin(a["obj"], val)
    va = ~tr

    def split(key: str | None, extra: str | None = None) -> tuple[np.ndarray, ...]:
        def cols(d: dict[str, Any], m: np.ndarray) -> np.ndarray:
            parts = [d["x"][m]] if key == "x" else []
            if extra is not None:
                parts.append(np.asarray(d[extra])[m].reshape(int(m.sum()), -1))
            return np.column_stack(parts)

        every = np.ones(len(te["y"]), dtype=bool)
        return cols(a, tr), a["y"][tr], cols(a, va), a["y"][va], cols(te, every), te["y"]

    out: dict[str, Any] = {
        "rows": {"train": int(tr.sum()), "held_out": int(va.sum()), "test": len(te["y"])},
        "held_out_objects": val,
    }
    xtr, ytr, xva, yva, xte, yte = split("x")
    out["random forest on X"] = {
        "held_out_auc": random_forest_auc(xtr, ytr, xva, yva, cfg.seed)[0],
        "test_auc": random_forest_auc(xtr, ytr, xte, yte, cfg.seed)[0],
    }
    rows = (
        ("boosted trees on X", "x", None),
        ("boosted trees on X + the skin's change", "x", "skin"),
        ("boosted trees on X + the physical margin (truth)", "x", "m"),
    )
    for name, key, extra in rows:
        xtr, ytr, xva, yva, xte, yte = split(key, extra)
        out[name] = {
            "held_out_auc": _boosted_auc(xtr, ytr, xva, yva),
            "test_auc": _boosted_auc(xtr, ytr, xte, yte),
        }
    out["the physical margin alone (truth)"] = {
        "held_out_auc": _auc(a["y"][va], a["m"][va]),
        "test_auc": _auc(te["y"], te["m"]),
    }
    out["wall_s"] = round(time.perf_counter() - t0, 1)
    print(json.dumps(out, indent=1))
    _write(args, out)
    return 0


def _write(args: argparse.Namespace, out: dict[str, Any]) -> None:
    args.report.mkdir(parents=True, exist_ok=True)
    (args.report / "sim_ceiling.json").write_text(json.dumps(out, indent=1) + "\n")
    methods = [k for k, v in out.items() if isinstance(v, dict) and "held_out_auc" in v]
    r = out["rows"]
    md = [
        "# What the stability vector carries about slip (simulated sets)",
        "",
        f"Generated by `python tools/stability_sim_ceiling.py --data {args.data} --test-data "
        f"{args.test_data}` ({out['wall_s']:.0f} s); method in its docstring. The rows and split "
        f"of docs/training/sim_selection.md: {r['train']} training rows, {r['held_out']} on the "
        f"held-out training objects ({', '.join(out['held_out_objects'])}), {r['test']} on the "
        "test objects; unstable = slipping by simulator truth. ROC AUC:",
        "",
        "| classifier | held-out objects | test objects |",
        "|---|---|---|",
        *(f"| {m} | {out[m]['held_out_auc']:.3f} | {out[m]['test_auc']:.3f} |" for m in methods),
        "",
    ]
    (args.report / "sim_ceiling.md").write_text("\n".join(md))


if __name__ == "__main__":
    sys.exit(main())

#!/usr/bin/env python3
"""The stability estimator's model selection on the simulated sets, against a random forest.

The same split and rows as ``agpt-train --set stability.negatives=slipping --set
stability.select=true`` (held-out training objects chosen by ``val_objects`` and ``seed``; test
objects from ``--test-data``), only the stability model: the selected estimator (written to
``--model``, never to models/), the estimator without selection in both modes, the random forest
of the training report, and the shipped model file scored on the same rows::

    python tools/stability_sim_check.py --data data --test-data data_test
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=Path("data"))
    ap.add_argument("--test-data", type=Path, default=Path("data_test"))
    ap.add_argument("--model", type=Path, default=Path("build/sim_check/stability.safetensors"))
    ap.add_argument("--shipped", type=Path, default=Path("models/stability.safetensors"))
    ap.add_argument("--negatives", default="slipping")
    args = ap.parse_args()

    from agpt.core import load_stability
    from agpt.learning.fit import fit_stability, random_forest_auc
    from agpt.learning.train import (
        TrainConfig,
        _auc,
        choose_val_objects,
        load_episode_features,
        load_sets,
    )

    cfg = TrainConfig()
    sc = dataclasses.replace(cfg.stability, negatives=args.negatives, select=True)

    def sets_of(d: Path):  # type: ignore[no-untyped-def]
        f = load_episode_features(d, cfg.calibration_ticks)
        # Only the stability rows are used here; the adaptation label does not matter.
        return f, load_sets(
            d, f, cfg.adaptation.window_steps, sc.negatives, sc.slip_mm_s, cfg.grasp, "dtheta"
        )

    feats, sets = sets_of(args.data)
    _, test = sets_of(args.test_data)
    val = choose_val_objects(list(feats.objects.values()), cfg.val_objects, cfg.seed)
    tr = ~np.isin(sets.stab_obj, val)
    xtr, ytr, xva, yva = sets.stab_x[tr], sets.stab_y[tr], sets.stab_x[~tr], sets.stab_y[~tr]
    xte, yte = test.stab_x, test.stab_y
    out: dict[str, object] = {
        "rows": {"train": len(ytr), "held_out": len(yva), "test": len(yte)},
        "unstable": {
            "train": int((ytr == 0).sum()),
            "held_out": int((yva == 0).sum()),
            "test": int((yte == 0).sum()),
        },
        "held_out_objects": val,
    }
    t0 = time.perf_counter()
    est = fit_stability(xtr, ytr, sets.stab_obj[tr], sc)
    out["selected"] = {
        "fit_seconds": time.perf_counter() - t0,
        "mode": est.mode_,
        "members": len(est.members_),
        "label": est.selection_["label"],
        "inner_cv_auc": est.selection_["cv_auc"],
        "held_out_auc": _auc(yva, est.score(xva)),
        "test_auc": _auc(yte, est.score(xte)),
    }
    est.save(args.model)
    for mode in ("density", "ratio"):
        e = fit_stability(
            xtr, ytr, sets.stab_obj[tr], dataclasses.replace(sc, mode=mode, select=False)
        )
        out[f"{mode}, no selection"] = {
            "held_out_auc": _auc(yva, e.score(xva)),
            "test_auc": _auc(yte, e.score(xte)),
        }
    out["random forest"] = {
        "held_out_auc": random_forest_auc(xtr, ytr, xva, yva, cfg.seed)[0],
        "test_auc": random_forest_auc(xtr, ytr, xte, yte, cfg.seed)[0],
    }
    if args.shipped.is_file():
        core = load_stability(args.shipped)
        out["shipped model file"] = {
            "held_out_auc": _auc(yva, core.score_batch(np.ascontiguousarray(xva))),
            "test_auc": _auc(yte, core.score_batch(np.ascontiguousarray(xte))),
        }
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())

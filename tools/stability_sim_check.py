#!/usr/bin/env python3
"""The stability estimator's model selection on the simulated sets, against a random forest.

The same split and rows as ``agpt-train --set stability.negatives=slipping --set
stability.select=true`` (held-out training objects chosen by ``val_objects`` and ``seed``; test
objects from ``--test-data``), only the stability model: the selected estimator (written to
``--model``, never to models/), the estimator without selection in both modes, the random forest
of the training report, and the shipped model file scored on the same rows::

    python tools/stability_sim_check.py --data data --test-data data_test

prints the figures as JSON and writes them to docs/training/sim_selection.{md,json}
(``--report DIR``). The datasets come from tools/make_datasets.py (README, "Reproducing the
shipped models").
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
    ap.add_argument("--report", type=Path, default=Path("docs/training"))
    args = ap.parse_args()

    from agpt.core import load_stability
    from agpt.layout import LAYOUT, LAYOUT_SKIN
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
        # Built once with the skin's change: the paper's X is its first columns.
        f = load_episode_features(d, cfg.calibration_ticks, LAYOUT_SKIN)
        # Only the stability rows are used here; the adaptation label does not matter.
        return f, load_sets(
            d, f, cfg.adaptation.window_steps, sc.negatives, sc.slip_mm_s, cfg.grasp, "dtheta"
        )

    d = len(LAYOUT.stability_features)
    feats, sets_s = sets_of(args.data)
    _, test_s = sets_of(args.test_data)
    val = choose_val_objects(list(feats.objects.values()), cfg.val_objects, cfg.seed)
    tr = ~np.isin(sets_s.stab_obj, val)
    x_all, ytr, yva = sets_s.stab_x[:, :d], sets_s.stab_y[tr], sets_s.stab_y[~tr]
    xtr, xva = x_all[tr], x_all[~tr]
    xte, yte = test_s.stab_x[:, :d], test_s.stab_y
    obj_tr = sets_s.stab_obj[tr]
    out: dict[str, object] = {
        "rows": {"train": len(ytr), "held_out": len(yva), "test": len(yte)},
        "unstable": {
            "train": int((ytr == 0).sum()),
            "held_out": int((yva == 0).sum()),
            "test": int((yte == 0).sum()),
        },
        "held_out_objects": val,
        "train_objects": sorted({str(o) for o in obj_tr}),
    }
    t0 = time.perf_counter()
    est = fit_stability(xtr, ytr, obj_tr, sc)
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
    from agpt.learning.stability import SelectGrid

    stack = dataclasses.replace(est, select_grid=SelectGrid(combine="stack"))
    stack.fit(xtr, ytr, groups=obj_tr)
    out["selected, always the stack"] = {
        "label": stack.selection_["label"],
        "mode": stack.mode_,
        "held_out_auc": _auc(yva, stack.score(xva)),
        "test_auc": _auc(yte, stack.score(xte)),
    }
    out["selected"]["combine"] = est.selection_["combine"]
    out["selected"]["folds"] = est.selection_["folds"]
    out["selected"]["combine_cv_auc"] = est.selection_["combine_cv_auc"]
    for mode in ("density", "ratio"):
        e = fit_stability(xtr, ytr, obj_tr, dataclasses.replace(sc, mode=mode, select=False))
        out[f"{mode}, no selection"] = {
            "held_out_auc": _auc(yva, e.score(xva)),
            "test_auc": _auc(yte, e.score(xte)),
        }
    out["random forest"] = {
        "held_out_auc": random_forest_auc(xtr, ytr, xva, yva, cfg.seed)[0],
        "test_auc": random_forest_auc(xtr, ytr, xte, yte, cfg.seed)[0],
    }
    # The same selection on X with the skin's change (stability.skin_change: 42 features).
    t0 = time.perf_counter()
    sk = fit_stability(sets_s.stab_x[tr], ytr, obj_tr, sc)
    out["selected, with the skin's change"] = {
        "fit_seconds": time.perf_counter() - t0,
        "label": sk.selection_["label"],
        "mode": sk.mode_,
        "combine": sk.selection_["combine"],
        "held_out_auc": _auc(yva, sk.score(sets_s.stab_x[~tr])),
        "test_auc": _auc(yte, sk.score(test_s.stab_x)),
    }
    sk.save(
        args.model.with_name("stability_skin.safetensors"),
        features=list(LAYOUT_SKIN.stability_features),
    )
    out["random forest, with the skin's change"] = {
        "held_out_auc": random_forest_auc(
            sets_s.stab_x[tr], ytr, sets_s.stab_x[~tr], yva, cfg.seed
        )[0],
        "test_auc": random_forest_auc(sets_s.stab_x[tr], ytr, test_s.stab_x, yte, cfg.seed)[0],
    }
    if args.shipped.is_file():
        core = load_stability(args.shipped)
        # The shipped file reads X, or X with the skin's change: score the rows it reads.
        sva, ste = (sets_s.stab_x[~tr], test_s.stab_x) if core.dim > xva.shape[1] else (xva, xte)
        out["shipped model file"] = {
            "held_out_auc": _auc(yva, core.score_batch(np.ascontiguousarray(sva))),
            "test_auc": _auc(yte, core.score_batch(np.ascontiguousarray(ste))),
        }
    print(json.dumps(out, indent=1))
    write_report(args, out)
    return 0


def write_report(args: argparse.Namespace, out: dict) -> None:  # type: ignore[type-arg]
    """docs/training/sim_selection.{md,json}: the table of held-out and test ROC AUC."""
    args.report.mkdir(parents=True, exist_ok=True)
    (args.report / "sim_selection.json").write_text(json.dumps(out, indent=1) + "\n")
    rows, unst = out["rows"], out["unstable"]
    sel = out["selected"]
    stk = out["selected, always the stack"]
    skn = out["selected, with the skin's change"]
    rfs = out["random forest, with the skin's change"]
    nosel = max(out[f"{m}, no selection"]["held_out_auc"] for m in ("density", "ratio"))
    n_obj, folds = len(out["train_objects"]), sel["folds"]
    methods = [k for k, v in out.items() if isinstance(v, dict) and "held_out_auc" in v]
    md = [
        "# The stability estimator's model selection on the simulated sets",
        "",
        f"Generated by `python tools/stability_sim_check.py --data {args.data} --test-data "
        f"{args.test_data}`. The split of `agpt-train --set stability.negatives="
        f"{args.negatives} --set stability.select=true`: {rows['train']} training rows "
        f"({unst['train']} unstable), {rows['held_out']} on the held-out training objects "
        f"({', '.join(out['held_out_objects'])}; {unst['held_out']} unstable), {rows['test']} "
        f"on the test objects ({unst['test']} unstable). Unstable = the object slipping in "
        "the grasp by simulator truth.",
        "",
        "| estimator | held-out objects | test objects |",
        "|---|---|---|",
        *(f"| {m} | {out[m]['held_out_auc']:.3f} | {out[m]['test_auc']:.3f} |" for m in methods),
        "",
        f"Selected (the default, combine auto): `{sel['label']}`, mode {sel['mode']}, "
        f"combine {sel['combine']}, fitted in {sel['fit_seconds']:.0f} s; the combining "
        "cross-validated over the inner folds: "
        + ", ".join(f"{k} {v:.3f}" for k, v in sel["combine_cv_auc"].items())
        + f". Always the stack: `{out['selected, always the stack']['label']}`.",
        "",
        f"Held-out objects: the selection (auto) {sel['held_out_auc']:.3f}, always the "
        f"stack {stk['held_out_auc']:.3f}, no selection {nosel:.3f} (the better mode). "
        f"The selection's {folds} inner folds split the {n_obj} training objects "
        f"({n_obj // folds} to {-(-n_obj // folds)} a fold). A stack fitted and judged on the "
        "same out-of-fold scores can fit those few objects' particulars; cross-validating the "
        "combining itself took "
        + {
            "best": "the single best candidate",
            "stack": "the stack",
            "average": "the equal-weight average",
        }[sel["combine"]]
        + " here. docs/training/real_data.md has the "
        "same choice on the real BioTac table.",
        "",
        "## With the skin's change",
        "",
        f"`--set stability.skin_change=true` (agpt.layout.SKIN_CHANGE): X = (S, theta, P) plus "
        "the skin's frame-to-frame change and its largest value over the last 4 ticks, 42 "
        "features. Unstable here means slipping, and a slipping object shakes the pad skin; "
        "one instant's (S, theta, P) barely shows that. The same selection on it: held-out "
        f"{skn['held_out_auc']:.3f}, test {skn['test_auc']:.3f} (X alone "
        f"{sel['held_out_auc']:.3f}, {sel['test_auc']:.3f}); the random forest "
        f"{rfs['held_out_auc']:.3f}, {rfs['test_auc']:.3f}. Selected: `{skn['label']}`, mode "
        f"{skn['mode']}, combine {skn['combine']}, fitted in {skn['fit_seconds']:.0f} s. "
        "docs/training/sim_ceiling.md has what other classifiers and the simulator's truth "
        "reach on the same rows.",
        "",
    ]
    (args.report / "sim_selection.md").write_text("\n".join(md))


if __name__ == "__main__":
    sys.exit(main())

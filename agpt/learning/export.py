"""Export trained models to the flat files the C++ core loads (safetensors + agpt metadata).

One file per model in ``models/``:

* ``initial_grasp.safetensors`` -- kind ``initial_grasp``:
  :class:`~agpt.learning.nets.InitialGraspMlp`
* ``stability.safetensors`` -- kind ``stability``: a scikit-learn ``GaussianMixture`` (density
  mode) or a stable/unstable pair (ratio mode), with input standardisation and the threshold
* ``adaptation.safetensors`` -- kind ``adaptation``: :class:`~agpt.learning.nets.AttentionPolicyNet`

Tensor names and metadata fields are listed in ``docs/model_files.md``. Files are written to a
temporary name and renamed, so a failed export never leaves a half-written model behind.

Command line (``tools/export_weights.py`` or ``agpt-export-weights``)::

    agpt-export-weights initial-grasp CKPT.pt --out models/initial_grasp.safetensors
    agpt-export-weights adaptation CKPT.pt --out models/adaptation.safetensors
    agpt-export-weights stability ESTIMATOR_OR_GMM.pkl [--unstable GMM.pkl --threshold T] --out ...
    agpt-export-weights placeholders --out-dir models
"""

from __future__ import annotations

import argparse
import pickle
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from agpt.layout import ADAPTATION_FEATURES, INITIAL_GRASP_FEATURES, N_TAXELS, STABILITY_FEATURES
from agpt.learning.model_file import (
    BASE_FORMAT_VERSION,
    ENSEMBLE_FORMAT_VERSION,
    FORMAT_VERSION,
    data_hash,
    write_model_file,
)
from agpt.learning.nets_file import export_adaptation, export_initial_grasp
from agpt.learning.stability_file import (
    export_stability,
    export_stability_ensemble,
    gmm_full_parameters,
)

__all__ = [
    "BASE_FORMAT_VERSION",
    "ENSEMBLE_FORMAT_VERSION",
    "FORMAT_VERSION",
    "data_hash",
    "export_adaptation",
    "export_initial_grasp",
    "export_stability",
    "export_stability_ensemble",
    "gmm_full_parameters",
    "main",
    "write_model_file",
    "write_placeholders",
]


def write_placeholders(out_dir: str | Path, seed: int = 0) -> list[Path]:
    """Small untrained models of the right shapes, marked ``agpt.placeholder = 1``, so that the
    controller and the benchmarks run before the training issue ships trained ones."""
    import torch
    from sklearn.mixture import GaussianMixture

    from agpt.learning.nets import AttentionPolicyNet, InitialGraspMlp

    out_dir = Path(out_dir)
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    n_tax = N_TAXELS
    n_grasp, n_policy = len(INITIAL_GRASP_FEATURES), len(ADAPTATION_FEATURES)
    grasp = InitialGraspMlp().eval()
    # Raw counts 0..4095 and openings 0..1000: scales that keep the untrained net tame.
    grasp.set_normalisation([0.0] * n_grasp, [1000.0] * n_grasp, [400.0], [50.0])
    policy = AttentionPolicyNet().eval()
    policy.set_normalisation([0.0] * n_policy, [1000.0] * n_policy, [0.0], [1.0])
    # Stability: mixtures fitted to synthetic "stable" and "unstable" clouds (not real data).
    d = len(STABILITY_FEATURES)
    base = rng.normal(size=(600, d))
    stable_x = base + np.r_[np.full(n_tax, 1.0), np.zeros(d - n_tax)]
    unstable_x = rng.normal(size=(600, d)) * 1.5
    g_s = GaussianMixture(2, covariance_type="full", random_state=seed).fit(stable_x)
    g_u = GaussianMixture(2, covariance_type="full", random_state=seed).fit(unstable_x)
    paths = [
        export_initial_grasp(grasp, out_dir / "initial_grasp.safetensors", placeholder=True),
        export_stability(
            g_s,
            out_dir / "stability.safetensors",
            threshold=0.0,
            unstable_gmm=g_u,
            placeholder=True,
        ),
        export_adaptation(policy, out_dir / "adaptation.safetensors", placeholder=True),
    ]
    return paths


def _load_pickle(path: Path) -> Any:
    try:
        with path.open("rb") as fh:
            return pickle.load(fh)  # trusted, locally produced files only
    except (OSError, pickle.UnpicklingError, EOFError, AttributeError, ImportError) as exc:
        raise ValueError(f"{path}: cannot unpickle ({exc})") from exc


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="agpt-export-weights", description="Export trained models to models/*.safetensors"
    )
    sub = parser.add_subparsers(dest="what", required=True)
    for name in ("initial-grasp", "adaptation"):
        p = sub.add_parser(
            name, help=f"a torch checkpoint (agpt.learning.nets.save_checkpoint) -> {name}"
        )
        p.add_argument("checkpoint", type=Path)
        p.add_argument("--out", type=Path, required=True)
    p = sub.add_parser(
        "stability", help="a pickled StabilityEstimator or GaussianMixture -> stability"
    )
    p.add_argument(
        "model", type=Path, help="pickled agpt StabilityEstimator or sklearn GaussianMixture"
    )
    p.add_argument(
        "--unstable", type=Path, help="pickled GaussianMixture of unstable grasps (ratio mode)"
    )
    p.add_argument(
        "--threshold", type=float, help="threshold (required for a bare GaussianMixture)"
    )
    p.add_argument("--out", type=Path, required=True)
    p = sub.add_parser("placeholders", help="untrained models of the right shapes")
    p.add_argument("--out-dir", type=Path, default=Path("models"))
    p.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)

    try:
        written: list[Path]
        if args.what == "placeholders":
            written = write_placeholders(args.out_dir, args.seed)
        elif args.what in ("initial-grasp", "adaptation"):
            from agpt.learning.nets import AttentionPolicyNet, InitialGraspMlp, load_checkpoint

            module = load_checkpoint(args.checkpoint)
            if args.what == "initial-grasp":
                if not isinstance(module, InitialGraspMlp):
                    raise ValueError(
                        f"{args.checkpoint}: holds an adaptation policy, not an initial grasp net"
                    )
                written = [export_initial_grasp(module, args.out)]
            else:
                if not isinstance(module, AttentionPolicyNet):
                    raise ValueError(
                        f"{args.checkpoint}: holds an initial grasp net, not an adaptation policy"
                    )
                written = [export_adaptation(module, args.out)]
        else:
            obj = _load_pickle(args.model)
            if hasattr(obj, "save") and hasattr(obj, "threshold_"):
                written = [obj.save(args.out)]
            else:
                if args.threshold is None:
                    raise ValueError(
                        "--threshold is required when exporting a bare GaussianMixture"
                    )
                unstable = _load_pickle(args.unstable) if args.unstable else None
                written = [
                    export_stability(obj, args.out, threshold=args.threshold, unstable_gmm=unstable)
                ]
    except ValueError as exc:
        print(f"agpt-export-weights: error: {exc}", file=sys.stderr)
        return 2
    for path in written:
        print(f"wrote {path} ({path.stat().st_size} bytes)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Export trained models to the flat files the C++ core loads (safetensors + agpt metadata).

One file per model in ``models/``:

* ``initial_grasp.safetensors`` -- kind ``initial_grasp``:
  :class:`~agpt.learning.nets.InitialGraspMlp`
* ``stability.safetensors`` -- kind ``stability``: a scikit-learn ``GaussianMixture`` (density
  mode) or a stable/unstable pair (ratio mode), with input standardisation and the threshold
* ``adaptation.safetensors`` -- kind ``adaptation``: :class:`~agpt.learning.nets.AttentionPolicyNet`

Tensor names and metadata fields are listed in ``docs/model_files.md``. Files are written to a
temporary name and renamed, so a failed export never leaves a half-written model behind.

The command line is ``agpt-export-weights`` (:mod:`agpt.cli.export`; or
``tools/export_weights.py``).
"""

from __future__ import annotations

from pathlib import Path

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

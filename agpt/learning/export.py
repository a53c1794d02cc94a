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
import datetime as _dt
import hashlib
import json
import os
import pickle
import sys
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from agpt import __version__
from agpt.layout import (
    ADAPTATION_FEATURES,
    ADAPTATION_OUTPUTS,
    INITIAL_GRASP_FEATURES,
    INITIAL_GRASP_OUTPUTS,
    STABILITY_FEATURES,
)

if TYPE_CHECKING:
    from agpt.learning.nets import AttentionPolicyNet, InitialGraspMlp

#: 2 added the optional tensors output.skip and input.log1p_scale (a version-1 core would ignore
#: them and mis-read the file, so it must refuse it). 3 added the stability tensors
#: input.projection, input.quantile_x and input.quantile_z; only files that hold one of them say 3.
#: 4 added the stability ensemble layout (stage{j}.input.*, member{i}.*, ensemble.*: a weighted
#: sum of mixture scores over several input stages, plus a bias); only ensemble files say 4,
#: every other file still says 2 or 3. The core reads 1 to 4.
FORMAT_VERSION = 3
ENSEMBLE_FORMAT_VERSION = 4
BASE_FORMAT_VERSION = 2
# Buffers of the torch modules -> tensor names in the file.
_BUFFER_NAMES = {
    "in_mean": "input.mean",
    "in_scale": "input.scale",
    "out_mean": "output.mean",
    "out_scale": "output.scale",
    "out_skip": "output.skip",  # initial grasp only; written only when non-zero
}


def data_hash(*arrays: npt.ArrayLike) -> str:
    """sha256 over the arrays' bytes (dtype and shape included): which data a model saw."""
    h = hashlib.sha256()
    for a in arrays:
        arr = np.ascontiguousarray(a)
        h.update(f"{arr.dtype.str}{arr.shape}".encode())
        h.update(arr.tobytes())
    return "sha256:" + h.hexdigest()


def _base_metadata(
    kind: str,
    features: Sequence[str],
    outputs: Sequence[str],
    *,
    data_sha: str | None,
    metrics: Mapping[str, Any] | None,
    placeholder: bool,
    extra: Mapping[str, str] | None = None,
    version: int = BASE_FORMAT_VERSION,
) -> dict[str, str]:
    meta = {
        "agpt.kind": kind,
        "agpt.format_version": str(version),
        "agpt.features": json.dumps(list(features)),
        "agpt.outputs": json.dumps(list(outputs)),
        "agpt.normalisation": (
            "z = (x - input.mean) / input.scale; y = output.mean + output.scale * net(z)"
        ),
        "agpt.data_hash": data_sha or "none",
        "agpt.metrics": json.dumps(dict(metrics or {}), sort_keys=True),
        "agpt.placeholder": "1" if placeholder else "0",
        "agpt.created": _dt.datetime.now(_dt.UTC).replace(microsecond=0).isoformat(),
        "agpt.version": __version__,
    }
    meta.update(extra or {})
    return meta


def write_model_file(
    path: str | Path, tensors: Mapping[str, np.ndarray], metadata: Mapping[str, str]
) -> Path:
    """Atomically write tensors + metadata as safetensors; checks names, dtypes and finiteness."""
    from safetensors.numpy import save_file

    path = Path(path)
    clean: dict[str, np.ndarray] = {}
    for name, arr in tensors.items():
        a = np.ascontiguousarray(arr)
        if a.dtype not in (np.float32, np.float64):
            raise ValueError(
                f"{path}: tensor {name!r} has dtype {a.dtype}, expected float32 or float64"
            )
        if not np.isfinite(a).all():
            raise ValueError(f"{path}: tensor {name!r} holds NaN or infinity; refusing to export")
        clean[name] = a
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    os.close(fd)
    try:
        save_file(clean, tmp, metadata=dict(metadata))
        os.chmod(tmp, 0o644)  # mkstemp creates 0600; model files are for everyone to read
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def _torch_tensors(module: Any) -> dict[str, np.ndarray]:
    out: dict[str, np.ndarray] = {}
    for key, value in module.state_dict().items():
        arr = value.detach().cpu().numpy().astype(np.float32)
        if key == "out_skip" and not arr.any():
            continue  # no skip: the file stays the plain y = output.mean + output.scale * net(z)
        out[_BUFFER_NAMES.get(key, key)] = arr
    return out


def export_initial_grasp(
    module: InitialGraspMlp,
    path: str | Path,
    *,
    features: Sequence[str] = INITIAL_GRASP_FEATURES,
    data_sha: str | None = None,
    metrics: Mapping[str, Any] | None = None,
    placeholder: bool = False,
) -> Path:
    """Write an :class:`InitialGraspMlp` as kind ``initial_grasp``."""
    if len(features) != module.config.d_in:
        raise ValueError(
            f"{len(features)} feature names for a network with d_in={module.config.d_in}"
        )
    meta = _base_metadata(
        "initial_grasp",
        features,
        INITIAL_GRASP_OUTPUTS,
        data_sha=data_sha,
        metrics=metrics,
        placeholder=placeholder,
        extra={"agpt.mlp.activations": ",".join(module.activations)},
    )
    tensors = _torch_tensors(module)
    if "output.skip" in tensors:
        meta["agpt.normalisation"] += " + output.skip @ x"
    return write_model_file(path, tensors, meta)


def export_adaptation(
    module: AttentionPolicyNet,
    path: str | Path,
    *,
    features: Sequence[str] = ADAPTATION_FEATURES,
    data_sha: str | None = None,
    metrics: Mapping[str, Any] | None = None,
    placeholder: bool = False,
    outputs: Sequence[str] = ADAPTATION_OUTPUTS,
) -> Path:
    """Write an :class:`AttentionPolicyNet` as kind ``adaptation``; ``outputs`` names what it
    predicts (``dtheta``, the paper's label, or ``dforce_n``; the controller reads it)."""
    c = module.config
    if len(features) != c.d_in:
        raise ValueError(f"{len(features)} feature names for a network with d_in={c.d_in}")
    meta = _base_metadata(
        "adaptation",
        features,
        outputs,
        data_sha=data_sha,
        metrics=metrics,
        placeholder=placeholder,
        extra={
            "agpt.attn.n_heads": str(c.n_heads),
            "agpt.attn.n_blocks": str(c.n_blocks),
            "agpt.attn.window": str(c.window),
            "agpt.attn.alibi": "1" if c.alibi else "0",
            "agpt.attn.ln_eps": repr(float(c.ln_eps)),
            "agpt.attn.ff_activation": c.ff_activation,
            "agpt.attn.head_activations": ",".join(module.head_activations),
            "agpt.attn.receptive_field": str(c.receptive_field),
        },
    )
    return write_model_file(path, _torch_tensors(module), meta)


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
    return _base_metadata(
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
    if (quantile_x is None) != (quantile_z is None):
        raise ValueError("quantile_x and quantile_z go together")
    if quantile_x is not None:
        qx = np.asarray(quantile_x, dtype=np.float64)
        qz = np.asarray(quantile_z, dtype=np.float64)
        if qx.ndim != 2 or qx.shape[0] != d or qz.shape != qx.shape or qx.shape[1] < 2:
            raise ValueError(
                f"quantile_x/quantile_z must both have shape ({d}, q >= 2), got "
                f"{qx.shape} and {qz.shape}"
            )
        if (np.diff(qx, axis=1) < 0).any():
            raise ValueError("quantile_x knots must be non-decreasing along each row")
        new_tensors["input.quantile_x"] = qx
        new_tensors["input.quantile_z"] = qz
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
        c = np.asarray(log1p_scale, dtype=np.float64)
        if c.shape != (d,) or not np.isfinite(c).all() or (c < 0).any():
            raise ValueError(f"log1p_scale must have shape ({d},) with finite entries >= 0")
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
    if (quantile_x is None) != (quantile_z is None):
        raise ValueError("quantile_x and quantile_z go together")
    if quantile_x is not None:
        qx = np.asarray(quantile_x, dtype=np.float64)
        qz = np.asarray(quantile_z, dtype=np.float64)
        if qx.ndim != 2 or qx.shape[0] != d or qz.shape != qx.shape or qx.shape[1] < 2:
            raise ValueError(
                f"quantile_x/quantile_z must both have shape ({d}, q >= 2), got "
                f"{qx.shape} and {qz.shape}"
            )
        if (np.diff(qx, axis=1) < 0).any():
            raise ValueError("quantile_x knots must be non-decreasing along each row")
        out[f"{prefix}input.quantile_x"] = qx
        out[f"{prefix}input.quantile_z"] = qz
    out[f"{prefix}input.mean"] = np.asarray(mean, dtype=np.float64)
    out[f"{prefix}input.scale"] = np.asarray(scale, dtype=np.float64)
    if out[f"{prefix}input.mean"].shape != (d,) or out[f"{prefix}input.scale"].shape != (d,):
        raise ValueError(f"mean/scale must have shape ({d},)")
    if log1p_scale is not None:
        c = np.asarray(log1p_scale, dtype=np.float64)
        if c.shape != (d,) or not np.isfinite(c).all() or (c < 0).any():
            raise ValueError(f"log1p_scale must have shape ({d},) with finite entries >= 0")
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


def write_placeholders(out_dir: str | Path, seed: int = 0) -> list[Path]:
    """Small untrained models of the right shapes, marked ``agpt.placeholder = 1``, so that the
    controller and the benchmarks run before the training issue ships trained ones."""
    import torch
    from sklearn.mixture import GaussianMixture

    from agpt.learning.nets import AttentionPolicyNet, InitialGraspMlp

    out_dir = Path(out_dir)
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    n_tax = 32
    grasp = InitialGraspMlp().eval()
    # Raw counts 0..4095 and openings 0..1000: scales that keep the untrained net tame.
    grasp.set_normalisation([0.0] * 33, [1000.0] * 33, [400.0], [50.0])
    policy = AttentionPolicyNet().eval()
    policy.set_normalisation([0.0] * 66, [1000.0] * 66, [0.0], [1.0])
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

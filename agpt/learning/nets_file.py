"""Writers of the two torch models: the initial-grasp MLP (kind ``initial_grasp``) and the
attention policy (kind ``adaptation``); tensor names and metadata in docs/model_files.md."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from agpt.layout import (
    ADAPTATION_FEATURES,
    ADAPTATION_OUTPUTS,
    INITIAL_GRASP_FEATURES,
    INITIAL_GRASP_OUTPUTS,
)
from agpt.learning.model_file import base_metadata, write_model_file

if TYPE_CHECKING:
    from agpt.learning.nets import AttentionPolicyNet, InitialGraspMlp

# Buffers of the torch modules -> tensor names in the file.
_BUFFER_NAMES = {
    "in_mean": "input.mean",
    "in_scale": "input.scale",
    "out_mean": "output.mean",
    "out_scale": "output.scale",
    "out_skip": "output.skip",  # initial grasp only; written only when non-zero
}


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
    meta = base_metadata(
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
    meta = base_metadata(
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

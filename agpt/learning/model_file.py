"""What every model file shares: the format versions, the ``agpt.*`` metadata every kind
carries, the data hash, and the atomic safetensors write (docs/model_files.md)."""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import os
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from agpt import __version__

#: 2 added the optional tensors output.skip and input.log1p_scale (a version-1 core would ignore
#: them and mis-read the file, so it must refuse it). 3 added the stability tensors
#: input.projection, input.quantile_x and input.quantile_z; only files that hold one of them say 3.
#: 4 added the stability ensemble layout (stage{j}.input.*, member{i}.*, ensemble.*: a weighted
#: sum of mixture scores over several input stages, plus a bias); only ensemble files say 4,
#: every other file still says 2 or 3. The core reads 1 to 4.
FORMAT_VERSION = 3
ENSEMBLE_FORMAT_VERSION = 4
BASE_FORMAT_VERSION = 2


def data_hash(*arrays: npt.ArrayLike) -> str:
    """sha256 over the arrays' bytes (dtype and shape included): which data a model saw."""
    h = hashlib.sha256()
    for a in arrays:
        arr = np.ascontiguousarray(a)
        h.update(f"{arr.dtype.str}{arr.shape}".encode())
        h.update(arr.tobytes())
    return "sha256:" + h.hexdigest()


def base_metadata(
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

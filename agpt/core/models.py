"""Typed Python owners of the C++ models, and the loaders that build them from model files.

The C++ side reads and validates the file (shapes, dtypes, NaN, kind, format version) so that a
C++-only user gets exactly the same checks; these wrappers add the metadata as Python values and
keep the real-time methods one attribute lookup away from the bound C++ call.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from agpt.core._native import native

ModelError = native.ModelError

F64 = npt.NDArray[np.float64]
F32 = npt.NDArray[np.float32]


def read_metadata(path: str | Path) -> dict[str, str]:
    """The ``__metadata__`` of a safetensors model file (the header only, no tensor data)."""
    from safetensors import safe_open

    path = Path(path)
    if not path.is_file():
        raise ModelError(f"{path}: model file not found")
    try:
        with safe_open(str(path), framework="numpy") as fh:
            meta = fh.metadata()
    except Exception as exc:  # safetensors raises its own error types
        raise ModelError(f"{path}: cannot read the safetensors header ({exc})") from exc
    return dict(meta or {})


class _Model:
    def __init__(self, path: Path | None, metadata: dict[str, str]) -> None:
        self.path = path
        self.metadata = metadata

    def _json(self, key: str) -> Any:
        raw = self.metadata.get(key)
        return None if raw is None else json.loads(raw)

    @property
    def features(self) -> list[str] | None:
        """Input feature names in order, as the model file lists them."""
        value = self._json("agpt.features")
        return None if value is None else [str(v) for v in value]

    @property
    def outputs(self) -> list[str] | None:
        """Output names in order, as the model file lists them."""
        value = self._json("agpt.outputs")
        return None if value is None else [str(v) for v in value]

    @property
    def metrics(self) -> dict[str, Any]:
        value = self._json("agpt.metrics")
        return dict(value) if isinstance(value, dict) else {}

    @property
    def is_placeholder(self) -> bool:
        """True for the untrained placeholder models shipped before training."""
        return self.metadata.get("agpt.placeholder") == "1"


class StabilityModel(_Model):
    """C++-backed stability scorer: higher score = more stable; stable above ``threshold``."""

    def __init__(
        self, native_obj: native.StabilityScorer, metadata: dict[str, str], path: Path | None = None
    ) -> None:
        super().__init__(path, metadata)
        self.native = native_obj
        self.dim: int = native_obj.dim
        self.threshold: float = native_obj.threshold
        self.mode: str = native_obj.mode
        self.score = native_obj.score  # real-time: float64 [dim] -> float

    def score_batch(self, X: F64) -> F64:
        """Scores of the rows of X [n, dim] (allocates; offline use)."""
        return np.asarray(self.native.score_batch(X))

    def is_stable(self, x: F64) -> bool:
        return bool(self.native.score(x) > self.threshold)


class InitialGraspModel(_Model):
    """C++-backed initial grasp generator: (S, theta) -> opening a."""

    def __init__(
        self, native_obj: native.Mlp, metadata: dict[str, str], path: Path | None = None
    ) -> None:
        super().__init__(path, metadata)
        self.native = native_obj
        self.in_dim: int = native_obj.in_dim
        self.out_dim: int = native_obj.out_dim
        self.predict_into = native_obj.predict_into  # real-time

    def predict(self, x: F32) -> F32:
        """float32 [in_dim] -> float32 [out_dim] (allocates the result)."""
        return np.asarray(self.native.predict(x))


class AdaptationPolicy(_Model):
    """C++-backed adaptation policy: ``reset()``, streaming ``step(x_t)``, ``forward(window)``."""

    def __init__(
        self, native_obj: native.AttentionPolicy, metadata: dict[str, str], path: Path | None = None
    ) -> None:
        super().__init__(path, metadata)
        self.native = native_obj
        self.d_in: int = native_obj.d_in
        self.window: int = native_obj.window
        self.receptive_field: int = native_obj.receptive_field
        self.reset = native_obj.reset
        self.step = native_obj.step  # real-time: float32 [d_in] -> float
        self.forward = native_obj.forward  # real-time: float32 [T, d_in] -> float


class TickEngine:
    """All three models in one C++ call per control tick.

    ``tick(stability_x, policy_x, grasp_x, out)`` is real-time: it writes
    out[0] = stability score, out[1] = score - threshold, out[2] = policy output (the opening
    correction), out[3] = the initial grasp generator's opening, into the caller's float64 buffer
    and allocates nothing. The policy's streaming state advances by one step per call.
    """

    OUT_SIZE = 4

    def __init__(
        self, stability: StabilityModel, policy: AdaptationPolicy, grasp: InitialGraspModel
    ) -> None:
        self.stability = stability
        self.policy = policy
        self.grasp = grasp
        self.native = native.TickEngine(stability.native, policy.native, grasp.native)
        self.tick = self.native.tick
        self.reset = self.native.reset

    def buffers(self) -> tuple[F64, F32, F32, F64]:
        """Preallocated (stability_x, policy_x, grasp_x, out) of the right dtypes and sizes."""
        return (
            np.zeros(self.native.stability_dim, dtype=np.float64),
            np.zeros(self.native.policy_dim, dtype=np.float32),
            np.zeros(self.native.grasp_dim, dtype=np.float32),
            np.zeros(self.OUT_SIZE, dtype=np.float64),
        )


def load_stability(path: str | Path) -> StabilityModel:
    """Load ``models/stability.safetensors`` (or any stability file) into the C++ core."""
    path = Path(path)
    obj = native.load_stability(str(path))
    return StabilityModel(obj, read_metadata(path), path)


def load_initial_grasp(path: str | Path) -> InitialGraspModel:
    path = Path(path)
    obj = native.load_initial_grasp(str(path))
    return InitialGraspModel(obj, read_metadata(path), path)


def load_adaptation(path: str | Path) -> AdaptationPolicy:
    path = Path(path)
    obj = native.load_adaptation(str(path))
    return AdaptationPolicy(obj, read_metadata(path), path)

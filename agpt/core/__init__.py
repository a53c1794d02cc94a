"""The C++ inference core (``agpt._core``) behind typed Python wrappers.

Load models with :func:`load_stability`, :func:`load_initial_grasp`, :func:`load_adaptation`;
run a control tick with :class:`TickEngine`. Model files are described in docs/model_files.md.
"""

from importlib.resources import files
from pathlib import Path

from agpt.core._native import native
from agpt.core.models import (
    AdaptationPolicy,
    InitialGraspModel,
    ModelError,
    StabilityModel,
    TickEngine,
    load_adaptation,
    load_initial_grasp,
    load_stability,
    read_metadata,
)


def _shipped_models() -> Path:
    """The wheel's copy (``agpt/models``, package data) or, in a source checkout or an editable
    install, the top-level ``models/`` it is made from."""
    packaged = Path(str(files("agpt") / "models"))
    if packaged.is_dir():
        return packaged
    return Path(__file__).resolve().parents[2] / "models"


#: The shipped models; ``--models DIR`` overrides them on every command.
MODELS_DIR = _shipped_models()


def build_info() -> dict[str, str]:
    """Which compiled variant runs, and the SIMD instruction sets it uses."""
    return dict(native.build_info())


__all__ = [
    "MODELS_DIR",
    "AdaptationPolicy",
    "InitialGraspModel",
    "ModelError",
    "StabilityModel",
    "TickEngine",
    "build_info",
    "load_adaptation",
    "load_initial_grasp",
    "load_stability",
    "native",
    "read_metadata",
]

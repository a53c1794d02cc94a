"""Feature layouts of the three models: names in order, shared by training, export and runtime.

The stability vector X = (S, theta, P), d = 40; the initial grasp input (S, theta), 33; the
adaptation step input (dS, S, theta, dtheta), 66. Taxel order: finger 0 taxels 0..15 row-major,
then finger 1 (docs/architecture.md#units; the model files: docs/model_files.md).
"""

from __future__ import annotations

N_TAXELS = 32

TAXELS: tuple[str, ...] = tuple(f"S{f}_{i:02d}" for f in range(2) for i in range(16))
DELTA_TAXELS: tuple[str, ...] = tuple(f"dS{f}_{i:02d}" for f in range(2) for i in range(16))
POSE: tuple[str, ...] = ("P.x", "P.y", "P.z", "P.qw", "P.qx", "P.qy", "P.qz")

STABILITY_FEATURES: tuple[str, ...] = (*TAXELS, "theta", *POSE)
INITIAL_GRASP_FEATURES: tuple[str, ...] = (*TAXELS, "theta")
INITIAL_GRASP_OUTPUTS: tuple[str, ...] = ("opening",)
ADAPTATION_FEATURES: tuple[str, ...] = (*DELTA_TAXELS, *TAXELS, "theta", "dtheta")
ADAPTATION_OUTPUTS: tuple[str, ...] = ("dtheta",)

assert len(STABILITY_FEATURES) == 40
assert len(INITIAL_GRASP_FEATURES) == 33
assert len(ADAPTATION_FEATURES) == 66

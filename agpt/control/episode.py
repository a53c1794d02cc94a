"""Building a controller run: models, backend, configuration, and the simulated episode.

Used by ``agpt-controller`` and the tests; nothing here runs per tick.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from agpt.control.backend import SimBackend
from agpt.control.config import ControllerConfig
from agpt.control.loop import Controller
from agpt.control.summary import EpisodeSummary
from agpt.core import (
    MODELS_DIR,
    ModelError,
    TickEngine,
    load_adaptation,
    load_initial_grasp,
    load_stability,
)
from agpt.layout import INITIAL_GRASP_FEATURES, engine_layout

if TYPE_CHECKING:
    from agpt.sim.disturbances import Disturbance
    from agpt.sim.world import SimWorld


#: The learned grip's policy (agpt-train dagger), beside the shipped adaptation policy.
LEARNED_GRIP_FILE = "learned_grip.safetensors"


def load_engine(models_dir: Path = MODELS_DIR, policy_file: str = "") -> TickEngine:
    """The three shipped models behind one TickEngine; refuses files whose inputs do not match
    the controller's feature layout (a model trained for another sensor or layout).
    ``policy_file``: another adaptation policy in ``models_dir`` (e.g. LEARNED_GRIP_FILE)."""
    stability = load_stability(models_dir / "stability.safetensors")
    policy = load_adaptation(models_dir / (policy_file or "adaptation.safetensors"))
    grasp = load_initial_grasp(models_dir / "initial_grasp.safetensors")
    try:
        layout = engine_layout(stability.dim, policy.d_in)
    except ValueError as exc:
        bad = stability.path if "stability" in str(exc) else policy.path
        raise ModelError(f"{bad}: {exc}") from None
    for model, expected in (
        (stability, layout.stability_features),
        (policy, layout.adaptation_features),
        (grasp, INITIAL_GRASP_FEATURES),
    ):
        got = model.features
        if got is not None and list(got) != list(expected):
            # Name the first feature that differs: two layouts of one width share their start.
            pairs = zip(got, expected, strict=False)  # widths may differ
            k = next((i for i, (a, b) in enumerate(pairs) if a != b), None)
            where = (
                f"feature {k} is {got[k]!r}, the layout's {expected[k]!r}"
                if k is not None
                else "the widths differ"
            )
            raise ModelError(
                f"{model.path}: its features ({len(got)}: {', '.join(got[:3])}, ...) are not the "
                f"controller's layout ({len(expected)}: {', '.join(expected[:3])}, ...): {where}"
            )
    if grasp.out_dim != 1:
        raise ModelError(f"{grasp.path}: the initial grasp model must have one output")
    return TickEngine(stability, policy, grasp)


@dataclass
class SimEpisode:
    """A simulated episode: which object, which disturbances (timed from the first HOLD)."""

    object_name: str = "wine_bottle"
    objects: str = "test"  # "test", "train" or a catalog file
    disturbances: list[Disturbance] = field(default_factory=list)
    seed: int = 0
    duration_s: float = 12.0
    release_at_s: float | None = None
    grasp_height_mm: float = 0.0
    approach_mm: float = 30.0


def default_disturbances() -> list[Disturbance]:
    from agpt.sim.disturbances import Pour

    return [Pour(start_s=1.0, duration_s=20.0, rate_g_s=25.0, jitter=0.1)]


def make_sim(episode: SimEpisode) -> tuple[SimWorld, SimBackend]:
    from agpt.sim.catalog import find_object
    from agpt.sim.world import SimWorld

    obj = find_object(episode.objects, episode.object_name)
    world = SimWorld(
        obj,
        seed=episode.seed,
        grasp_height_mm=episode.grasp_height_mm,
        approach_mm=episode.approach_mm,
    )
    return world, SimBackend(world, episode.disturbances)


def run_sim_episode(
    episode: SimEpisode,
    cfg: ControllerConfig | None = None,
    engine: TickEngine | None = None,
) -> tuple[Controller, EpisodeSummary]:
    world, backend = make_sim(episode)
    ctrl = Controller(
        backend,
        engine or load_engine(),
        cfg or ControllerConfig(),
        object_width_mm=world.object.width_mm,
        max_ticks=int(episode.duration_s * (cfg or ControllerConfig()).rate_hz) + 16,
    )
    summary = ctrl.run(episode.duration_s, release_at_s=episode.release_at_s)
    return ctrl, summary

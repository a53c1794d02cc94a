"""The simulated protocol as data: which trials a build runs (paper §III-B).

1200 trials on the 12 training objects, varied over grip height, size/curvature and the
disturbance (a pull, a press or water poured in); :func:`make_protocol` turns a
:class:`DatasetConfig` into the list of :class:`agpt.demo.trial.TrialSpec`, seeded, so the same
config gives the same datasets bit for bit.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from agpt.data.dataset import DatasetError
from agpt.profiles import EG2_SIM

if TYPE_CHECKING:  # the simulator is imported where the protocol runs
    from agpt.sim.catalog import ObjectSpec


@dataclass(frozen=True, slots=True)
class DatasetConfig:
    """The protocol as data; the same config gives the same datasets bit for bit."""

    n_trials: int = 1200
    seed: int = 0
    #: Training catalog: "train" or a catalog file (docs/simulator.md#objects).
    objects: str = "train"
    test_objects: str = "test"  # never allowed in training data
    careless_share: float = 0.17  # 204 of 1200: the stability negatives
    disturbances: tuple[str, ...] = ("pull", "press", "pour")
    height_fraction: float = 0.5  # grip heights within this fraction of the free height
    width_scale: tuple[float, float] = (0.92, 1.08)  # size / curvature variants
    duration_s: tuple[float, float] = (0.9, 1.4)  # disturbance length
    amount_fraction: tuple[float, float] = (0.3, 0.9)  # of what the expert can still hold
    max_push_n: float = 3.0
    points_initial_grasp: int = 10
    points_stable: int = 3
    points_held: int = 4  # lifted holds, disturbances included, labelled from truth
    points_unstable: int = 15
    points_adaptation: int = 14
    store_episodes: bool = True

    def as_json(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        return {k: list(v) if isinstance(v, tuple) else v for k, v in d.items()}


#: Effective answer time of the expert to a growing load: reaction delay (<= 0.25 s) plus the
#: tightening time constant, less its lookahead. Measured: faster ramps made it drop.
ANSWER_TIME_S = 0.35


def _expert_hold_n(obj: ObjectSpec) -> float:
    """Per-pad squeeze the least careful expert holds with before a disturbance (clamp 1.2)."""
    from agpt.sim.catalog import GRAVITY_M_S2

    mg = obj.mass_g / 1000.0 * GRAVITY_M_S2
    return 1.2 * max(1.1 * mg / (2.0 * obj.friction), 0.3)


def disturbance_amount(
    obj: ObjectSpec, kind: str, profile: str, duration_s: float, fraction: float, max_push_n: float
) -> float:
    """How big a pull / press (N) or pour (g) the expert can answer, times ``fraction``.

    Bounded by (1) the grip at the force limit with the largest margin (2.0), and (2) for a
    ramp or a pour, the load rate the expert can follow (its spare grip over ANSWER_TIME_S);
    a step or an impulse arrives at once, so it must fit in the spare grip itself.
    """
    from agpt.sim.catalog import GRAVITY_M_S2

    mg = obj.mass_g / 1000.0 * GRAVITY_M_S2
    limit_n = 0.8 * obj.force_cap_n(EG2_SIM.max_force_n)
    extra = 2.0 * obj.friction * limit_n / 2.0 - mg
    spare = 2.0 * obj.friction * _expert_hold_n(obj) - mg
    if kind == "pour" or profile == "ramp":
        extra = min(extra, spare / ANSWER_TIME_S * duration_s)
    else:
        extra = min(extra, 0.8 * spare)
    extra = max(extra, 0.0)
    if kind == "pour":
        return fraction * min(extra / GRAVITY_M_S2 * 1000.0, obj.capacity_g)
    return fraction * min(extra, max_push_n)


def make_protocol(config: DatasetConfig, objects: dict[str, ObjectSpec]) -> list[Any]:
    """The list of :class:`TrialSpec` for a build: objects round-robin, parameters seeded."""
    from agpt.demo.trial import TrialSpec

    names = sorted(objects)
    rng = np.random.default_rng(np.random.SeedSequence([config.seed, 0xDA7A]))
    n_careless = round(config.n_trials * config.careless_share)
    # Careless trials spread evenly over the run (and so over the objects).
    careless = set(np.linspace(0, config.n_trials - 1, n_careless).round().astype(int).tolist())
    specs = []
    for i in range(config.n_trials):
        name = names[i % len(names)]
        obj = objects[name]
        free = max(0.0, obj.height_mm / 2.0 - 15.0)  # pad half height 10 mm + 5 mm clearance
        height = float(rng.uniform(-1.0, 1.0)) * config.height_fraction * free
        scale = float(rng.uniform(*config.width_scale))
        kind = config.disturbances[int(rng.integers(len(config.disturbances)))]
        profile = str(rng.choice(["ramp", "ramp", "step", "impulse"]))
        duration = float(rng.uniform(*config.duration_s))
        frac = float(rng.uniform(*config.amount_fraction))
        direction = (0.0, 0.0, -1.0)
        if kind == "pour":
            profile = "ramp"
        elif profile == "impulse":
            duration *= 0.4  # a tug or a tap, not a sustained push
        amount = disturbance_amount(obj, kind, profile, duration, frac, config.max_push_n)
        if kind == "pull":
            # Pull down and somewhat sideways, as a hand pulls on a held bottle.
            a = float(rng.uniform(0.0, 2.0 * math.pi))
            s = float(rng.uniform(0.0, 0.4))
            direction = (s * math.cos(a), s * math.sin(a), -1.0)
        specs.append(
            TrialSpec(
                trial_index=i,
                object=name,
                seed=int(rng.integers(2**31 - 1)),
                catalog=config.objects,
                operator="careless" if i in careless else "expert",
                grasp_height_mm=round(height, 2),
                width_scale=round(scale, 4),
                disturbance=kind,
                amount=round(amount, 4),
                profile=profile,
                direction=direction,
                disturb_duration_s=round(duration, 3),
            )
        )
    return specs


def check_no_test_objects(train: dict[str, ObjectSpec], test: dict[str, ObjectSpec]) -> None:
    """Raise :class:`DatasetError` if a test object (by name or physical spec) is in ``train``."""
    same_name = sorted(set(train) & set(test))
    if same_name:
        raise DatasetError(f"test objects in the training catalog: {same_name}")

    def key(o: ObjectSpec) -> tuple[Any, ...]:
        return (o.shape, o.size_mm, o.mass_g, o.capacity_g, o.friction)

    test_keys = {key(o): n for n, o in test.items()}
    clones = sorted(f"{n} = {test_keys[key(o)]}" for n, o in train.items() if key(o) in test_keys)
    if clones:
        raise DatasetError(f"training objects identical to test objects: {clones}")

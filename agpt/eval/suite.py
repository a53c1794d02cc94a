"""The disturbance suite: pulls and presses of rising force, impulses, vibration, arm shake.

Forces are given in multiples of the object's own weight ``W = m g``, so that one case is the
same relative disturbance on a 14 g pill box and a 130 g wine bottle: a pull of level 1 doubles
the load the grasp carries. Pulls and presses ramp up over ``rise_s`` (a hand pulling harder
and harder), hold, and let go; rising levels 0.5, 1, 2 and 4 W. Impulses are half-sine tugs of
0.15 s. Vibration is a vertical sine force of 0.5 W at 2, 8 and 25 Hz. Arm shakes add the
inertial load ``m a`` (peak acceleration ``a = A (2 pi f)^2``).

Each run records the case's peak load on the grasp and whether it is *below the physical
limit* ``2 mu F_cap`` (the object's force cap: the gripper's 20 N, or the crush force if lower).
A case above the limit cannot be held by any controller on that object; it stays in the suite
to show where things break, and is left out of the no-drop criterion. All runs start with the
object empty; every disturbance starts ``ONSET_S`` after the first hold.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from agpt.eval.protocol import MAX_FORCE_N
from agpt.eval.slip_servo import SlipServoParams
from agpt.eval.spec import RunSpec
from agpt.sim.catalog import GRAVITY_M_S2, ObjectSpec
from agpt.sim.disturbances import Disturbance, Push, Shake, Vibration

ONSET_S = 0.5
#: After the disturbance, long enough for ADAPT to settle back to HOLD (stable_settle_s 0.6 s
#: after the last slip), which the recovery rate counts.
SETTLE_S = 1.5


@dataclass(frozen=True, slots=True)
class CaseDef:
    """One suite case, object-independent: kind, level (fraction of the headroom), timing."""

    name: str
    kind: str  # pull_ramp | press_ramp | pull_impulse | vibration | shake
    level: float = 0.0  # multiple of the object's weight (forces); unused for shakes
    duration_s: float = 3.0
    rise_s: float = 2.0
    frequency_hz: float = 0.0
    amplitude_mm: float = 0.0
    direction: tuple[float, float, float] = (0.0, 0.0, -1.0)


CASES: tuple[CaseDef, ...] = (
    CaseDef("pull_ramp_0.5w", "pull_ramp", 0.5),
    CaseDef("pull_ramp_1w", "pull_ramp", 1.0),
    CaseDef("pull_ramp_2w", "pull_ramp", 2.0),
    CaseDef("pull_ramp_4w", "pull_ramp", 4.0),
    CaseDef("press_ramp_1w", "press_ramp", 1.0),
    CaseDef("pull_impulse_2w", "pull_impulse", 2.0, duration_s=0.15),
    CaseDef("vibration_2hz", "vibration", 0.5, duration_s=2.0, frequency_hz=2.0),
    CaseDef("vibration_8hz", "vibration", 0.5, duration_s=2.0, frequency_hz=8.0),
    CaseDef("vibration_25hz", "vibration", 0.5, duration_s=2.0, frequency_hz=25.0),
    CaseDef(
        "shake_vertical_3hz",
        "shake",
        duration_s=2.0,
        frequency_hz=3.0,
        amplitude_mm=5.0,
        direction=(0.0, 0.0, 1.0),
    ),
    CaseDef(
        "shake_lateral_5hz",
        "shake",
        duration_s=2.0,
        frequency_hz=5.0,
        amplitude_mm=3.0,
        direction=(0.0, 1.0, 0.0),
    ),
)
CASE_NAMES = tuple(c.name for c in CASES)


def weight_n(obj: ObjectSpec) -> float:
    return obj.mass_g / 1000.0 * GRAVITY_M_S2


def limit_load_n(obj: ObjectSpec) -> float:
    """The most load two pads carry at the object's force cap: 2 mu F_cap."""
    return 2.0 * obj.friction * obj.force_cap_n(MAX_FORCE_N)


def case_disturbance(case: CaseDef, obj: ObjectSpec) -> tuple[Disturbance, float]:
    """The disturbance for one object and its peak load on the grasp (N)."""
    w = weight_n(obj)
    force = case.level * w
    if case.kind in ("pull_ramp", "press_ramp"):
        d: Disturbance = Push(
            kind="pull" if case.kind == "pull_ramp" else "press",
            start_s=ONSET_S,
            duration_s=case.duration_s,
            force_n=force,
            direction=(0.0, 0.0, -1.0),
            profile="ramp",
            rise_s=case.rise_s,
        )
        return d, w + force
    if case.kind == "pull_impulse":
        d = Push(
            kind="pull",
            start_s=ONSET_S,
            duration_s=case.duration_s,
            force_n=force,
            direction=(0.0, 0.0, -1.0),
            profile="impulse",
        )
        return d, w + force
    if case.kind == "vibration":
        d = Vibration(
            start_s=ONSET_S,
            duration_s=case.duration_s,
            frequency_hz=case.frequency_hz,
            amplitude_n=force,
            direction=(0.0, 0.0, 1.0),
        )
        return d, w + force
    if case.kind == "shake":
        accel = case.amplitude_mm / 1000.0 * (2.0 * math.pi * case.frequency_hz) ** 2
        m = obj.mass_g / 1000.0
        vertical = abs(case.direction[2]) > 0.5
        peak = m * (GRAVITY_M_S2 + accel) if vertical else m * math.hypot(GRAVITY_M_S2, accel)
        d = Shake(
            start_s=ONSET_S,
            duration_s=case.duration_s,
            frequency_hz=case.frequency_hz,
            amplitude_mm=case.amplitude_mm,
            direction=case.direction,
        )
        return d, peak
    raise ValueError(f"unknown suite case kind {case.kind!r}")


def suite_spec(
    case: CaseDef,
    obj: ObjectSpec,
    controller: str,
    seed: int,
    *,
    models_dir: str = "",
    servo: SlipServoParams | None = None,
    protocol: str = "suite",
    keep_series: bool = False,
) -> RunSpec:
    d, peak = case_disturbance(case, obj)
    window = (ONSET_S, ONSET_S + case.duration_s)
    return RunSpec(
        protocol=protocol,
        case=case.name,
        controller=controller,
        obj=obj,
        seed=seed,
        disturbances=(d,),
        window_s=window,
        settle_s=SETTLE_S,
        max_duration_s=7.0 + window[1] + SETTLE_S,
        models_dir=models_dir,
        servo=servo or SlipServoParams(),
        keep_series=keep_series,
        peak_load_n=peak,
        below_limit=peak <= limit_load_n(obj) * (1.0 + 1e-9),
        load_fraction=peak / limit_load_n(obj),
        period_hz=case.frequency_hz if case.kind in ("vibration", "shake") else 0.0,
    )


def cases_by_name(names: list[str] | None) -> tuple[CaseDef, ...]:
    if not names:
        return CASES
    known = {c.name: c for c in CASES}
    bad = [n for n in names if n not in known]
    if bad:
        raise ValueError(f"unknown suite case(s) {', '.join(bad)} (known: {', '.join(known)})")
    return tuple(known[n] for n in names)

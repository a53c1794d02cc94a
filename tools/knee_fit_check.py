#!/usr/bin/env python3
"""How close the grip law's limit-load fit comes to a thin wall's true limit (docs/controller.md,
"Crush").

Runs he-AGPT's Table I pour (20 g/s) on each test object with a crush force, and reads the grip
law every tick: its estimate of the limit load (the fit's vertex) and its set-point. Scoring
only: the controller never sees ``crush_force_n``; this tool compares against it. Per run it
prints the estimate over the true limit when the set-point first reached 80, 85 and 90 % of it,
the highest set-point over the limit, and the run's outcome::

    python tools/knee_fit_check.py                 # seeds 0-2
    python tools/knee_fit_check.py --seeds 1 --set knee_margin=0.87
    python tools/knee_fit_check.py --resolution    # the best the fit can do on ideal points

``--resolution`` asks what the opening's whole-unit resolution allows at best: the controller's
own fit (``GripLaw``) is fed ideal quasi-static points of each wall's curve (the simulator's
``WallCurve``), the force rising from half the limit load in the fit's own steps, the opening
read in whole units with a random sub-unit offset (1000 offsets). It prints, per object, the
share of offsets for which the fit has counted (a finite limit-load estimate) by 80, 85, 90
and 95 % of the limit load, and the median estimate over the limit where it first counts.
"""

from __future__ import annotations

import argparse
import math
from dataclasses import replace
from typing import Any

import numpy as np

from agpt.control.config import ControllerConfig
from agpt.control.grip import GripLaw
from agpt.control.loop import Controller
from agpt.eval.cli import POUR_START_S, parse_overrides
from agpt.eval.metrics import pour_metrics
from agpt.eval.protocol import _run_controller, pour_spec
from agpt.hardware.base import UNITS_MAX
from agpt.profiles import EG2_SIM
from agpt.sim.catalog import ObjectSpec, resolve_objects
from agpt.sim.model import PhysicsConfig, WallCurve

FRACTIONS = (0.80, 0.85, 0.90)


def check(name: str, seed: int, config: tuple[tuple[str, Any], ...]) -> str:
    """One pour: the fit's estimate / limit as the set-point passes FRACTIONS of the limit."""
    obj = resolve_objects("test")[name]
    limit = float(obj.crush_force_n or math.inf)
    spec = pour_spec(obj, "grip_law", seed, rate_g_s=20.0, start_s=POUR_START_S)
    spec = replace(spec, law_config=config)
    seen: dict[float, float] = {}
    peak = [0.0]

    def probe(c: Controller) -> None:
        g = c.grip
        if not g.active:
            return
        peak[0] = max(peak[0], g.force_n)
        for f in FRACTIONS:
            if f not in seen and g.force_n >= f * limit:
                seen[f] = g.limit_n

    series, _ = _run_controller(spec, on_tick=[probe])
    m = pour_metrics(series, spec)
    cells = []
    for f in FRACTIONS:
        est = seen.get(f)
        if est is None:
            cells.append(f"{f:.0%}: -    ")
        elif math.isfinite(est):
            cells.append(f"{f:.0%}: {est / limit:.2f}")
        else:
            cells.append(f"{f:.0%}: none")
    held = f"{m['held_g']:.0f}/{obj.holding_limit_g(20.0):.0f} g"
    return (
        f"{name:12s} seed {seed}  estimate/limit at the set-point's {'  '.join(cells)}  "
        f"peak {peak[0] / limit:.2f}  {m['outcome']} {held}"
    )


def resolution(obj: ObjectSpec, cfg: ControllerConfig, offsets: int = 1000) -> str:
    """The fit on ideal points read in whole opening units (see the module's docstring)."""
    wall = WallCurve(obj, PhysicsConfig())
    peak = float(obj.crush_force_n or math.inf)
    units_per_mm = UNITS_MAX / EG2_SIM.stroke_mm
    forces = np.arange(0.5 * peak, 0.999 * peak, cfg.knee_step_n / 2.0)
    # The fingers' travel across the grip at each force: both pad springs (wall and skins).
    rise = int(np.argmax(wall.force_n)) + 1  # the curve up to the limit load
    travel = np.interp(forces, wall.force_n[:rise], wall.pad_mm[:rise]) * 2.0
    rng = np.random.default_rng(0)
    first: list[float] = []  # force / peak at which the fit first counts (inf: never)
    est: list[float] = []
    for _ in range(offsets):
        law = GripLaw(cfg, EG2_SIM.max_force_n)
        off = rng.uniform(0.0, 1.0)
        counted = math.inf
        for f, mm in zip(forces.tolist(), travel.tolist(), strict=True):
            opening = 800.0 - math.floor(mm * units_per_mm + off)
            law._watch_knee(opening, f)  # the controller's own fit, point by point
            if math.isfinite(law.limit_n):
                counted = f / peak
                est.append(law.limit_n / peak)
                break
        first.append(counted)
    a = np.asarray(first)
    shares = "  ".join(f"{q:.0%}: {np.mean(a <= q):4.0%}" for q in (0.80, 0.85, 0.90, 0.95))
    med = f"{np.median(est):.2f}" if est else "-"
    return f"{obj.name:12s} counted by {shares}   estimate/limit when it counts (median) {med}"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE")
    ap.add_argument("--resolution", action="store_true", help="ideal points, whole units")
    args = ap.parse_args()
    config = parse_overrides(args.set)
    if args.resolution:
        cfg = ControllerConfig().replace(**dict(config))
        for obj in resolve_objects("test").values():
            if obj.crush_force_n is not None:
                print(resolution(obj, cfg), flush=True)
        return 0
    for name, obj in resolve_objects("test").items():
        if obj.crush_force_n is None:
            continue
        for seed in range(args.seeds):
            print(check(name, seed, config), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

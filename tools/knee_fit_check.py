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
"""

from __future__ import annotations

import argparse
import math
from dataclasses import replace
from typing import Any

from agpt.control.loop import Controller
from agpt.eval.cli import POUR_START_S, parse_overrides
from agpt.eval.metrics import pour_metrics
from agpt.eval.protocol import _run_controller, pour_spec
from agpt.sim.catalog import resolve_objects

FRACTIONS = (0.80, 0.85, 0.90)


def check(name: str, seed: int, config: tuple[tuple[str, Any], ...]) -> str:
    """One pour: the fit's estimate / limit as the set-point passes FRACTIONS of the limit."""
    obj = resolve_objects("test")[name]
    limit = float(obj.crush_force_n or math.inf)
    spec = pour_spec(obj, "he_agpt", seed, rate_g_s=20.0, start_s=POUR_START_S)
    spec = replace(spec, he_agpt_config=config)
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


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE")
    args = ap.parse_args()
    config = parse_overrides(args.set)
    for name, obj in resolve_objects("test").items():
        if obj.crush_force_n is None:
            continue
        for seed in range(args.seeds):
            print(check(name, seed, config), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

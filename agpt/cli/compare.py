"""The same pour over the simulator path and over the hardware path, with the timing of each
(:mod:`agpt.rigs.compare`)::

    python -m agpt.cli.compare --object milk_bottle --seeds 0,1,2
    python -m agpt.cli.compare --object wine_bottle --json build/compare.json
    python -m agpt.cli.compare --object milk_bottle --seeds 0,1,2 --sim-only \
        --sim-status-age 0.75     # the simulator path with a state as old as the link's

The hardware runs are real time: run them on a quiet machine (the load average is printed).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from dataclasses import asdict
from pathlib import Path

import numpy as np

from agpt.command_line import make_parser
from agpt.rigs.compare import SeedResult, compare


def format_result(r: SeedResult) -> str:
    t = r.timing
    sm = f"{r.sim_mass_g:.1f} g" if r.sim_mass_g is not None else "-"
    hm = f"{r.hw_mass_g:.1f} g" if r.hw_mass_g is not None else "-"
    return (
        f"seed {r.seed}: simulator path {r.sim_outcome} {sm}; hardware path {r.hw_outcome} {hm} "
        f"({r.mass_diff_pct:+.1f} %); load {r.load:.1f}\n"
        f"  tactile frame at the tick {t.tactile_age_median:.2f} ms old (p95 "
        f"{t.tactile_age_p95:.2f}; simulator path 6.25), repeated {t.tactile_repeat_pct:.1f} %, "
        f"skipped {t.tactile_skip_pct:.1f} % of ticks\n"
        f"  gripper state at the tick {t.state_age_median:.2f} ms old (p90 {t.state_age_p90:.2f}; "
        f"simulator path 0), older than a period on {t.state_older_than_period_pct:.1f} %\n"
        f"  command: tick to device {t.command_to_device_median:.2f} ms (p95 "
        f"{t.command_to_device_p95:.2f}), then the device's {t.device_command_latency:g} ms "
        f"(simulator path: {t.device_command_latency:g} ms in all)\n"
        f"  loop {t.loop_hz:.1f} Hz, {t.overruns} overruns in {t.ticks} ticks"
    )


def _parser() -> argparse.ArgumentParser:
    p = make_parser(
        "python -m agpt.cli.compare",
        "The same pour over the simulator path and the hardware path (emulated).",
    )
    p.add_argument("--object", default="milk_bottle", help="object name in the test catalog")
    p.add_argument("--seeds", default="0", help="comma-separated seeds")
    p.add_argument("--pour", type=float, default=25.0, help="g/s from 1 s after the lift")
    p.add_argument("--duration", type=float, default=12.0, help="s per run")
    p.add_argument("--json", type=Path, help="write the results here")
    p.add_argument(
        "--sim-only", action="store_true", help="the simulator path only (no real-time runs)"
    )
    p.add_argument(
        "--sim-status-age",
        type=float,
        default=0.0,
        metavar="FRAMES",
        help="diagnostic: the simulator path's gripper state this many frames old (0..1; the "
        "hardware path's is one Modbus round trip, ~0.75 of a frame here)",
    )
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    if not 0.0 <= args.sim_status_age <= 1.0:
        print("--sim-status-age wants 0..1 frames", file=sys.stderr)
        return 2
    try:
        seeds = [int(s) for s in args.seeds.split(",")]
    except ValueError:
        print(f"--seeds wants integers, got {args.seeds!r}", file=sys.stderr)
        return 2
    results = compare(
        args.object,
        seeds,
        pour_g_s=args.pour,
        duration_s=args.duration,
        hardware=not args.sim_only,
        sim_status_age_frames=args.sim_status_age,
    )
    age = f", simulator-path state {args.sim_status_age:g} frame old" if args.sim_status_age else ""
    print(f"same pour, {args.object}, {args.pour:g} g/s, {args.duration:g} s{age}:")
    for r in results:
        if args.sim_only:
            m = f"{r.sim_mass_g:.1f} g" if r.sim_mass_g is not None else "-"
            print(f"seed {r.seed}: simulator path {r.sim_outcome} {m}")
        else:
            print(format_result(r))
    sims = [r.sim_mass_g for r in results if r.sim_mass_g is not None]
    hws = [r.hw_mass_g for r in results if r.hw_mass_g is not None]
    if sims and hws and not args.sim_only:
        s, h = float(np.mean(sims)), float(np.mean(hws))
        same = all(r.sim_outcome == r.hw_outcome for r in results)
        print(
            f"mean held: simulator path {s:.1f} g, hardware path {h:.1f} g "
            f"({100.0 * (h - s) / s:+.1f} %); outcomes {'the same' if same else 'DIFFER'}"
        )
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(
            json.dumps([{**asdict(r), "mass_diff_pct": r.mass_diff_pct} for r in results], indent=2)
        )
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

#!/usr/bin/env python3
"""Per-tick compute of the controller over a long simulated run: median, p99, memory.

Compute = features + the core call + guard inputs and the state machine + control law and safety
(steps 2-5 of a tick); physics, device reads/writes and recording are not counted. The run holds
an object for ``--minutes`` of simulated time while disturbances come and go (pulls, presses and
pouring, repeated), so every state's code path runs. Memory is sampled every simulated minute
(the process RSS, and Python's allocated block count) to show there is no growth; tracemalloc is
not used because it slows every allocation and would distort the timings.

    python tools/bench_controller.py --minutes 10 --out build/bench/bench_controller.json
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from agpt.control.config import ControllerConfig, load_config
from agpt.control.episode import SimEpisode, load_engine, make_sim
from agpt.control.loop import Controller
from agpt.sim.disturbances import Pour, Push

ROOT = Path(__file__).resolve().parents[1]
TARGET_P99_US = 300.0


def disturbances(minutes: float) -> list[Pour | Push]:
    out: list[Pour | Push] = []
    period = 20.0
    for k in range(int(minutes * 60 / period)):
        t0 = 2.0 + k * period
        out.append(
            Push("pull", start_s=t0, duration_s=3.0, force_n=0.6, profile="ramp", rise_s=1.0)
        )
        out.append(Push("press", start_s=t0 + 8.0, duration_s=2.0, force_n=0.5, profile="step"))
    out.append(Pour(start_s=5.0, duration_s=minutes * 60.0, rate_g_s=0.15))
    return out


def _rss_mib() -> float:
    """Current resident set size (Linux /proc; 0 elsewhere)."""
    try:
        with open("/proc/self/statm") as fh:
            pages = int(fh.read().split()[1])
    except OSError:
        return 0.0
    return pages * 4096 / 2**20


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=10.0, help="simulated minutes")
    parser.add_argument("--object", default="wine_bottle")
    parser.add_argument(
        "--out", type=Path, default=ROOT / "build" / "bench" / "bench_controller.json"
    )
    parser.add_argument("--config", type=Path, help="TOML with a [controller] table")
    args = parser.parse_args()

    duration = args.minutes * 60.0
    cfg = load_config(args.config) if args.config else ControllerConfig()
    ep = SimEpisode(args.object, disturbances=list(disturbances(args.minutes)), duration_s=duration)
    world, backend = make_sim(ep)
    n_ticks = int(duration * cfg.rate_hz) + 16
    ctrl = Controller(
        backend, load_engine(), cfg, object_width_mm=world.object.width_mm, max_ticks=n_ticks
    )
    ctrl.backend.connect()
    ctrl.request_start()
    memory = []
    wall0 = time.perf_counter()
    minute_ticks = int(60 * cfg.rate_hz)
    for k in range(n_ticks - 16):
        ctrl.step()
        if k % minute_ticks == 0:
            memory.append(
                {
                    "sim_min": k / minute_ticks,
                    "rss_mib": _rss_mib(),
                    "python_blocks": sys.getallocatedblocks(),
                }
            )
        if k % (minute_ticks // 4) == 0:
            print(
                f"\r  {k / minute_ticks:5.2f} / {args.minutes:.0f} simulated min, state "
                f"{ctrl.state.value:<14}",
                end="",
                flush=True,
            )
    wall = time.perf_counter() - wall0
    print()
    cols = ctrl.log.columns()
    held = cols["fsm.state"] >= 0
    stats = {}
    for stage in ("features", "core", "fsm", "safety", "compute"):
        v = cols[f"timing.{stage}_us"][held]
        stats[stage] = {
            "median_us": float(np.median(v)),
            "p99_us": float(np.percentile(v, 99)),
            "max_us": float(v.max()),
        }
    # Growth after the first minute (imports, the first HOLD, buffers filling up are before it).
    growth = memory[-1]["rss_mib"] - memory[1]["rss_mib"] if len(memory) > 2 else 0.0
    blocks = memory[-1]["python_blocks"] - memory[1]["python_blocks"] if len(memory) > 2 else 0
    result = {
        "simulated_min": args.minutes,
        "ticks": int(ctrl.log.n),
        "wall_s": wall,
        "x_real_time": duration / wall,
        "per_tick": stats,
        "target_p99_us": TARGET_P99_US,
        "p99_met": stats["compute"]["p99_us"] <= TARGET_P99_US,
        "memory": memory,
        "rss_growth_mib_after_first_minute": growth,
        "python_block_growth_after_first_minute": blocks,
        "transitions": len(ctrl.fsm.history),
        "adaptations": ctrl.fsm.adapt_count,
        "final_state": ctrl.state.value,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2))
    c = stats["compute"]
    print(
        f"per-tick compute over {args.minutes:g} simulated min ({ctrl.log.n} ticks): median "
        f"{c['median_us']:.1f} µs, p99 {c['p99_us']:.1f} µs (target <= {TARGET_P99_US:.0f}), "
        f"max {c['max_us']:.0f} µs"
    )
    for s in ("features", "core", "fsm", "safety"):
        print(f"  {s:<9} median {stats[s]['median_us']:6.1f} µs  p99 {stats[s]['p99_us']:6.1f} µs")
    print(
        f"memory growth after the first minute: RSS {growth:+.1f} MiB, "
        f"Python blocks {blocks:+d}; "
        f"{len(ctrl.fsm.history)} transitions, {ctrl.fsm.adapt_count} adaptations, ended in "
        f"{ctrl.state.value} (a run that lost the object times idle ticks at the end)"
    )
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()

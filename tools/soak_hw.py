"""Soak the hardware path: grasp after grasp over the emulated ports, a fault injected in each.

Every episode is a whole run as ``agpt-controller --backend hw`` makes it (the EG2 driver behind
its I/O thread, the tactile reader, the arm link; the shipped budgets), against the simulator
behind the ptys (SimRig, arm moved by the controller). Once the controller has held the lifted
object for ``--hold-s``, the next fault of the schedule is injected:

==================  ==============================================  ===========================
fault               what                                            expected
==================  ==============================================  ===========================
crc_burst           the next 6 Modbus replies with a bad CRC        ridden through, then placed
silence_200ms       no Modbus reply for 200 ms (32 ticks)           ridden through, then placed
device_fault        the gripper latches fault code 3                FAULT, hold: still held
tactile_stall       the tactile board stops sending                 FAULT, hold: still held
gripper_vanish      the gripper's port goes away, then comes back   FAULT (port named), the
                                                                    returned port answers
tactile_vanish      the tactile board's port goes away and back     FAULT (port named), the
                                                                    returned port streams
clean               nothing                                         placed
==================  ==============================================  ===========================

Ridden-through episodes then place the object (RELEASE, the arm back down, fingers open). The
report gives, per fault kind, how often it was ridden through or ended in the configured
behaviour, and how often neither (a failure); the tracebacks caught (any exception out of an
episode or a thread); the process's resident memory per episode (flat: the growth over the second
half of the run); and the loop rate and overruns over all episodes.

    python tools/soak_hw.py --minutes 30 --json build/soak/soak_hw.json
    python tools/soak_hw.py --seconds 60                 # what CI runs (tests/hardware)

The budgets default to this shared box's (``SHARED_BOX_*``); ``--watchdog-ms 50 --stale-ms 300``
runs the shipped lab-PC ones. The report gives the worst tactile-frame and gripper-state ages
per episode, the figures the budgets are sized from, and the oldest frame a tick read, as the
watchdog judges it (from the tick log), with the state the loop was in.

Exit code 0 when every episode ended as expected, with no traceback and flat memory.
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import sys
import threading
import time
import traceback
from collections import Counter
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

FAULTS = (
    "crc_burst",
    "silence_200ms",
    "device_fault",
    "tactile_stall",
    "gripper_vanish",
    "tactile_vanish",
    "clean",
)
RIDE_THROUGH = frozenset({"crc_burst", "silence_200ms", "clean"})
#: Budgets for this shared 2-core box, where the emulated devices (MuJoCo, four device threads)
#: run beside the controller and other jobs stall a thread for 100-300 ms now and then (a real
#: adapter is not starved by the host): the tactile watchdog and the gripper staleness limit /
#: miss budget. The shipped ones (50 ms, 300 ms / 48 ticks) are sized for a lab PC and real
#: adapters (docs/hardware.md §6).
SHARED_BOX_WATCHDOG_MS = 300.0
SHARED_BOX_STALE_MS = 700.0
#: Resident memory may grow this much over the second half of the run and still count as flat.
FLAT_MIB = 8.0


@dataclass
class Episode:
    index: int
    fault: str
    expected: str  # "ridden through" | "configured behaviour"
    result: str = ""  # what happened: "ridden through" | "configured behaviour" | "FAILED: ..."
    outcome: str = ""
    fault_reason: str = ""
    ticks: int = 0
    duration_s: float = 0.0
    overruns: int = 0
    misses: int = 0
    driver_retries: int = 0
    write_failures: int = 0
    worst_gap_ms: float = 0.0
    #: The oldest gripper state a tick was given, and the oldest tactile frame a tick ended with
    #: (what the staleness limit and the watchdog are measured against; ms).
    max_state_age_ms: float = 0.0
    max_tactile_age_ms: float = 0.0
    #: The oldest frame a tick read, as the watchdog judged it (the tick's clock minus the
    #: frame's receive time, from the tick log), and the state the loop was in (ms, state).
    loop_tactile_age_ms: float = 0.0
    loop_tactile_age_state: str = ""
    injected: dict[str, int] = field(default_factory=dict)
    rss_mib: float = 0.0
    wall_s: float = 0.0
    load: float = 0.0  # the machine's 1-minute load average at the end (2 cores here)

    @property
    def ok(self) -> bool:
        return self.result == self.expected


def rss_mib() -> float:
    with open("/proc/self/statm") as f:
        pages = int(f.read().split()[1])
    return pages * os.sysconf("SC_PAGE_SIZE") / 2**20


class Soak:
    def __init__(self, args: argparse.Namespace) -> None:
        from agpt.control.config import ControllerConfig
        from agpt.control.episode import load_engine

        self.args = args
        self.engine = load_engine()
        from agpt.hardware.link import LinkConfig

        self.cfg = ControllerConfig(watchdog_ms=args.watchdog_ms)
        budget = args.miss_budget_ticks
        if budget is None:  # the same time as the staleness limit, in ticks
            budget = round(args.stale_ms * self.cfg.rate_hz / 1000.0)
        self.link = LinkConfig(stale_ms=args.stale_ms, miss_budget_ticks=budget)
        self.episodes: list[Episode] = []
        self.tracebacks: list[str] = []
        self._previous_hook = threading.excepthook
        threading.excepthook = self._thread_exception

    def _thread_exception(self, hook_args: Any) -> None:
        text = "".join(
            traceback.format_exception(
                hook_args.exc_type, hook_args.exc_value, hook_args.exc_traceback
            )
        )
        self.tracebacks.append(f"thread {getattr(hook_args.thread, 'name', '?')}: {text}")

    def close(self) -> None:
        threading.excepthook = self._previous_hook

    # -- one episode -------------------------------------------------------------------------

    def episode(self, index: int, fault: str) -> Episode:
        from agpt.control.backend import make_hw_backend
        from agpt.control.loop import Controller
        from agpt.control.states import State
        from agpt.rigs.sim_rig import RigConfig, SimRig

        args = self.args
        ep = Episode(
            index,
            fault,
            "ridden through" if fault in RIDE_THROUGH else "configured behaviour",
        )
        t_wall = time.monotonic()
        rig = SimRig(
            RigConfig(
                object_name=args.object,
                seed=index,
                arm="link",
                pour_g_s=args.pour,
                pour_delay_s=0.5,
            ),
            fault_seed=index,
        )
        rig.start()
        backend: Any = None
        try:
            backend = make_hw_backend(
                rig.gripper_port,
                rig.tactile_port,
                rig.arm_port,
                profile=rig.host_profile,
                link=self.link,
                rate_hz=self.cfg.rate_hz,
            )
            ctrl = Controller(
                backend,
                self.engine,
                self.cfg,
                object_width_mm=rig.object_width_mm,
                max_ticks=int(60 * self.cfg.rate_hz),
            )
            cfg = self.cfg
            hold_ticks = cfg.ticks(args.hold_s)
            state: dict[str, Any] = {"held_at": None, "injected_at": None, "done": False}

            def inject(c: Controller) -> None:
                k = c.tick_index
                if state["held_at"] is None:
                    if c.state in (State.HOLD, State.ADAPT) and rig.phase == "lifted":
                        state["held_at"] = k
                    return
                if state["injected_at"] is None and k - state["held_at"] >= hold_ticks:
                    state["injected_at"] = k
                    self._inject(rig, fault)
                    return
                since = k - (state["injected_at"] or k)
                if fault == "silence_200ms" and since == cfg.ticks(0.2):
                    rig.gripper_faults.configure(silent=False)
                if c.state is State.FAULT:
                    if k - c.fsm.history[-1].tick >= cfg.ticks(0.5):
                        state["done"] = True
                elif state["injected_at"] is not None and since >= cfg.ticks(1.5):
                    c.request_release()  # ridden through: put the object down

            ctrl.on_tick.append(inject)
            try:
                summary = ctrl.run(args.episode_s, stop=lambda c: bool(state["done"]))
            finally:
                backend.close()
            gl = summary.link.get("gripper", {})
            ep.outcome, ep.fault_reason = summary.outcome, summary.fault_reason
            ep.ticks, ep.duration_s = summary.ticks, summary.duration_s
            ep.overruns = summary.overruns
            ep.misses = int(gl.get("misses", 0))
            ep.driver_retries = int(gl.get("driver_retries", 0))
            ep.write_failures = int(gl.get("write_failures", 0))
            ep.worst_gap_ms = float(gl.get("worst_gap_ms", 0.0))
            ep.max_state_age_ms = float(gl.get("max_age_ms", 0.0))
            ep.max_tactile_age_ms = float(summary.link.get("tactile", {}).get("worst_age_ms", 0.0))
            ep.loop_tactile_age_ms, ep.loop_tactile_age_state = loop_frame_age(ctrl)
            ep.injected = {
                f"{where}.{kind}": n
                for where, inj in (("modbus", rig.gripper_faults), ("tactile", rig.tactile_faults))
                for kind, n in inj.counts.items()
                if n
            }
            ep.result = self._judge(ep, rig, summary, state["injected_at"])
        finally:
            if backend is not None:
                backend.close()
            rig.close()
        ep.wall_s = time.monotonic() - t_wall
        return ep

    @staticmethod
    def _inject(rig: Any, fault: str) -> None:
        if fault == "crc_burst":
            rig.gripper_faults.corrupt_next(6)
        elif fault == "silence_200ms":
            rig.gripper_faults.configure(silent=True)
        elif fault == "device_fault":
            rig.inject_device_fault(3)
        elif fault == "tactile_stall":
            rig.silence_tactile()
        elif fault == "gripper_vanish":
            rig.vanish_port("gripper")
        elif fault == "tactile_vanish":
            rig.vanish_port("tactile")

    def _judge(self, ep: Episode, rig: Any, summary: Any, injected_at: int | None) -> str:
        fault = ep.fault
        if injected_at is None and fault != "clean":
            reason = f"{summary.outcome}: {summary.fault_reason}"
            return f"FAILED: the fault was never injected ({reason})"
        if fault in RIDE_THROUGH:
            if summary.outcome != "placed":
                return f"FAILED: {summary.outcome} {summary.fault_reason}".rstrip()
            return "ridden through"
        if summary.outcome != "fault":
            return f"FAILED: {summary.outcome}, expected FAULT"
        expect = {
            "device_fault": "fault code 3",
            "tactile_stall": "tactile stream stale",
            "gripper_vanish": f"gripper port {rig.gripper_port}",
            "tactile_vanish": f"tactile port {rig.tactile_port}",
        }[fault]
        if expect not in summary.fault_reason:
            return f"FAILED: fault reason {summary.fault_reason!r}, expected {expect!r}"
        if not rig.truth().grasped:
            return "FAILED: on_fault = hold, but the object was let go"
        if fault.endswith("_vanish"):
            which = fault.removesuffix("_vanish")
            path = rig.reappear_port(which)
            if not self._port_answers(which, path):
                return f"FAILED: the returned {which} port {path} does not answer"
        return "configured behaviour"

    @staticmethod
    def _port_answers(which: str, path: str) -> bool:
        from agpt.hardware.eg2 import EG2Config, EG2Gripper
        from agpt.hardware.errors import HardwareError
        from agpt.hardware.tactile import SerialTactileSensor

        try:
            if which == "gripper":
                g = EG2Gripper(path, config=EG2Config(attempt_timeout_s=0.1, connect_budget_s=2.0))
                g.connect()
                g.read_state()
                g.disconnect()
            else:
                t = SerialTactileSensor(path)
                t.connect()
                try:
                    t.wait_for_frames(8, 2.0)
                finally:
                    t.disconnect()
        except HardwareError:
            return False
        return True

    # -- the run ------------------------------------------------------------------------------

    def run(self) -> dict[str, Any]:
        t_end = time.monotonic() + self.args.seconds
        index = 0
        while time.monotonic() < t_end:
            fault = FAULTS[index % len(FAULTS)]
            try:
                ep = self.episode(index, fault)
            except Exception:
                self.tracebacks.append(traceback.format_exc())
                ep = Episode(index, fault, "", result="FAILED: exception (traceback)")
                if len(self.tracebacks) >= 3:
                    print("soak: three tracebacks: stopping", file=sys.stderr)
                    t_end = 0.0
            gc.collect()
            ep.rss_mib = rss_mib()
            ep.load = os.getloadavg()[0]
            self.episodes.append(ep)
            if not self.args.quiet:
                print(
                    f"[{index:4d}] {fault:<15} {ep.result:<22} {ep.outcome:<8} "
                    f"{ep.ticks / max(ep.duration_s, 1e-9):6.1f} Hz  overruns {ep.overruns:3d}  "
                    f"misses {ep.misses:2d}  retries {ep.driver_retries:3d}  "
                    f"gap {ep.worst_gap_ms:5.0f} ms  rss {ep.rss_mib:6.1f} MiB"
                    + (f"  ({ep.fault_reason})" if ep.fault_reason and not ep.ok else ""),
                    flush=True,
                )
            index += 1
        return self.report()

    def report(self) -> dict[str, Any]:
        eps = self.episodes
        per_fault: dict[str, dict[str, int]] = {}
        for f in FAULTS:
            mine = [e for e in eps if e.fault == f]
            per_fault[f] = dict(Counter(e.result for e in mine))
        rss = [e.rss_mib for e in eps]
        half = len(rss) // 2
        growth = (rss[-1] - rss[half]) if len(rss) >= 4 else 0.0
        ticks = sum(e.ticks for e in eps)
        seconds = sum(e.duration_s for e in eps)
        overruns = sum(e.overruns for e in eps)
        return {
            "seconds": self.args.seconds,
            "watchdog_ms": self.cfg.watchdog_ms,
            "stale_ms": self.link.stale_ms,
            "miss_budget_ticks": self.link.miss_budget_ticks,
            "load_average": {
                "mean": sum(e.load for e in eps) / len(eps) if eps else 0.0,
                "max": max((e.load for e in eps), default=0.0),
            },
            "episodes": len(eps),
            "ok": all(e.ok for e in eps) and not self.tracebacks and growth <= FLAT_MIB,
            "failed": [asdict(e) for e in eps if not e.ok],
            "per_fault": per_fault,
            "tracebacks": len(self.tracebacks),
            "traceback_text": self.tracebacks[:5],
            "rss_mib": {
                "first": rss[0] if rss else 0.0,
                "at_half": rss[half] if rss else 0.0,
                "last": rss[-1] if rss else 0.0,
                "max": max(rss) if rss else 0.0,
                "growth_second_half": growth,
                "flat": growth <= FLAT_MIB,
            },
            "rate": {
                "ticks": ticks,
                "hz": ticks / seconds if seconds else 0.0,
                "overruns": overruns,
                "overrun_pct": 100.0 * overruns / ticks if ticks else 0.0,
            },
            "link": {
                "misses": sum(e.misses for e in eps),
                "driver_retries": sum(e.driver_retries for e in eps),
                "write_failures": sum(e.write_failures for e in eps),
                "worst_gap_ms": max((e.worst_gap_ms for e in eps), default=0.0),
            },
            # The stalls the budgets must ride through: per episode, the oldest state / frame a
            # tick was given, over the episodes with no fault of that device injected.
            "stalls": stall_figures(eps),
            "episodes_detail": [asdict(e) for e in eps],
        }


def loop_frame_age(ctrl: Any) -> tuple[float, str]:
    """The oldest tactile frame any tick of ``ctrl``'s run read (ms: the tick's clock minus the
    frame's host receive time, what the watchdog compares) and the state it was read in."""
    import numpy as np

    from agpt.control.states import STATE_CODES

    log = ctrl.log
    age_s = log.f64["replay.clock_s"][: log.n] - log.f64["replay.tactile_t_s"][: log.n]
    if not np.isfinite(age_s).any():
        return 0.0, ""
    k = int(np.nanargmax(age_s))
    names = {code: state.value for state, code in STATE_CODES.items()}
    return 1000.0 * float(age_s[k]), names.get(int(log.i64["fsm.state"][k]), "?")


def stall_figures(eps: list[Episode]) -> dict[str, Any]:
    """Percentiles of the per-episode worst ages (ms), from the episodes where the device in
    question had no fault injected (a stalled stream's age is the fault, not a stall)."""
    tactile_clean = [e.max_tactile_age_ms for e in eps if "tactile" not in e.fault]
    gripper_clean = [
        e.max_state_age_ms
        for e in eps
        if e.fault not in ("silence_200ms", "crc_burst", "gripper_vanish", "device_fault")
    ]
    loop_clean = [e.loop_tactile_age_ms for e in eps if "tactile" not in e.fault]
    out: dict[str, Any] = {}
    for name, values in (
        ("tactile_age_ms", tactile_clean),
        ("loop_tactile_age_ms", loop_clean),
        ("state_age_ms", gripper_clean),
    ):
        v = sorted(values)
        out[name] = {
            "episodes": len(v),
            "median": v[len(v) // 2] if v else 0.0,
            "p99": v[min(len(v) - 1, int(0.99 * len(v)))] if v else 0.0,
            "max": v[-1] if v else 0.0,
        }
    worst = max(
        (e for e in eps if "tactile" not in e.fault),
        key=lambda e: e.loop_tactile_age_ms,
        default=None,
    )
    out["loop_tactile_age_ms"]["worst_state"] = worst.loop_tactile_age_state if worst else ""
    return out


def format_report(r: dict[str, Any]) -> str:
    lines = [
        f"soak: {r['episodes']} episodes in {r['seconds']:.0f} s "
        f"(watchdog {r['watchdog_ms']:g} ms, gripper staleness limit {r['stale_ms']:g} ms, "
        f"miss budget {r['miss_budget_ticks']} ticks; "
        f"load average {r['load_average']['mean']:.1f} mean, {r['load_average']['max']:.1f} max): "
        + ("OK" if r["ok"] else "FAILED"),
    ]
    for fault, results in r["per_fault"].items():
        text = ", ".join(f"{n} {res}" for res, n in results.items()) or "not run"
        lines.append(f"  {fault:<15} {text}")
    m, rate, link = r["rss_mib"], r["rate"], r["link"]
    lines.append(
        f"  tracebacks {r['tracebacks']}; memory {m['first']:.0f} -> {m['last']:.0f} MiB "
        f"(second half {m['growth_second_half']:+.1f} MiB: {'flat' if m['flat'] else 'GROWING'})"
    )
    lines.append(
        f"  loop {rate['hz']:.1f} Hz, overruns {rate['overruns']} of {rate['ticks']} ticks "
        f"({rate['overrun_pct']:.2f} %); gripper link: {link['misses']} missed reads, "
        f"{link['driver_retries']} retries, {link['write_failures']} failed writes, worst gap "
        f"{link['worst_gap_ms']:.0f} ms"
    )
    st = r["stalls"]
    ta, sa, la = st["tactile_age_ms"], st["state_age_ms"], st["loop_tactile_age_ms"]
    lines.append(
        f"  worst per episode (no fault on that device): tactile frame {ta['median']:.0f} ms "
        f"median, {ta['p99']:.0f} ms p99, {ta['max']:.0f} ms max; gripper state "
        f"{sa['median']:.0f} / {sa['p99']:.0f} / {sa['max']:.0f} ms"
    )
    lines.append(
        f"  oldest frame a tick read (what the watchdog judges): {la['median']:.0f} ms median, "
        f"{la['p99']:.0f} ms p99, {la['max']:.0f} ms max"
        + (f" (in {la['worst_state']})" if la.get("worst_state") else "")
    )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0] if __doc__ else None)
    p.add_argument("--minutes", type=float, help="how long to soak")
    p.add_argument("--seconds", type=float, default=60.0, help="how long (if no --minutes)")
    p.add_argument("--object", default="wine_bottle")
    p.add_argument("--pour", type=float, default=10.0, help="g/s poured from 0.5 s after lift")
    p.add_argument("--hold-s", type=float, default=0.5, help="held this long before the fault")
    p.add_argument("--episode-s", type=float, default=20.0, help="cap on one episode")
    p.add_argument(
        "--watchdog-ms",
        type=float,
        default=SHARED_BOX_WATCHDOG_MS,
        help="tactile watchdog (default %(default)g ms: the emulator shares this 2-core box with "
        "the controller and other jobs; the shipped 50 ms is for a lab PC, docs/hardware.md §6)",
    )
    p.add_argument(
        "--stale-ms",
        type=float,
        default=SHARED_BOX_STALE_MS,
        help="gripper staleness limit (default %(default)g ms, this box; shipped: 300 ms)",
    )
    p.add_argument(
        "--miss-budget-ticks",
        type=int,
        help="consecutive failed-read ticks before FAULT (default: --stale-ms in ticks)",
    )
    p.add_argument("--json", type=Path, help="write the report here")
    p.add_argument("--quiet", action="store_true", help="no line per episode")
    args = p.parse_args(argv)
    if args.minutes is not None:
        args.seconds = 60.0 * args.minutes
    soak = Soak(args)
    try:
        report = soak.run()
    finally:
        soak.close()
    print(format_report(report))
    for text in report["traceback_text"]:
        print(text, file=sys.stderr)
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(report, indent=2))
        print(f"wrote {args.json}")
    return 0 if report["ok"] else 1


if __name__ == "__main__":
    raise SystemExit(main())

"""How well the teleoperation's sensor suggestions (agpt.demo.suggest) match simulator truth.

    .venv/bin/python tools/make_datasets.py --out /tmp/ds240 --trials 240
    .venv/bin/python tools/watch_report.py /tmp/ds240

Plays every episode of a simulated dataset's ``episodes/`` through ``TactileWatch`` (as
agpt-teleop does, frame by frame) and compares with the truth-derived marks and ``sim.*``
columns: how many ticks after the first touch ``contact`` fires; the two slip statistics on the
ticks of lifted holds where the object slides (truth faster than 1 mm/s) against quiet ones
(under 0.2 mm/s); slips of the holds (truth runs of 4 ticks or more) the watch reports, and the
slip reports with no truth slip near them; drops the watch sees as a lost contact.
"""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

import numpy as np

from agpt.data.reader import read_log
from agpt.demo.labels import runs
from agpt.demo.suggest import N_PAD, TactileWatch
from agpt.hardware.base import TAXEL_COLS, TAXEL_ROWS

#: Row position (mm) of each taxel of a pad, down the rows (as the watch computes it).
ROW_MM = (np.arange(N_PAD) // TAXEL_COLS - (TAXEL_ROWS - 1) / 2.0) * 5.0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("data", type=Path, help="a dataset directory with episodes/ (simulated)")
    args = p.parse_args(argv)
    log = read_log(args.data / "episodes")
    meta = {int(e["episode_index"]): e for e in log.meta["episodes"]}
    w0 = TactileWatch()
    cfg, window = w0.config, round(w0.config.slip_window_s * w0.rate_hz)
    delays: list[int] = []
    stat_slip: list[float] = []
    stat_quiet: list[float] = []
    move_slip: list[float] = []
    move_quiet: list[float] = []
    truth_slips = hits = false_reports = drops = drops_seen = 0
    for e in log.episodes():
        t = log.episode(e)
        counts = np.asarray(t.column("observation.tactile").combine_chunks().flatten().to_numpy())
        counts = counts.reshape(-1, 2 * N_PAD)
        seq = t.column("observation.tactile_seq").to_numpy()
        sent = t.column("action.sent").to_numpy()
        slip_v = np.nan_to_num(t.column("sim.slip_velocity_mm_s").to_numpy())
        dropped = np.nan_to_num(t.column("sim.dropped").to_numpy()) > 0.5
        seg = np.array(t.column("label.segment").to_pylist())
        held = (seg == "hold") | (seg == "adapt")
        watch = TactileWatch()
        events = []
        s_list = []
        for k in range(t.num_rows):
            if sent[k]:
                watch.commanded(k)
            events += watch.update(k, counts[k] if seq[k] >= 0 else None)
            cal = watch.calibration
            if cal is None:
                s_list.append(np.zeros(2 * N_PAD))
                continue
            s_list.append(cal.apply(counts[k].astype(np.float64)))
        events += watch.flush()
        s = np.stack(s_list)
        ds = np.zeros(len(s))
        ds[1:] = np.abs(np.diff(s, axis=0)).max(axis=1) - cfg.slip_ds_rel * s[1:].max(axis=1)
        p0, p1 = s[:, :N_PAD].sum(1), s[:, N_PAD:].sum(1)
        row = ROW_MM
        with np.errstate(invalid="ignore", divide="ignore"):
            c0 = np.where(p0 > cfg.contact_counts, s[:, :N_PAD] @ row / p0, np.nan)
            c1 = np.where(p1 > cfg.contact_counts, s[:, N_PAD:] @ row / p1, np.nan)
        move = np.full(len(s), np.nan)
        if len(s) > window:
            both = np.stack(
                [np.abs(c0[window:] - c0[:-window]), np.abs(c1[window:] - c1[:-window])]
            )
            with warnings.catch_warnings():  # all-NaN columns: no contact there
                warnings.simplefilter("ignore", RuntimeWarning)
                move[window:] = np.nanmax(both, axis=0)
        stat_slip += ds[held & (slip_v > 1.0)].tolist()
        stat_quiet += ds[held & (slip_v < 0.2)].tolist()
        m = move[held & (slip_v > 1.0)]
        move_slip += m[np.isfinite(m)].tolist()
        m = move[held & (slip_v < 0.2)]
        move_quiet += m[np.isfinite(m)].tolist()
        touch = [m["frame"] for m in meta.get(e, {}).get("marks", []) if m["kind"] == "contact"]
        seen = [ev.frame for ev in events if ev.kind == "contact"]
        if touch and seen:
            delays.append(seen[0] - touch[0])
        slips = [ev for ev in events if ev.kind == "slip" and held[ev.frame]]
        truth = [(a, b) for a, b in runs(held & (slip_v > 1.0)) if b - a >= 3]
        truth_slips += len(truth)
        near = window
        for a, b in truth:
            hits += any(
                ev.frame <= b + near and (ev.end_frame or ev.frame) >= a - near for ev in slips
            )
        for ev in slips:
            lo, hi = max(0, ev.frame - near), (ev.end_frame or ev.frame) + near + 1
            false_reports += bool(slip_v[lo:hi].max(initial=0.0) < 1.0)
        if dropped.any():
            drops += 1
            first = int(np.flatnonzero(dropped)[0])
            drops_seen += any(ev.kind == "contact_lost" and ev.frame >= first - 80 for ev in events)

    def pct(v: list[float], q: list[float]) -> str:
        return " / ".join(f"{x:.2f}" for x in np.percentile(v, q)) if v else "-"

    lines = [
        f"{args.data}: {len(log.episodes())} episodes",
        "contact after the first touch (ticks), min / median / 95 % / max: "
        f"{pct(delays, [0, 50, 95, 100])} ({len(delays)} episodes)",
        f"taxel-change statistic (counts; threshold {cfg.slip_ds_counts:g}):",
        f"  held ticks sliding > 1 mm/s ({len(stat_slip)}), median / 90 % / 99 %: "
        + pct(stat_slip, [50, 90, 99]),
        f"  quiet held ticks < 0.2 mm/s ({len(stat_quiet)}), median / 99 % / 99.9 %: "
        + pct(stat_quiet, [50, 99, 99.9]),
        f"centroid move over {cfg.slip_window_s:g} s (mm; threshold {cfg.slip_centroid_mm:g}):",
        f"  sliding, median / 90 % / 99 %: {pct(move_slip, [50, 90, 99])}",
        f"  quiet, median / 99 % / 99.9 %: {pct(move_quiet, [50, 99, 99.9])}",
        f"slips of the holds reported: {hits} of {truth_slips}; "
        f"reports with no truth slip near: {false_reports}",
        f"drops seen as a lost contact: {drops_seen} of {drops} "
        "(a trial's recording ends 0.15 s after its drop)",
    ]
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())

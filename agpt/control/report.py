"""What an episode leaves behind: the run log, a JSON summary and a PNG a person can look at."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import numpy as np

from agpt.control.loop import Controller
from agpt.control.states import STATE_CODES, State
from agpt.control.summary import EpisodeSummary

_STATE_COLOURS = {
    State.IDLE: "#dddddd",
    State.APPROACH: "#c6dbef",
    State.CLOSING: "#9ecae1",
    State.INITIAL_GRASP: "#6baed6",
    State.LIFT: "#bcbddc",
    State.HOLD: "#a1d99b",
    State.ADAPT: "#fdae6b",
    State.RELEASE: "#d9d9d9",
    State.FAULT: "#fb6a4a",
}


def summary_dict(summary: EpisodeSummary) -> dict[str, Any]:
    d = dataclasses.asdict(summary)
    d["transitions"] = [
        {
            "tick": t.tick,
            "t_s": t.t_s,
            "trigger": t.trigger,
            "from": t.source.value,
            "to": t.dest.value,
            "detail": t.detail,
        }
        for t in summary.transitions
    ]
    return d


def write_outputs(
    ctrl: Controller,
    summary: EpisodeSummary,
    out_dir: Path,
    name: str,
    *,
    png: bool = True,
    log_path: Path | None = None,
) -> list[Path]:
    """The run log (unless it was streamed to ``log_path`` already), the summary JSON, the PNG."""
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    if log_path is None:
        from agpt.control.runlog_io import write_run_log

        log_path = write_run_log(ctrl, out_dir / name)
    paths.append(log_path)
    js = out_dir / f"{name}.summary.json"
    js.write_text(json.dumps(summary_dict(summary), indent=2, default=str))
    paths.append(js)
    if png:
        paths.append(plot_episode(ctrl, summary, out_dir / f"{name}.png"))
    return paths


def plot_episode(ctrl: Controller, summary: EpisodeSummary, path: Path) -> Path:
    """Both taxel maps at the heaviest held moment, and opening, force, score, mass over time."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    cols = ctrl.log.columns()
    t = cols["timestamp"]
    states = cols["fsm.state"]
    code_to_state = {v: k for k, v in STATE_CODES.items()}
    has_sim = "sim.mass_g" in cols
    nrows = 4 if has_sim else 3
    fig = plt.figure(figsize=(12, 2.3 * nrows + 1), layout="constrained")
    gs = fig.add_gridspec(nrows, 4)
    axes = [fig.add_subplot(gs[r, :3]) for r in range(nrows)]
    for ax in axes[1:]:
        ax.sharex(axes[0])

    def shade(ax: Any) -> None:
        if not len(t):
            return
        start = 0
        for k in range(1, len(t) + 1):
            if k == len(t) or states[k] != states[start]:
                st = code_to_state[int(states[start])]
                ax.axvspan(
                    t[start], t[min(k, len(t) - 1)], color=_STATE_COLOURS[st], alpha=0.35, lw=0
                )
                start = k

    ax = axes[0]
    shade(ax)
    ax.plot(t, cols["core.margin"], color="k", lw=1, label="stability score − threshold")
    ax.axhline(0.0, color="r", lw=0.8, ls="--")
    lo, hi = np.percentile(cols["core.margin"], [1, 99]) if len(t) else (-1, 1)
    ax.set_ylim(min(lo, -1.0) * 1.2, max(hi, 1.0) * 1.2)
    ax.set_ylabel("score margin")
    handles = [Rectangle((0, 0), 1, 1, color=c, alpha=0.5) for c in _STATE_COLOURS.values()]
    ax.legend(handles, [s.value for s in _STATE_COLOURS], ncol=9, fontsize=7, loc="upper left")
    ax.set_title(f"episode: {summary.outcome}; {summary.adapt_count} adaptations")

    ax = axes[1]
    shade(ax)
    ax.plot(t, cols["observation.opening"], label="measured opening", lw=1.2)
    ax.step(t, cols["action.opening"], where="post", label="commanded opening", lw=1)
    ax.axhline(ctrl.fsm.opening_floor, color="r", lw=0.8, ls=":", label="opening floor")
    ax.set_ylabel("opening (0..1000)")
    ax.legend(fontsize=7, loc="upper right")

    ax = axes[2]
    shade(ax)
    ax.plot(t, cols["observation.force_n"], label="gripper force (N)")
    if has_sim:
        ax.plot(t, cols["sim.normal_force_n.0"], lw=0.8, label="true squeeze pad 0 (N)")
    ax.set_ylabel("force (N)")
    ax.legend(fontsize=7, loc="upper right")

    if has_sim:
        ax = axes[3]
        shade(ax)
        ax.plot(t, cols["sim.mass_g"], label="object mass (g)", color="tab:blue")
        ax.set_ylabel("mass (g)")
        ax2 = ax.twinx()
        ax2.plot(t, cols["sim.slip_mm"], color="tab:red", lw=0.8, label="slip (mm)")
        ax2.set_ylabel("slip (mm)", color="tab:red")
    axes[-1].set_xlabel("time (s)")

    # Taxel maps at the heaviest moment still held (or the last tick).
    held = np.isin(states, [STATE_CODES[State.HOLD], STATE_CODES[State.ADAPT]])
    k = len(t) - 1
    if held.any():
        idx = np.flatnonzero(held)
        k = int(idx[np.argmax(cols["sim.mass_g"][idx])]) if has_sim else int(idx[-1])
    taxels = cols["observation.tactile"][k].reshape(2, 4, 4) if len(t) else np.zeros((2, 4, 4))
    for f in range(2):
        axm = fig.add_subplot(gs[f, 3])
        im = axm.imshow(taxels[f], vmin=0, vmax=4095, cmap="magma")
        axm.set_title(f"finger {f} at t = {t[k]:.2f} s" if len(t) else f"finger {f}", fontsize=9)
        axm.set_xticks([])
        axm.set_yticks([])
        fig.colorbar(im, ax=axm, fraction=0.046, label="counts")
    if nrows > 2:
        axt = fig.add_subplot(gs[2:, 3])
        axt.axis("off")
        axt.text(0, 1, summary.format(), va="top", family="monospace", fontsize=6.5, wrap=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path

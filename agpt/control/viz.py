"""Looking at a run: the episode PNG that ``agpt-controller`` writes (:func:`plot_episode`,
``runs/<run>.png``) and the live view with rerun (:class:`LiveView`, the optional ``viz`` extra).

The PNG, top to bottom: a timeline of the state machine's states and of the disturbances the run
knows of, then the stability score against its threshold, the opening (measured, commanded, the
floor), the grip force and, on the simulator, the object's mass and slip (truth); beside them
both taxel pads at the moment the run held the most, on a colour scale from this run's own
readings, and the summary. Time is in seconds from the run's first tick on both backends.
"""

from __future__ import annotations

import math
import textwrap
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from agpt.control.states import STATE_CODES, State

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from agpt.control.loop import Controller
    from agpt.control.summary import EpisodeSummary
    from agpt.sim.disturbances import Disturbance

STATE_COLOURS: dict[State, str] = {
    State.IDLE: "#dddddd",
    State.APPROACH: "#c6dbef",
    State.CLOSING: "#9ecae1",
    State.INITIAL_GRASP: "#6baed6",
    State.LIFT: "#bcbddc",
    State.HOLD: "#a1d99b",
    State.ADAPT: "#fdae6b",
    State.RELEASE: "#bdbdbd",
    State.FAULT: "#fb6a4a",
}
_DISTURBANCE_COLOURS = ("#01665e", "#8c510a", "#c51b7d", "#4d4d4d", "#2166ac")
#: The states with an object between the pads: the score's axis is sized to these ticks.
_GRASPED = (State.INITIAL_GRASP, State.LIFT, State.HOLD, State.ADAPT)
PNG_DPI = 100
#: The pads' colour scale never spans fewer counts than this (an empty grasp stays dark).
MIN_SCALE_COUNTS = 50.0


def plural(n: int, word: str) -> str:
    """``1 adaptation``, ``2 adaptations``."""
    return f"{n} {word}" if n == 1 else f"{n} {word}s"


@dataclass(frozen=True, slots=True)
class DisturbanceSpan:
    """A disturbance as the PNG marks it: a label and its time span on the run's clock (s)."""

    label: str
    start_s: float
    end_s: float
    kind: str = ""  # "pour", "pull", "press", "vibration", "twist", "shake"


def disturbance_spans(
    disturbances: Sequence[Disturbance], anchor_s: float | None
) -> list[DisturbanceSpan]:
    """The spans of the simulator's disturbances, which start ``start_s`` after ``anchor_s``
    (the first HOLD, when :class:`agpt.control.backend.SimBackend` starts them); none when the
    run never held."""
    from agpt.sim.disturbances import Pour, Push, Shake, Twist, Vibration

    if anchor_s is None:
        return []
    out = []
    for d in disturbances:
        t0, t1 = anchor_s + d.start_s, anchor_s + d.start_s + d.duration_s
        if isinstance(d, Pour):
            out.append(DisturbanceSpan(f"pour {d.rate_g_s:g} g/s", t0, t1, "pour"))
        elif isinstance(d, Push):
            shape = f", {d.profile} {d.rise_s:g} s" if d.profile == "ramp" else f", {d.profile}"
            out.append(DisturbanceSpan(f"{d.kind} {d.force_n:.2f} N{shape}", t0, t1, d.kind))
        elif isinstance(d, Vibration):
            label = f"vibration {d.amplitude_n:g} N at {d.frequency_hz:g} Hz"
            out.append(DisturbanceSpan(label, t0, t1, "vibration"))
        elif isinstance(d, Twist):
            out.append(DisturbanceSpan(f"twist {d.torque_n_m:g} N·m", t0, t1, "twist"))
        elif isinstance(d, Shake):
            label = f"shake {d.amplitude_mm:g} mm at {d.frequency_hz:g} Hz"
            out.append(DisturbanceSpan(label, t0, t1, "shake"))
    return out


def first_hold_s(summary: EpisodeSummary) -> float | None:
    """When the run first entered HOLD (the run's clock), or None."""
    for tr in summary.transitions:
        if tr.dest is State.HOLD:
            return float(tr.t_s)
    return None


def plot_episode(
    ctrl: Controller,
    summary: EpisodeSummary,
    path: Path,
    *,
    disturbances: Sequence[DisturbanceSpan] = (),
) -> Path:
    """The episode PNG of a controller's run (see the module docstring)."""
    return plot_columns(
        ctrl.log.columns(),
        summary,
        path,
        opening_floor=float(ctrl.fsm.opening_floor),
        disturbances=disturbances,
    )


def _segments(states: npt.NDArray[Any]) -> list[tuple[int, int, State]]:
    """Runs of one state: (first index, index after the last, state)."""
    code_to_state = {v: k for k, v in STATE_CODES.items()}
    out: list[tuple[int, int, State]] = []
    if not len(states):
        return out
    edges = np.flatnonzero(np.diff(states)) + 1
    starts = [0, *edges.tolist()]
    ends = [*edges.tolist(), len(states)]
    for a, b in zip(starts, ends, strict=True):
        out.append((a, b, code_to_state[int(states[a])]))
    return out


def _score_limits(
    margin: npt.NDArray[np.float64], grasped: npt.NDArray[np.bool_]
) -> tuple[float, float, float | None, float | None]:
    """Y limits that keep every dip of the grasp inside the axes, and a floor and a ceiling
    (values beyond are drawn at the edge and counted) where a few extreme values, or the
    score's swings with nothing between the pads, would squash the rest."""
    ok = np.isfinite(margin)
    finite = margin[ok & grasped] if (ok & grasped).any() else margin[ok]
    if not len(finite):
        return -1.0, 1.0, None, None
    lo, hi = float(finite.min()), float(finite.max())
    p1, p99 = (float(v) for v in np.percentile(finite, [1, 99]))
    spread = max(p99 - p1, 1.0)
    lo, hi = max(lo, p1 - 3.0 * spread), min(hi, p99 + 3.0 * spread)
    everything = margin[ok]
    floor = lo if float(everything.min()) < lo else None
    ceiling = hi if float(everything.max()) > hi else None
    lo, hi = min(lo, -1.0), max(hi, 1.0)
    pad = 0.06 * (hi - lo)
    return lo - pad, hi + pad, floor, ceiling


def _pad_moment(
    cols: Mapping[str, npt.NDArray[Any]], held: npt.NDArray[np.bool_]
) -> tuple[int, str]:
    """Which tick the pads are shown at, and why: the heaviest mass held (simulator), else the
    firmest held squeeze (the most counts), else the firmest tick of the run."""
    tactile = cols["observation.tactile"]
    if held.any():
        idx = np.flatnonzero(held)
        if "sim.mass_g" in cols and np.isfinite(cols["sim.mass_g"][idx]).any():
            mass = np.nan_to_num(cols["sim.mass_g"][idx], nan=-1.0)
            return int(idx[int(np.argmax(mass))]), "heaviest mass held"
        total = tactile[idx].sum(axis=1)
        return int(idx[int(np.argmax(total))]), "firmest held squeeze"
    return int(np.argmax(tactile.sum(axis=1))), "most counts (never held)"


def plot_columns(
    cols: Mapping[str, npt.NDArray[Any]],
    summary: EpisodeSummary,
    path: Path,
    *,
    opening_floor: float | None = None,
    disturbances: Sequence[DisturbanceSpan] = (),
    title: str | None = None,
) -> Path:
    """The episode PNG from a run log's columns (``TickLog.columns()`` or a read log's), titled
    with the file's stem unless ``title`` says otherwise."""
    fig = episode_figure(
        cols,
        summary,
        opening_floor=opening_floor,
        disturbances=disturbances,
        title=path.stem if title is None else title,
    )
    fig.savefig(path, dpi=PNG_DPI)
    return path


def episode_figure(
    cols: Mapping[str, npt.NDArray[Any]],
    summary: EpisodeSummary,
    *,
    opening_floor: float | None = None,
    disturbances: Sequence[DisturbanceSpan] = (),
    title: str = "episode",
) -> Figure:
    """The episode's figure (a bare matplotlib Figure, no pyplot state).

    ``disturbances`` are on the run's clock (the ``timestamp`` column); a pour is drawn up to
    where the object's water stopped rising when the log has the simulator's ``sim.water_g``.
    """
    from matplotlib.figure import Figure
    from matplotlib.patches import Patch

    stamps = np.asarray(cols["timestamp"], dtype=np.float64)
    n = len(stamps)
    t0 = float(stamps[0]) if n else 0.0
    t = stamps - t0  # the run's own clock: a hardware run logs host monotonic time
    t_end = float(t[-1]) if n > 1 else 1.0  # one tick has no span: a second of axis
    states = np.asarray(cols["fsm.state"])
    segments = _segments(states)
    has_sim = "sim.mass_g" in cols and n > 0 and bool(np.isfinite(cols["sim.mass_g"]).any())
    spans = _clip_spans(disturbances, cols, t0, t_end)

    panels = 4 if has_sim else 3
    fig = Figure(figsize=(13.0, 1.0 + 2.05 * panels), layout="constrained")
    strip_h = 0.28 + 0.16 * len(spans)
    gs = fig.add_gridspec(
        1 + panels, 2, width_ratios=(3.0, 1.1), height_ratios=(strip_h,) + (1.0,) * panels
    )
    strip = fig.add_subplot(gs[0, 0], label="timeline")
    axes = [
        fig.add_subplot(gs[1 + r, 0], sharex=strip, label=name)
        for r, name in enumerate(("score", "opening", "force", "truth")[:panels])
    ]

    drop_s = None if summary.drop_t_s is None else float(summary.drop_t_s) - t0
    if drop_s is not None and not 0.0 <= drop_s <= t_end:
        drop_s = None
    held = np.isin(states, [STATE_CODES[State.HOLD], STATE_CODES[State.ADAPT]])
    if drop_s is not None:
        held &= t < drop_s  # the state machine may hold on to an object already gone
    k_pad, why = _pad_moment(cols, held) if n else (0, "")
    t_pad = float(t[k_pad]) if n else 0.0

    # Timeline: the states, then one lane per disturbance.
    lanes = ["state", *[s.label for s in spans]]
    for a, b, st in segments:
        t_right = float(t[b]) if b < n else t_end
        strip.broken_barh(
            [(float(t[a]), t_right - float(t[a]))],
            (len(lanes) - 1 - 0.4, 0.8),
            color=STATE_COLOURS[st],
            lw=0,
        )
    for i, s in enumerate(spans):
        c = _DISTURBANCE_COLOURS[i % len(_DISTURBANCE_COLOURS)]
        y = len(lanes) - 2 - i
        strip.broken_barh(
            [(s.start_s, s.end_s - s.start_s)],
            (y - 0.3, 0.6),
            facecolor=c,
            alpha=0.35,
            edgecolor=c,
            hatch="//",
            lw=0.8,
        )
    strip.set_yticks(range(len(lanes)), list(reversed(lanes)), fontsize=8)
    strip.set_ylim(-0.6, len(lanes) - 0.4)
    strip.tick_params(axis="x", labelbottom=False, length=0)
    for side in ("top", "right", "left", "bottom"):
        strip.spines[side].set_visible(False)
    top = len(lanes) - 0.5
    strip.plot([t_pad], [top], marker="v", color="k", ms=6, clip_on=False)
    strip.annotate(
        "pads shown",
        (t_pad, top),
        xytext=(5, 0),
        textcoords="offset points",
        fontsize=7,
        va="center",
        annotation_clip=False,
    )
    if drop_s is not None:
        strip.plot([drop_s], [top], marker="X", color="#cb181d", ms=6, clip_on=False)
        strip.annotate(
            "drop",
            (drop_s, top),
            xytext=(-5, 0),
            textcoords="offset points",
            fontsize=7,
            ha="right",
            va="center",
            color="#cb181d",
            annotation_clip=False,
        )
    if not spans:
        strip.text(
            1.0,
            -0.5,
            "disturbances: not known to the controller on hardware"
            if not has_sim
            else "no disturbance",
            transform=strip.get_yaxis_transform(),
            ha="right",
            va="center",
            fontsize=7,
            color="0.4",
        )

    def marks(ax: Any) -> None:
        for a, b, st in segments:
            t_right = float(t[b]) if b < n else t_end
            ax.axvspan(float(t[a]), t_right, color=STATE_COLOURS[st], alpha=0.28, lw=0)
        for i, s in enumerate(spans):
            c = _DISTURBANCE_COLOURS[i % len(_DISTURBANCE_COLOURS)]
            ax.axvline(s.start_s, color=c, lw=0.9, ls=(0, (4, 2)))
            ax.axvline(s.end_s, color=c, lw=0.6, ls=(0, (1, 2)))
        ax.axvline(t_pad, color="0.3", lw=0.6)
        if drop_s is not None:
            ax.axvline(drop_s, color="#cb181d", lw=1.2)

    # 1. stability score against its threshold
    ax = axes[0]
    marks(ax)
    margin = np.asarray(cols["core.margin"], dtype=np.float64)
    grasped = np.isin(states, [STATE_CODES[x] for x in _GRASPED])
    lo, hi, floor, ceiling = _score_limits(margin, grasped)
    shown = np.clip(margin, floor, ceiling) if floor is not None or ceiling is not None else margin
    ax.plot(t, shown, color="k", lw=0.8)
    ax.axhline(0.0, color="#cb181d", lw=0.9, ls="--")
    clipped = []
    if floor is not None:
        cut = margin < floor
        ax.plot(t[cut], np.full(int(cut.sum()), floor), "v", color="#cb181d", ms=3)
        clipped.append(f"{int(cut.sum())} ticks below {floor:.3g}")
    if ceiling is not None:
        cut = margin > ceiling
        ax.plot(t[cut], np.full(int(cut.sum()), ceiling), "^", color="0.3", ms=3)
        clipped.append(f"{int(cut.sum())} above {ceiling:.3g}")
    if clipped:
        ax.set_title(
            "drawn at the edge: " + ", ".join(clipped), loc="right", fontsize=7, color="0.3"
        )
    ax.set_ylim(lo, hi)
    ax.set_ylabel("score − threshold\n(unstable below 0)")

    # 2. opening
    ax = axes[1]
    marks(ax)
    ax.plot(t, cols["observation.opening"], lw=1.2, label="measured")
    ax.step(t, cols["action.opening"], where="post", lw=0.9, label="commanded")
    if opening_floor is not None and opening_floor > 0:
        ax.axhline(opening_floor, color="#cb181d", lw=0.8, ls=":", label="floor")
    ax.set_ylim(-40, 1060)
    ax.set_ylabel("opening (0..1000)")
    ax.legend(fontsize=7, loc="lower left", ncol=3, framealpha=0.85)

    # 3. force
    ax = axes[2]
    marks(ax)
    ax.plot(t, cols["observation.force_n"], lw=1.2, label="gripper force")
    if has_sim and "sim.normal_force_n.0" in cols:
        ax.plot(t, cols["sim.normal_force_n.0"], lw=0.8, label="true squeeze, pad 0")
    ax.set_ylabel("force (N)")
    ax.legend(fontsize=7, loc="upper left", framealpha=0.85)

    # 4. simulator truth: mass and slip
    if has_sim:
        ax = axes[3]
        marks(ax)
        ax.plot(t, cols["sim.mass_g"], color="tab:blue", lw=1.2)
        ax.set_ylabel("object mass (g)", color="tab:blue")
        ax2 = ax.twinx()
        ax2.plot(t, cols["sim.slip_mm"], color="tab:red", lw=0.8)
        ax2.set_ylabel("slip (mm)", color="tab:red")
        ax.set_title(
            "simulator truth (the controller never sees it)", fontsize=8, loc="left", color="0.35"
        )
    for ax in axes[:-1]:
        ax.tick_params(labelbottom=False)
    axes[-1].set_xlabel("time from the run's start (s)")
    strip.set_xlim(0.0, t_end)

    # The state legend beside the timeline, never over a trace.
    present = [st for st in STATE_COLOURS if any(s is st for _, _, s in segments)]
    leg = fig.add_subplot(gs[0, 1], label="states")
    leg.axis("off")
    leg.legend(
        [Patch(color=STATE_COLOURS[s]) for s in present],
        [s.value for s in present],
        ncol=3,
        fontsize=7.5,
        loc="center",
        frameon=False,
        handlelength=1.2,
        columnspacing=1.0,
    )

    # Both pads at the moment marked "pads", on this run's scale.
    taxels = (
        np.asarray(cols["observation.tactile"][k_pad], dtype=np.float64).reshape(2, 4, 4)
        if n
        else np.zeros((2, 4, 4))
    )
    ref = cols["observation.tactile"][held] if held.any() else cols["observation.tactile"]
    vmax = max(float(np.max(ref)) if len(ref) else 0.0, MIN_SCALE_COUNTS)
    column = gs[1:, 1].subgridspec(3, 2, height_ratios=(1.0, 0.07, 0.5 + 1.1 * panels), hspace=0.05)
    pad_axes = [fig.add_subplot(column[0, f], label=f"pad{f}") for f in range(2)]
    im = None
    for f, axm in enumerate(pad_axes):
        im = axm.imshow(taxels[f], vmin=0.0, vmax=vmax, cmap="magma")
        for (r, c), v in np.ndenumerate(taxels[f]):
            colour = "w" if v < 0.6 * vmax else "k"
            axm.text(c, r, f"{v:.0f}", ha="center", va="center", fontsize=6.5, color=colour)
        axm.set_title(f"finger {f}", fontsize=8)
        axm.set_xticks([])
        axm.set_yticks([])
    if im is not None:
        cbar = fig.colorbar(
            im, cax=fig.add_subplot(column[1, :], label="pad scale"), orientation="horizontal"
        )
        cbar.set_label(
            f"taxel counts at t = {t_pad:.2f} s ({why})\nscale: 0 to this run's held maximum",
            fontsize=7.5,
        )
        cbar.ax.tick_params(labelsize=7)

    axt = fig.add_subplot(column[2, :], label="summary")
    axt.axis("off")
    text = "\n".join(
        "\n".join(textwrap.wrap(line, 56, subsequent_indent="  "))
        for line in summary.format().splitlines()
    )
    note = axt.text(
        0.0, 1.0, text, va="top", family="monospace", fontsize=6.5, transform=axt.transAxes
    )
    note.set_in_layout(False)  # the layout sizes the column for the pads, the text fits inside

    fig.suptitle(
        f"{title}: {summary.outcome}, {plural(summary.adapt_count, 'adaptation')}", fontsize=11
    )
    return fig


def _clip_spans(
    spans: Sequence[DisturbanceSpan],
    cols: Mapping[str, npt.NDArray[Any]],
    t0: float,
    t_end: float,
) -> list[DisturbanceSpan]:
    """The spans on the plot's clock (from the run's start), cut to the run; a pour ends where
    the water stopped rising (a full object takes no more) when the log has it."""
    water = cols.get("sim.water_g")
    stamps = np.asarray(cols["timestamp"], dtype=np.float64)
    out = []
    for s in spans:
        a, b = s.start_s - t0, s.end_s - t0
        if s.kind == "pour" and water is not None and len(water):
            rising = np.flatnonzero(np.diff(np.nan_to_num(np.asarray(water, dtype=np.float64))) > 0)
            if len(rising):
                b = min(b, float(stamps[rising[-1] + 1]) - t0)
        a, b = max(a, 0.0), min(b, t_end)
        if b > a and math.isfinite(a) and math.isfinite(b):
            out.append(DisturbanceSpan(s.label, a, b, s.kind))
    return out


class LiveView:
    def __init__(self, app_id: str = "agpt", every_n_ticks: int = 2) -> None:
        try:
            import rerun as rr
        except ImportError as exc:
            raise RuntimeError(
                "--viz needs rerun-sdk: pip install 'agpt[viz]' (or pip install rerun-sdk)"
            ) from exc
        self.rr: Any = rr
        rr.init(app_id, spawn=True)
        self.every = max(1, every_n_ticks)
        # rerun renamed its scalar archetype (Scalar -> Scalars); support both.
        self._scalar = getattr(rr, "Scalars", None) or rr.Scalar

    def _time(self, k: int) -> None:
        rr = self.rr
        if hasattr(rr, "set_time"):
            rr.set_time("tick", sequence=k)
        else:
            rr.set_time_sequence("tick", k)

    def update(self, ctrl: Controller) -> None:
        log = ctrl.log
        k = log.n - 1
        if k < 0 or k % self.every:
            return
        rr = self.rr
        self._time(k)
        taxels = log.tactile[k].reshape(2, 4, 4).astype(np.float32) / 4095.0
        for f in range(2):
            rr.log(f"tactile/finger{f}", rr.Image(taxels[f]))
        f64 = log.f64
        for name in (
            "observation.opening",
            "setpoint.opening",
            "observation.force_n",
            "core.margin",
        ):
            rr.log(f"signals/{name}", self._scalar(float(f64[name][k])))
        rr.log("signals/threshold", self._scalar(0.0))
        rr.log("fsm/state", self._scalar(float(STATE_CODES[ctrl.state])))
        rr.log("fsm/name", rr.TextLog(ctrl.state.value))

    def close(self) -> None:
        pass

"""The episode PNG (agpt.control.viz): time from the run's start, every dip of the score inside
its axes, the pads on the run's own scale, the legend clear of the traces, disturbances marked."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from agpt.control.states import STATE_CODES, State
from agpt.control.summary import EpisodeSummary
from agpt.control.viz import (
    DisturbanceSpan,
    disturbance_spans,
    episode_figure,
    plot_columns,
    plural,
)

pytest.importorskip("matplotlib")

RATE_HZ = 160.0
#: (state, ticks) of a synthetic grasp: hold, adapt, hold, then the place.
PLAN = (
    (State.IDLE, 40),
    (State.APPROACH, 100),
    (State.CLOSING, 50),
    (State.INITIAL_GRASP, 20),
    (State.LIFT, 80),
    (State.HOLD, 200),
    (State.ADAPT, 60),
    (State.HOLD, 200),
    (State.RELEASE, 50),
)
GRASPED = (State.INITIAL_GRASP, State.LIFT, State.HOLD, State.ADAPT)


def _columns(t0_s: float, *, sim: bool = False) -> dict[str, Any]:
    """A run's columns as TickLog.columns() gives them, seeded."""
    rng = np.random.default_rng(7)
    states = np.concatenate([np.full(n, STATE_CODES[s]) for s, n in PLAN])
    n = len(states)
    grasped = np.isin(states, [STATE_CODES[s] for s in GRASPED])
    margin = 4.0 + rng.normal(0.0, 0.5, n)
    adapt = np.flatnonzero(states == STATE_CODES[State.ADAPT])
    margin[adapt[10:20]] = -25.0  # the dip that asks for ADAPT
    release = np.flatnonzero(states == STATE_CODES[State.RELEASE])
    margin[release[5:8]] = 5.0e4  # the score's swing once the pads let go
    tactile = np.zeros((n, 32), dtype=np.uint16)
    tactile[grasped] = rng.integers(300, 900, size=(int(grasped.sum()), 32))
    cols: dict[str, Any] = {
        "timestamp": t0_s + np.arange(n) / RATE_HZ,
        "fsm.state": states,
        "core.margin": margin,
        "observation.opening": np.where(grasped, 650.0, 1000.0),
        "action.opening": np.where(grasped, 640.0, 1000.0),
        "observation.force_n": np.where(grasped, 2.0, 0.0),
        "observation.tactile": tactile,
    }
    if sim:
        water = np.clip((np.arange(n) - 400) * 0.2, 0.0, 60.0)  # full at tick 700
        cols["sim.mass_g"] = 130.0 + water
        cols["sim.water_g"] = water
        cols["sim.slip_mm"] = np.zeros(n)
        cols["sim.normal_force_n.0"] = cols["observation.force_n"]
    return cols


def _summary(adaptations: int = 1) -> EpisodeSummary:
    return EpisodeSummary(
        outcome="placed",
        duration_s=5.0,
        ticks=800,
        transitions=[],
        adapt_count=adaptations,
        fault_reason="",
        max_mass_held_g=None,
        drop_t_s=None,
        unstable_at_limit_s=0.0,
        clamp_counts={},
        timing={},
        overruns=0,
    )


def _axes(fig: Any) -> dict[str, Any]:
    return {ax.get_label(): ax for ax in fig.axes}


def _drawn(fig: Any) -> Any:
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    return canvas.get_renderer()


def test_a_hardware_run_is_plotted_from_its_start() -> None:
    """A hardware log's timestamps are host monotonic time; the x axis starts at the run."""
    cols = _columns(t0_s=81234.5)
    fig = episode_figure(cols, _summary())
    ax = _axes(fig)["score"]
    lo, hi = ax.get_xlim()
    assert lo == 0.0
    assert hi == pytest.approx((len(cols["timestamp"]) - 1) / RATE_HZ)
    assert "from the run's start" in _axes(fig)["force"].get_xlabel()


def test_every_dip_of_the_grasp_is_inside_the_score_axes() -> None:
    cols = _columns(t0_s=0.0)
    fig = episode_figure(cols, _summary())
    ax = _axes(fig)["score"]
    lo, hi = ax.get_ylim()
    grasped = np.isin(cols["fsm.state"], [STATE_CODES[s] for s in GRASPED])
    assert lo < cols["core.margin"][grasped].min() <= -25.0
    assert hi > cols["core.margin"][grasped].max()
    # the release's swing would squash the grasp to a line: drawn at the edge and counted
    assert hi < 100.0
    assert "3 above" in ax.get_title(loc="right")


def test_the_pads_use_this_runs_scale_with_a_colorbar() -> None:
    cols = _columns(t0_s=0.0)
    axes = _axes(episode_figure(cols, _summary()))
    vmin, vmax = axes["pad0"].images[0].get_clim()
    assert vmin == 0.0
    assert vmax == float(cols["observation.tactile"].max()) < 1000.0  # not the ADC's 4095
    assert axes["pad1"].images[0].get_clim() == (vmin, vmax)  # one scale for both pads
    assert "taxel counts" in axes["pad scale"].get_xlabel()


def test_the_state_legend_covers_no_trace_and_stays_in_the_figure() -> None:
    fig = episode_figure(_columns(t0_s=0.0), _summary())
    renderer = _drawn(fig)
    axes = _axes(fig)
    legend = axes["states"].get_legend()
    box = legend.get_window_extent(renderer)
    fig_box = fig.bbox
    assert fig_box.x0 <= box.x0 and box.x1 <= fig_box.x1
    assert fig_box.y0 <= box.y0 and box.y1 <= fig_box.y1
    for name in ("timeline", "score", "opening", "force"):
        assert not box.overlaps(axes[name].get_window_extent(renderer)), name
    assert [t.get_text() for t in legend.get_texts()] == [
        s.value for s in State if s is not State.FAULT
    ]  # only the states the run went through


def test_the_title_counts_in_the_right_number() -> None:
    assert plural(1, "adaptation") == "1 adaptation"
    assert plural(0, "adaptation") == "0 adaptations"
    fig = episode_figure(_columns(t0_s=0.0), _summary(1), title="run")
    assert fig.get_suptitle() == "run: placed, 1 adaptation"
    fig = episode_figure(_columns(t0_s=0.0), _summary(2), title="run")
    assert fig.get_suptitle() == "run: placed, 2 adaptations"


def test_disturbances_are_timed_from_the_first_hold_and_marked() -> None:
    from agpt.sim.disturbances import Pour, Push

    spans = disturbance_spans(
        [
            Pour(start_s=1.0, duration_s=60.0, rate_g_s=25.0),
            Push("pull", start_s=1.0, duration_s=3.0, force_n=2.5, profile="ramp", rise_s=1.0),
        ],
        anchor_s=1.8,
    )
    assert spans == [
        DisturbanceSpan("pour 25 g/s", 2.8, 62.8, "pour"),
        DisturbanceSpan("pull 2.50 N, ramp 1 s", 2.8, 5.8, "pull"),
    ]
    assert disturbance_spans([Pour(1.0, 60.0, 25.0)], anchor_s=None) == []  # never held
    cols = _columns(t0_s=0.0, sim=True)
    axes = _axes(episode_figure(cols, _summary(), disturbances=spans))
    lanes = [t.get_text() for t in axes["timeline"].get_yticklabels()]
    assert lanes == ["pull 2.50 N, ramp 1 s", "pour 25 g/s", "state"]
    # the pour's bar ends where the water stopped rising (the object was full), not at 62.8 s
    bars = axes["timeline"].collections
    pour = next(b for b in bars if b.get_hatch() == "//")
    (x0, _y0), (x1, _y1) = pour.get_paths()[0].get_extents().get_points()
    assert x0 == pytest.approx(2.8)
    assert x1 == pytest.approx(700 / RATE_HZ, abs=1.5 / RATE_HZ)


def test_the_png_is_written(tmp_path: Path) -> None:
    path = plot_columns(_columns(t0_s=0.0, sim=True), _summary(), tmp_path / "run.png")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert 20_000 < path.stat().st_size < 400_000


@pytest.mark.parametrize("ticks", [0, 1])
def test_a_run_of_no_or_one_tick_still_plots(tmp_path: Path, ticks: int) -> None:
    """A run that ended at once (a fault on the first tick) still gets its PNG, without
    matplotlib's warnings about an empty axis."""
    import warnings

    cols = {k: v[:ticks] for k, v in _columns(t0_s=100.0).items()}
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        path = plot_columns(cols, _summary(0), tmp_path / "short.png")
    assert path.stat().st_size > 10_000

"""What one episode came to: the outcome, its transitions, timing, clamps and warnings, from the
run log (:class:`agpt.control.runlog.TickLog`) and the state machine's history."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from agpt.control.fsm import TransitionRecord
from agpt.control.runlog import TIMING_STAGES, TickLog
from agpt.control.states import STATE_CODES, State
from agpt.data.schema import is_slip_out_crush

_HOLDING = frozenset({State.LIFT, State.HOLD, State.ADAPT})
_CARRIED = (State.HOLD, State.ADAPT)


@dataclass
class StageTiming:
    median_us: float
    p99_us: float
    max_us: float


@dataclass
class EpisodeSummary:
    outcome: str  # placed | dropped | crushed | fault | holding | no_load | not_grasped
    duration_s: float
    ticks: int
    transitions: list[TransitionRecord]
    adapt_count: int
    fault_reason: str
    max_mass_held_g: float | None  # simulator truth: heaviest mass held intact (not crushed)
    drop_t_s: float | None
    unstable_at_limit_s: float  # time adapting while unstable with the command at a safety limit
    clamp_counts: dict[str, int]
    timing: dict[str, StageTiming]
    overruns: int
    warnings: list[str] = field(default_factory=list)
    #: Hardware links: what was ridden through (backend.link_stats(); empty on the simulator).
    link: dict[str, Any] = field(default_factory=dict)

    def format(self) -> str:
        lines = [
            f"outcome: {self.outcome}   ({self.ticks} ticks, {self.duration_s:.2f} s)",
            "transitions: "
            + " -> ".join(
                [self.transitions[0].source.value] + [t.dest.value for t in self.transitions]
            )
            if self.transitions
            else "transitions: none",
            f"adaptations: {self.adapt_count}",
        ]
        if self.max_mass_held_g is not None:
            lines.append(f"heaviest mass held: {self.max_mass_held_g:.1f} g (simulator truth)")
        if self.drop_t_s is not None:
            lines.append(f"dropped at t = {self.drop_t_s:.2f} s")
        if self.fault_reason:
            lines.append(f"fault: {self.fault_reason}")
        if self.unstable_at_limit_s > 0:
            lines.append(
                f"unstable at the safety limit for {self.unstable_at_limit_s:.2f} s "
                "(the policy asked for more than the floor / force cap allow)"
            )
        lines.append("clamps: " + ", ".join(f"{k} {v}" for k, v in self.clamp_counts.items()))
        compute = self.timing.get("compute")
        if compute:
            lines.append(
                f"per-tick compute: median {compute.median_us:.1f} µs, p99 {compute.p99_us:.1f} µs"
                f" (features {self.timing['features'].median_us:.1f}, core "
                f"{self.timing['core'].median_us:.1f}, fsm {self.timing['fsm'].median_us:.1f}, "
                f"safety {self.timing['safety'].median_us:.1f}); overruns: {self.overruns}"
            )
        gl = self.link.get("gripper")
        if gl:
            lines.append(
                f"gripper link: {gl['misses']} missed reads ({gl['max_miss_run_ticks']} ticks in "
                f"a row at most), {gl['driver_retries']} retries, {gl['write_failures']} failed "
                f"writes retried, worst gap {gl['worst_gap_ms']:.0f} ms"
            )
        lines.extend(f"warning: {w}" for w in self.warnings)
        return "\n".join(lines)


def first_flag_index(log: TickLog, column: str) -> int | None:
    """The tick a latched 0/1 log column was first raised (None: never, or no such column)."""
    if column not in log.f64:
        return None
    raised = np.flatnonzero(log.f64[column][: log.n] > 0.5)
    return int(raised[0]) if raised.size else None


def first_flag_t_s(log: TickLog, column: str) -> float | None:
    """When a latched 0/1 log column was first raised (None: never, or no such column)."""
    k = first_flag_index(log, column)
    return None if k is None else float(log.f64["timestamp"][k])


#: The carried-load cue (the pads' centroid shift down the rows, LoadCue), averaged over
#: :data:`LOAD_SEEN_WINDOW_S`, this far or more while held counts as the object's weight having
#: come on (the lifted wine bottle and tea can shift 0.06-0.09 mm).
LOAD_SEEN_SHIFT_MM = 0.05
#: Why an average: on an object that never left the table the cue's level sits anywhere in
#: about +-0.05 mm (where the pads landed) and its tick-to-tick peaks reach the threshold; a
#: weight that came on stays.
LOAD_SEEN_WINDOW_S = 0.5


def load_seen(log: TickLog, period_s: float) -> tuple[bool | None, float]:
    """Did the held object's weight come on? None: not a question here (the arm was moved,
    so the lift is known; or the load cue was not logged); else whether the load shift's
    :data:`LOAD_SEEN_WINDOW_S` average reached :data:`LOAD_SEEN_SHIFT_MM` while held, and the
    largest average (mm)."""
    n = log.n
    if n == 0 or bool(log.i64["arm.moving"][:n].any()):
        return None, 0.0
    shift = log.f64["load.shift_mm"][:n]
    held = np.isin(log.i64["fsm.state"][:n], [STATE_CODES[s] for s in _CARRIED])
    values = shift[held & np.isfinite(shift)]
    if values.size == 0:
        return None, 0.0
    width = max(1, min(values.size, round(LOAD_SEEN_WINDOW_S / period_s)))
    top = float(np.convolve(values, np.full(width, 1.0 / width), mode="valid").max())
    return top >= LOAD_SEEN_SHIFT_MM, top


def summarize(
    log: TickLog,
    history: list[TransitionRecord],
    state: State,
    *,
    adapt_count: int,
    fault_reason: str,
    max_mass_held_g: float | None,
    unstable_at_limit_s: float,
    clamp_counts: dict[str, int],
    placeholder_models: bool,
    period_s: float,
    backend_overruns: int,
    link: dict[str, Any],
) -> EpisodeSummary:
    """The episode from its log and the state machine's history (``state``: where it ended)."""
    hist = history
    triggers = [h.trigger for h in hist]
    # Simulator truth (latched flags): the first time each was raised, None = never.
    drop_t = first_flag_t_s(log, "sim.dropped")
    k_crush = first_flag_index(log, "sim.crushed")
    unstable_t = first_flag_t_s(log, "sim.unstable")
    sim_dropped = drop_t is not None
    # As the evaluation reads it: a crush flag just before the drop, on an object already
    # sliding out, is the slip-out spike.
    sim_crushed = k_crush is not None
    if k_crush is not None and "sim.slip_mm" in log.f64:
        t_s, slip_mm = log.f64["timestamp"][: log.n], log.f64["sim.slip_mm"][: log.n]
        sim_crushed = not is_slip_out_crush(t_s, slip_mm, k_crush, drop_t)
    if sim_crushed:
        outcome = "crushed"  # simulator truth: the squeeze exceeded the object's crush force
    elif "lose" in triggers or "grounded" in triggers or sim_dropped:
        # "grounded": the tactile shear cue saw the object slide down onto a support with the
        # pads still on it. Simulator truth also counts a slide beyond the drop distance that
        # neither tactile guard saw (a warning below says so).
        outcome = "dropped"
    elif state is State.FAULT:
        outcome = "fault"
    elif "released" in triggers:
        outcome = "placed"
    elif state in _HOLDING:
        outcome = "holding"
    else:
        outcome = "not_grasped"
    seen, top_shift_mm = load_seen(log, period_s)
    if outcome in ("holding", "placed") and seen is False:
        # Nothing moved the arm (no arm link), and the pads never felt the weight: the lab's
        # arm program may never have lifted the object. Not "holding".
        outcome = "no_load"
    timing: dict[str, StageTiming] = {}
    for stage in (*TIMING_STAGES, "compute"):
        v = log.f64[f"timing.{stage}_us"][: log.n]
        if v.size:
            timing[stage] = StageTiming(
                float(np.median(v)), float(np.percentile(v, 99)), float(v.max())
            )
    warnings = []
    if unstable_t is not None:
        warnings.append(
            f"simulator: MuJoCo reset an unstable state at t = {unstable_t:.2f} s; the log "
            "after it is not physics"
        )
    grounded = [h for h in hist if h.trigger == "grounded"]
    if grounded:
        warnings.append(
            f"at t = {grounded[0].t_s:.2f} s the pads stopped carrying the object (tactile "
            "shear reversed while lifted): it slid down onto a support with the pads still "
            "on it; counted as dropped"
        )
    elif drop_t is not None and "lose" not in triggers:
        warnings.append(
            f"simulator truth: the object slid out of the grasp at t = {drop_t:.2f} s (slip "
            "beyond the drop distance) but no tactile guard saw it (the pads still touch "
            f"it; the state machine ended in {state.value}): on hardware this "
            "would have been reported as held"
        )
    if seen is False:
        warnings.append(
            "no arm link and the pads never felt the object's weight come on (load shift's "
            f"{LOAD_SEEN_WINDOW_S:g} s average at most {top_shift_mm:.3f} mm, below "
            f"{LOAD_SEEN_SHIFT_MM:g} mm): the object was "
            "not lifted, or is too light for the pads to show its weight"
        )
    if placeholder_models:
        warnings.append("ran on PLACEHOLDER (untrained) models: behaviour is not meaningful")
    return EpisodeSummary(
        outcome=outcome,
        duration_s=float(log.f64["timestamp"][log.n - 1] - log.f64["timestamp"][0])
        if log.n
        else 0.0,
        ticks=log.n,
        transitions=list(hist),
        adapt_count=adapt_count,
        fault_reason=fault_reason,
        max_mass_held_g=max_mass_held_g,
        drop_t_s=drop_t,
        unstable_at_limit_s=unstable_at_limit_s,
        clamp_counts=clamp_counts,
        timing=timing,
        overruns=backend_overruns
        + int(np.count_nonzero(log.f64["timing.compute_us"][: log.n] > period_s * 1e6)),
        warnings=warnings,
        link=link,
    )

"""Numbers from one run's :class:`~agpt.eval.spec.Series` (all from the simulator truth).

* **held** -- the heaviest true mass (object + water) while the controller holds the object
  (LIFT/HOLD/ADAPT, or the expert's lift/hold), both pads touch it, it is off the table (the
  pads carry it, not the table), it has not dropped and has
  not been crushed (a thin wall squeezed past its limit load, the object's ``crush_force_n``,
  latches ``crushed``: a dented pill box is not "held"). ``held_any_g`` ignores crushing. A crush
  flagged less than ``CRUSH_AT_DROP_S`` before a drop while the object already slides out is
  the slip-out transient (the pads snap in as the object leaves) and is not counted
  (``crush_at_drop`` records it; ``agpt.data.schema.is_slip_out_crush``).
* **grip force relative to the minimum** -- the minimum per-pad normal force that carries the
  load is ``load / (2 mu)`` (Coulomb, two pads; ``load`` = the tangential force the pads carry,
  weight, pulls and inertia included). ``mean_force_ratio`` = mean normal force / mean minimum
  over the window; ``peak_force_ratio`` = peak normal / peak minimum. 1.0 is the least any
  controller could squeeze; gentleness is a ratio close to 1 (below 1 the object slips). The
  window counts every tick the object is gripped and not dropped, crushed or not.
* **slip** -- the object's displacement relative to the fingers (truth), from the disturbance
  onset to the end of the run (at most the 15 mm drop threshold when it dropped).
* **reaction time** -- from the disturbance onset to the first tightening command: the opening
  command turned down, or the force set-point raised by ``REACTION_FORCE_RISE`` (on the force
  channel only the latter: the opening command there just follows the fingers).
* **slip reaction** -- from the first slip after the onset (the object has moved
  ``SLIP_ONSET_MM`` in the fingers, truth) to the first tightening command after it: what
  Johansson & Westling's 74 ms measures (people's grip answers a slip, not the load's first
  rise). None when the object never slipped that far.
* **initial grasp** -- the grip over the first 0.5 s of the first hold over the minimum that
  holds the object then, and whether it slipped (> 1 mm) or fell by then.
* **excess force** -- mean (grip − minimum) over the window, N; **recovery** -- a run that
  entered ADAPT was held in HOLD again afterwards.
* **near-drop** -- a run counted as held whose object slid more than ``NEAR_DROP_MM`` in the
  fingers (from the onset in the suite, from the first hold in the pour): held by luck, not by
  the grip.
* **load class** (suite) -- the case's peak load over the physical limit ``2 mu F_cap``: below
  ``KNIFE_EDGE`` of it a run is *within* (the no-drop, no-crush criterion), from there to 1.0
  *knife-edge* (holding it asks to know the crush force within a few per cent; reported apart),
  above 1.0 *above* (no controller holds it).
* **cycle-peak need** (vibration and shake cases) -- the minimum ``load / 2 mu`` at its peak in
  each cycle of the disturbance, held over that cycle: a grip cannot follow a 8 or 25 Hz load,
  so the ratio ``cycle_peak_force_ratio`` charges it only for the peak it must hold.
  ``need_force_ratio`` is that ratio on the periodic cases and ``mean_force_ratio`` elsewhere.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from agpt.data.schema import is_slip_out_crush
from agpt.eval.spec import LOST_TICKS

if TYPE_CHECKING:
    from agpt.eval.spec import RunSpec, Series

_EPS = 1e-9


#: Runs whose peak load is below this fraction of the physical limit are *within* it.
KNIFE_EDGE = 0.9
#: A held run whose object slid more than this in the fingers is a near-drop (the drop latch
#: is at 15 mm).
NEAR_DROP_MM = 5.0


def load_class(fraction: float) -> str:
    """``"within"`` (below ``KNIFE_EDGE`` of the limit), ``"knife_edge"`` (up to the limit) or
    ``"above"``."""
    if fraction < KNIFE_EDGE:
        return "within"
    return "knife_edge" if fraction <= 1.0 + 1e-9 else "above"


def _r(x: float | None, nd: int = 4) -> float | None:
    return None if x is None or not np.isfinite(x) else round(float(x), nd)


def drop_index(s: Series) -> int | None:
    """First tick of the drop: the simulator's latch, or the start of ``LOST_TICKS`` ticks
    without contact once the object was held, or back on the table once lifted (it slid out
    onto the table, which the simulator counts as a put-down rather than a drop)."""
    sim = np.flatnonzero(s.dropped)
    k_sim = int(sim[0]) if sim.size else None
    k_lost = _run_start(s.holding, ~s.contact)
    # Back on the table once lifted: it slid down (a put-down the protocol never asks for).
    k_table = _run_start(s.holding & s.contact & ~s.on_table, s.on_table)
    ks = [k for k in (k_sim, k_lost, k_table) if k is not None]
    return min(ks) if ks else None


def _run_start(arm: np.ndarray, cond: np.ndarray) -> int | None:
    """Start of the first run of ``LOST_TICKS`` ticks of ``cond`` after ``arm`` first holds."""
    first = np.flatnonzero(arm)
    if not first.size:
        return None
    k0 = int(first[0])
    run = 0
    for i, v in enumerate(cond[k0:].tolist()):
        run = run + 1 if v else 0
        if run >= LOST_TICKS:
            return k0 + i - LOST_TICKS + 1
    return None


def _from_tick(n: int, k: int | None) -> np.ndarray:
    """[n] booleans, True from tick ``k`` on (all False for None): a latched event's mask."""
    out = np.zeros(n, dtype=bool)
    if k is not None:
        out[k:] = True
    return out


def dropped_mask(s: Series) -> np.ndarray:
    return _from_tick(s.t_s.size, drop_index(s))


def crush_index(s: Series) -> int | None:
    """First tick of a crush that counts: not the slip-out transient, a flag within
    ``CRUSH_AT_DROP_S`` before the drop on an object already sliding out (the pad springs snap
    in as it leaves, a force spike, not a squeeze; ``agpt.data.schema.is_slip_out_crush``)."""
    idx = np.flatnonzero(s.crushed)
    if not idx.size:
        return None
    k = int(idx[0])
    kd = drop_index(s)
    if is_slip_out_crush(s.t_s, s.slip_mm, k, None if kd is None else float(s.t_s[kd])):
        return None
    return k


def crushed_mask(s: Series) -> np.ndarray:
    return _from_tick(s.t_s.size, crush_index(s))


def gripped_mask(s: Series) -> np.ndarray:
    """Held, crushed or not (the force ratios include the over-squeeze that crushed it)."""
    out: np.ndarray = s.holding & s.contact & ~s.on_table & ~dropped_mask(s)
    return out


def held_mask(s: Series) -> np.ndarray:
    out: np.ndarray = s.holding & s.contact & ~s.on_table & ~dropped_mask(s) & ~crushed_mask(s)
    return out


def _first_t(s: Series, mask: np.ndarray) -> float | None:
    idx = np.flatnonzero(mask)
    return float(s.t_s[idx[0]]) if idx.size else None


#: A force set-point counts as tightened once it is this much above its value at the onset (and
#: at least one device unit): a force-channel grip changes its set-point every tick by a little.
REACTION_FORCE_RISE = 0.05


def reaction_s(s: Series, onset_s: float, end_s: float) -> float | None:
    """Onset to the first tightening command at or after it: the opening command turned down,
    or the force set-point raised by ``REACTION_FORCE_RISE`` (None: none before ``end_s``)."""
    after = np.flatnonzero(s.t_s >= onset_s)
    if not after.size:
        return None
    k0 = int(after[0])
    kb = k0 - 1 if k0 > 0 else k0
    # On the force channel the opening command only follows the fingers: judge the force.
    tighter = np.zeros(s.t_s.size - k0, dtype=bool)
    if not (s.force_channel and s.command_force is not None):
        tighter = s.command[k0:] < s.command[kb]
    if s.command_force is not None:
        f0 = s.command_force[kb]
        tighter |= s.command_force[k0:] >= max(f0 * (1.0 + REACTION_FORCE_RISE), f0 + 1.0)
    changed = np.flatnonzero(tighter & (s.t_s[k0:] <= end_s))
    if not changed.size:
        return None
    return float(s.t_s[k0 + int(changed[0])] - onset_s)


#: The object has slipped once it moved this far in the fingers (truth) since the onset.
SLIP_ONSET_MM = 0.1


def slip_reaction_s(s: Series, onset_s: float, end_s: float) -> float | None:
    """The first slip after ``onset_s`` to the first tightening command after it (None: no slip
    of ``SLIP_ONSET_MM``, or no tightening before ``end_s``)."""
    after = np.flatnonzero(s.t_s >= onset_s)
    if not after.size:
        return None
    k0 = int(after[0])
    moved = np.flatnonzero(s.slip_mm[k0:] - s.slip_mm[k0] >= SLIP_ONSET_MM)
    if not moved.size:
        return None
    t_slip = float(s.t_s[k0 + int(moved[0])])
    # A step taken on the very tick the slip began counts: judge from the tick before it.
    prev = float(s.t_s[max(k0 + int(moved[0]) - 1, 0)])
    r = reaction_s(s, prev, end_s)
    return None if r is None else max(r - (t_slip - prev), 0.0)


def force_ratios(
    s: Series, mask: np.ndarray, friction: float
) -> tuple[float | None, float | None, float | None, float | None]:
    """(mean ratio, peak ratio, mean normal N, peak normal N) over ``mask``."""
    if not mask.any():
        return None, None, None, None
    normal = s.normal_n[mask]
    need = s.load_n[mask] / (2.0 * friction)
    mean_need, peak_need = float(need.mean()), float(need.max())
    mean_ratio = float(normal.mean()) / mean_need if mean_need > _EPS else None
    peak_ratio = float(normal.max()) / peak_need if peak_need > _EPS else None
    return mean_ratio, peak_ratio, float(normal.mean()), float(normal.max())


def cycle_peak_need_n(
    s: Series, mask: np.ndarray, friction: float, onset_s: float, period_hz: float
) -> np.ndarray:
    """Per tick of ``mask``: the minimum grip (load / 2 mu) at its peak over the disturbance
    cycle the tick is in (cycles of ``1 / period_hz`` from ``onset_s``)."""
    need = s.load_n[mask] / (2.0 * friction)
    cycle = np.floor((s.t_s[mask] - onset_s) * period_hz).astype(np.int64)
    out: np.ndarray = need.copy()
    for c in np.unique(cycle).tolist():
        sel = cycle == c
        out[sel] = need[sel].max()
    return out


def slip_since_mm(s: Series, k0: int) -> float:
    """How far the object slid in the fingers from tick ``k0`` to the drop (or the end)."""
    kd = drop_index(s)
    k1 = kd + 1 if kd is not None else s.slip_mm.size
    if k1 <= k0:
        return 0.0
    return max(0.0, float(s.slip_mm[k0:k1].max() - s.slip_mm[k0]))


def _common(s: Series) -> dict[str, Any]:
    held = held_mask(s)
    gone = dropped_mask(s)
    any_held = s.holding & s.contact & ~s.on_table & ~gone
    dropped = bool(gone.any())
    k_crush = crush_index(s)
    crushed = k_crush is not None
    if s.t_hold_s is None:
        outcome = "not_grasped"
    elif dropped:
        outcome = "dropped"
    elif crushed:
        outcome = "crushed"
    else:
        outcome = "held"
    return {
        "outcome": outcome,
        "grasped": s.t_hold_s is not None,
        "dropped": dropped,
        "crushed": crushed,
        "held_g": round(float(s.mass_g[held].max()), 2) if held.any() else 0.0,
        "held_any_g": round(float(s.mass_g[any_held].max()), 2) if any_held.any() else 0.0,
        "drop_t_s": _r(_first_t(s, gone), 3),
        "crush_t_s": _r(float(s.t_s[k_crush]) if k_crush is not None else None, 3),
        "crush_at_drop": bool(s.crushed.any()) and k_crush is None,
        "t_hold_s": _r(s.t_hold_s, 3),
        **adapt_recovery(s),
    }


def adapt_recovery(s: Series) -> dict[str, bool]:
    """Did the run enter ADAPT, and did it come back to HOLD (a held, not adapting tick after
    its last adapting one) before the run ended?"""
    k = np.flatnonzero(s.adapting)
    if not k.size:
        return {"entered_adapt": False, "recovered": False}
    after = (s.holding & ~s.adapting & ~dropped_mask(s))[k[-1] + 1 :]
    return {"entered_adapt": True, "recovered": bool(after.any())}


#: The initial grasp is judged over this long from the first hold (before any disturbance).
INITIAL_WINDOW_S = 0.5
#: The suite's "after" window: the run's last half second, the disturbance over.
AFTER_WINDOW_S = 0.5
#: Slip at the lift: the object moved this far in the fingers by the first hold.
LIFT_SLIP_MM = 1.0


def initial_grasp(s: Series, friction: float) -> dict[str, Any]:
    """The initial grasp as the first hold shows it: grip over the minimum that holds the
    object as it is then (empty, before the pour), and whether it slipped or fell at the lift."""
    if s.t_hold_s is None:
        return {"initial_force_ratio": None, "lift_slipped": True}
    w = (s.t_s >= s.t_hold_s) & (s.t_s < s.t_hold_s + INITIAL_WINDOW_S) & gripped_mask(s)
    ratio, _, _, _ = force_ratios(s, w, friction)
    k = int(np.searchsorted(s.t_s, s.t_hold_s))
    slipped = bool(s.slip_mm[: k + 1].max(initial=0.0) > LIFT_SLIP_MM) or bool(
        dropped_mask(s)[: k + 1].any()
    )
    return {"initial_force_ratio": _r(ratio, 3), "lift_slipped": slipped}


def excess_force_n(s: Series, mask: np.ndarray, friction: float) -> float | None:
    """Mean grip force above the minimum needed (load / 2 mu) over ``mask``, N."""
    if not mask.any():
        return None
    need = s.load_n[mask] / (2.0 * friction)
    return float((s.normal_n[mask] - need).mean())


def pour_metrics(s: Series, spec: RunSpec) -> dict[str, Any]:
    """Table I numbers: heaviest mass held, drop / full, grip force during the pour."""
    out = _common(s)
    obj = spec.obj
    full = bool(((s.water_g >= obj.capacity_g - 1e-6) & held_mask(s)).any())
    out["full"] = full
    if s.t_hold_s is None:
        out.update(mean_force_ratio=None, peak_force_ratio=None, mean_force_n=None)
        out.update(peak_force_n=None, reaction_s=None, water_at_drop_g=None, excess_force_n=None)
        out.update(initial_force_ratio=None, lift_slipped=True)
        out.update(slip_mm=None, near_drop=False, need_force_ratio=None)
        return out
    onset = s.t_hold_s + spec.window_s[0]
    window = (s.t_s >= onset) & gripped_mask(s)
    mean_r, peak_r, mean_n, peak_n = force_ratios(s, window, obj.friction)
    drop_idx = np.flatnonzero(dropped_mask(s))
    slip = slip_since_mm(s, int(np.searchsorted(s.t_s, s.t_hold_s)))
    out.update(initial_grasp(s, obj.friction))
    out.update(
        slip_mm=round(slip, 3),
        near_drop=bool(not out["dropped"] and slip > NEAR_DROP_MM),
        need_force_ratio=_r(mean_r, 3),
    )
    out.update(
        excess_force_n=_r(excess_force_n(s, window, obj.friction), 3),
        mean_force_ratio=_r(mean_r, 3),
        peak_force_ratio=_r(peak_r, 3),
        mean_force_n=_r(mean_n, 3),
        peak_force_n=_r(peak_n, 3),
        reaction_s=_r(reaction_s(s, onset, float(s.t_s[-1])), 4),
        water_at_drop_g=round(float(s.water_g[drop_idx[0]]), 2) if drop_idx.size else None,
    )
    return out


def suite_metrics(s: Series, spec: RunSpec) -> dict[str, Any]:
    """Disturbance-suite numbers over the disturbance window."""
    out = _common(s)
    out["success"] = bool(out["grasped"] and not out["dropped"])
    if s.t_hold_s is None:
        out["dropped_before_onset"] = False
        out.update(slip_mm=None, mean_force_ratio=None, peak_force_ratio=None)
        out.update(after_force_ratio=None)
        out.update(mean_force_n=None, peak_force_n=None, reaction_s=None, excess_force_n=None)
        out.update(slip_reaction_s=None, near_drop=False)
        out.update(cycle_peak_force_ratio=None, need_force_ratio=None)
        return out
    onset = s.t_hold_s + spec.window_s[0]
    end = s.t_hold_s + spec.window_s[1]
    k_on = np.flatnonzero(s.t_s >= onset)
    slip = slip_since_mm(s, int(k_on[0])) if k_on.size else 0.0
    kd = drop_index(s)
    out["dropped_before_onset"] = kd is not None and float(s.t_s[kd]) < onset
    window = (s.t_s >= onset) & (s.t_s < end) & gripped_mask(s)
    mean_r, peak_r, mean_n, peak_n = force_ratios(s, window, spec.obj.friction)
    cycle_r = None
    if spec.period_hz > 0.0 and window.any():
        env = cycle_peak_need_n(s, window, spec.obj.friction, onset, spec.period_hz)
        cycle_r = float(s.normal_n[window].mean()) / float(env.mean()) if env.mean() > 0 else None
    # Where the grip settles once the disturbance is over: the last AFTER_WINDOW_S of the run.
    after = (s.t_s >= end + spec.settle_s - AFTER_WINDOW_S) & gripped_mask(s)
    out.update(
        after_force_ratio=_r(force_ratios(s, after, spec.obj.friction)[0], 3),
        excess_force_n=_r(excess_force_n(s, window, spec.obj.friction), 3),
        slip_mm=round(max(0.0, slip), 3),
        near_drop=bool(out["success"] and slip > NEAR_DROP_MM),
        cycle_peak_force_ratio=_r(cycle_r, 3),
        need_force_ratio=_r(cycle_r if cycle_r is not None else mean_r, 3),
        mean_force_ratio=_r(mean_r, 3),
        peak_force_ratio=_r(peak_r, 3),
        mean_force_n=_r(mean_n, 3),
        peak_force_n=_r(peak_n, 3),
        reaction_s=_r(reaction_s(s, onset, end + spec.settle_s), 4),
        slip_reaction_s=_r(slip_reaction_s(s, onset, end + spec.settle_s), 4),
    )
    return out

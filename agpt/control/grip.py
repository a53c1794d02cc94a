"""Grip-force law for HOLD and ADAPT on the gripper's force channel (docs/controller.md, "Grip").

A person holding a cup that is being filled keeps the grip force in proportion to the load
force, a little above the slip ratio, and adds a step of grip within about 70 ms of a slip
(Johansson & Westling 1984, 1987). This law does that with nothing but the sensors:

* **Load from tactile shear.** The object's weight drags the pad skin down, so the pads' pressure
  centroids move down the rows (``load_shift_mm``, filtered, relative to its place before the
  lift). That shift grows with the load force while the object is still stuck.
* **Grip in proportion to load.** At the first hold the grip force the initial grasp set and the
  shift it carries give a grip/load ratio; from then on the force set-point is that ratio times
  the shift, never below the first hold's force. The learned initial grasp sets the margin, the
  ratio keeps it as water flows in.
* **Slip reaction.** Each time the stability estimator calls the grasp unstable (debounced: the
  state machine enters ADAPT, or a new unstable run starts while adapting) the ratio and the
  floor rise by ``slip_boost``.
* **Crush from what the sensors show, one rule for every object.** A thin wall softens before it
  dents, so the opening given up per newton grows as the force nears the limit load. The law
  measures that compliance along the way, in steps of ``knee_step_n``; the first step in the
  hold is the reference, and a step ``knee_ratio`` times as compliant (and at least
  ``knee_min_units`` of travel) is the knee: the force is capped where it was found. A rigid
  object never shows it, so its cap is the gripper's own.

The force set-point is sent with an opening a little inside the measured one, so the motor
presses with the set force (the position servo saturates at the force limit) and the force
resolution (0.02 N per unit on the simulated gripper) replaces the opening's (0.5-0.7 N per unit on
glass). No object fact reaches the law: the width only places the fingers.

Real-time: :meth:`GripLaw.update` runs every tick and allocates nothing.
"""

from __future__ import annotations

from agpt.control.config import ControllerConfig
from agpt.hardware.base import UNITS_MAX


class GripLaw:
    """Force set-point for HOLD and ADAPT; the loop calls :meth:`update` every tick."""

    def __init__(self, cfg: ControllerConfig, max_force_n: float) -> None:
        self.cfg = cfg
        self.max_force_n = float(max_force_n)
        self.reset()

    def reset(self) -> None:
        self.active = False
        self.force_n = 0.0  # the set-point (N), rate-limited towards max(level, ratio x shift)
        self.level_n = 0.0  # the hold level: eased down when quiet, stepped up by a slip
        self.floor_n = 0.0  # the level never eases below this
        self.ratio_n_per_mm = 0.0  # grip force per mm of load shift
        self.ratio_floor_n_per_mm = 0.0  # ... eased no lower than this
        self.coupled = False  # the first hold has fixed the ratio
        self.cap_n = self.max_force_n  # the knee, once found
        self.knee_found = False
        self.slips = 0
        self._anchor_opening = -1.0
        self._anchor_force_n = 0.0
        self._ref_units_per_n = -1.0  # reference compliance (median of the first steps)
        self._first = [0.0, 0.0, 0.0]
        self._n_first = 0
        self._soft_steps = 0
        self._quiet_ticks = 0
        self._may_relax = True  # until the first slip
        self._adapt_entry_n = 0.0
        self.trend_n_s = 0.0  # the load's growth as successive slips showed it (N/s)
        self._last_slip_t_s: float | None = None
        self._last_slip_n = 0.0
        self._relax_after = self.cfg.ticks(self.cfg.relax_after_s)

    def start(self, force_n: float) -> None:
        """Real-time. The lift: the initial grasp's force plus ``lift_boost`` (people's grip
        leads the load while lifting and eases once it is held; Johansson & Westling 1984),
        no load coupling yet."""
        self.active = True
        f = min(max(force_n * (1.0 + self.cfg.lift_boost), self.cfg.grip_min_n), self.cap_n)
        self.level_n = self.floor_n = self.force_n = f
        self.ratio_n_per_mm = self.ratio_floor_n_per_mm = 0.0

    def couple(self, force_n: float, shift_mm: float) -> None:
        """Real-time. The first hold: the present grip and load shift fix the grip/load ratio;
        the level may ease down to ``relax_floor`` of it."""
        c = self.cfg
        self.coupled = True
        self.level_n = min(max(self.level_n, force_n, c.grip_min_n), self.cap_n)
        self.ratio_n_per_mm = self.level_n / max(shift_mm, c.load_shift_min_mm)
        self.floor_n = max(c.relax_floor * self.level_n, c.grip_min_n)
        self.ratio_floor_n_per_mm = c.relax_floor * self.ratio_n_per_mm

    def slip(self, force_n: float, shift_mm: float, t_s: float = 0.0) -> None:
        """Real-time. A debounced instability: a step of grip at once (the catch-up people make
        about 70 ms after a slip), and the slip calibrates what the load needs: the grip/load
        ratio becomes the new level over the present shift, and the level does not ease below
        ``slip_boost`` over the force that slipped."""
        c = self.cfg
        slipped = max(force_n, c.grip_min_n)
        self.level_n = min(max(self.force_n, slipped) * (1.0 + c.slip_boost), self.cap_n)
        self.force_n = min(max(self.force_n, self.level_n), self.cap_n, c.grip_max_n)
        # A slip only ever raises what the load is known to need.
        self.floor_n = max(self.floor_n, min(slipped * (1.0 + c.slip_boost), self.cap_n))
        self.ratio_n_per_mm = max(
            self.ratio_n_per_mm, self.level_n / max(shift_mm, c.load_shift_min_mm)
        )
        self.ratio_floor_n_per_mm = max(
            self.ratio_floor_n_per_mm,
            slipped * (1.0 + c.slip_boost) / max(shift_mm, c.load_shift_min_mm),
        )
        # Two slips at a rising force a few seconds apart: the load is growing (water flowing
        # in) at about that rate; the level follows the trend from now on (see update()).
        if self._last_slip_t_s is not None and 0.0 < t_s - self._last_slip_t_s <= c.trend_window_s:
            rate = (slipped - self._last_slip_n) / (t_s - self._last_slip_t_s)
            self.trend_n_s = max(self.trend_n_s, rate * (1.0 + c.slip_boost)) if rate > 0 else 0.0
        self._last_slip_t_s, self._last_slip_n = t_s, slipped
        self.slips += 1
        self._quiet_ticks = 0
        # The slip showed what the load needs: no more easing (while water flows in, easing
        # and slipping would take turns until the object goes).
        self._may_relax = False

    def enter_adapt(self) -> None:
        """Real-time. ADAPT begins: its rise is bounded from the level it starts at."""
        self._adapt_entry_n = max(self.level_n, self.cfg.grip_min_n)

    def tighten(self) -> None:
        """Real-time. ADAPT while still unstable: the level keeps rising (``adapt_gain`` per
        second, relative), the paper's "adapt until stable" on the force channel, up to
        ``adapt_rise_max`` times the level ADAPT began at (an estimator that calls a
        firm grasp unstable must not drive the grip to the cap)."""
        c = self.cfg
        top = min(self.cap_n, c.adapt_rise_max * self._adapt_entry_n)
        if self.level_n < top:
            self.level_n = min(self.level_n * (1.0 + c.adapt_gain * c.period_s), top)

    def follow(self, target_n: float) -> None:
        """Real-time. ADAPT with a policy that decides the grip (``dforce_n``): the level goes
        up to the grip the policy asks for (easing is HOLD's business, once stable)."""
        self.level_n = min(max(self.level_n, target_n, self.floor_n), self.cap_n)

    def update(
        self, opening: float, force_n: float, shift_mm: float, *, relax: bool = False
    ) -> float:
        """Real-time. Observe the measured opening, force and load shift; the new set-point (N).
        ``relax``: the grasp is stable; after ``relax_after_s`` of it the level eases towards
        the least force that holds (``relax_rate`` per second, never below the floor)."""
        c = self.cfg
        self._watch_knee(opening, force_n)
        self._quiet_ticks = self._quiet_ticks + 1 if relax and self._may_relax else 0
        if self._quiet_ticks > self._relax_after:
            # Ease the level and the grip/load ratio together, so that a steady load eases too.
            ease = 1.0 - c.relax_rate * c.period_s
            self.level_n = max(self.level_n * ease, self.floor_n)
            self.ratio_n_per_mm = max(self.ratio_n_per_mm * ease, self.ratio_floor_n_per_mm)
        if self.trend_n_s > 0.0:
            self.level_n += self.trend_n_s * c.period_s
            # A trend fades once no slip has renewed it for trend_window_s.
            self.trend_n_s *= 1.0 - c.period_s / c.trend_window_s
        self.level_n = min(self.level_n, self.cap_n)
        want = min(max(self.level_n, self.ratio_n_per_mm * shift_mm), self.cap_n, c.grip_max_n)
        # Rate-limited: a slipping object throws the centroid about, and a wall's knee can only
        # be seen on a force that rises no faster than the compliance can be measured.
        up, down = c.grip_rise_n_s * c.period_s, c.grip_fall_n_s * c.period_s
        if want > self.force_n:
            self.force_n = min(want, self.force_n + up)
        else:
            self.force_n = max(want, self.force_n - down)
        return self.force_n

    def force_units(self) -> int:
        """Real-time. The set-point in device units (rounded up: the firmer side)."""
        return self.force_units_at(self.force_n)

    def force_units_at(self, force_n: float) -> int:
        """Real-time. A force in device units, rounded up (the firmer side), 1..1000."""
        # A force read back from the device is a whole number of units: do not round a value
        # that is one (up to float noise, e.g. a float32 log) up to the next.
        u = force_n / self.max_force_n * UNITS_MAX - 1e-3
        return int(min(UNITS_MAX, max(1, -int(-u // 1))))

    def _watch_knee(self, opening: float, force_n: float) -> None:
        """Real-time. Compliance over each new force step above the highest force seen so far:
        the wall is elastic up to its limit load, so the opening at a force is the same on the
        way up and down, and the highest point is a clean anchor whatever the force does in
        between (it wavers with the load estimate). The reference is the median of the first
        three steps (one measured while the fingers still moved, or across a slip's step, is
        off either way); the knee is ``knee_steps`` steps in a row ``knee_ratio`` times as
        compliant."""
        c = self.cfg
        if self._anchor_opening < 0.0:
            if force_n < c.knee_start_n:
                return  # still the touch: the fingers' own motion, not the wall's give
            self._anchor_opening, self._anchor_force_n = opening, force_n
            return
        df = force_n - self._anchor_force_n
        if df < c.knee_step_n:
            return
        travel = self._anchor_opening - opening  # opening given up over the step (units)
        units_per_n = max(travel, 0.0) / df
        self._anchor_opening, self._anchor_force_n = opening, force_n
        if self._n_first < 3:
            self._first[self._n_first] = units_per_n
            self._n_first += 1
            if self._n_first == 3:
                a, b, m = self._first
                self._ref_units_per_n = max(a + b + m - min(a, b, m) - max(a, b, m), 1e-3)
            return
        soft = travel >= c.knee_min_units and units_per_n >= c.knee_ratio * self._ref_units_per_n
        self._soft_steps = self._soft_steps + 1 if soft else 0
        if not self.knee_found and self._soft_steps >= c.knee_steps:
            self.knee_found = True
            self.cap_n = force_n
            self.floor_n = min(self.floor_n, self.cap_n)
            self.level_n = min(self.level_n, self.cap_n)

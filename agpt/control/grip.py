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
* **Slip reaction.** Each slip (the skin's slip statistic, computed by the loop, or the
  stability estimator's debounced call) steps the level, the ratio and the floor up by
  ``slip_boost`` at once; a violent slip adds a transient that fades once the skin is still.
* **Crush from what the sensors show, one rule for every object.** A thin wall softens before it
  dents: its force against squeeze bends over to the limit load. The law fits a parabola through
  the (squeeze, force) points it sees on the way up, and caps the force at ``knee_margin`` of
  the parabola's vertex once the bend is clear. A rigid object's curve stays straight, so its
  cap is the gripper's own.

The force set-point is sent with an opening a little inside the measured one, so the motor
presses with the set force (the position servo saturates at the force limit) and the force
resolution (0.02 N per unit on the simulated gripper) replaces the opening's (0.5-0.7 N per unit on
glass). No object fact reaches the law: the width only places the fingers.

Real-time: :meth:`GripLaw.update` runs every tick and allocates nothing.
"""

from __future__ import annotations

import math

from agpt.control.config import ControllerConfig
from agpt.hardware.base import UNITS_MAX
from agpt.profiles import EG2_SIM, PAD_4X4, PadProfile


class GripLaw:
    """Force set-point for HOLD and ADAPT; the loop calls :meth:`update` every tick."""

    def __init__(
        self,
        cfg: ControllerConfig,
        max_force_n: float,
        stroke_mm: float = EG2_SIM.stroke_mm,
        pad: PadProfile = PAD_4X4,
    ) -> None:
        """``max_force_n`` and ``stroke_mm``: the gripper's; ``pad``: the skins' stiffness."""
        self.cfg = cfg
        self.max_force_n = float(max_force_n)
        # The skins' own squeeze per newton, in opening units: what of the fingers' travel is
        # not the wall's (a device fact, like the stroke).
        self.skin_units_per_n = UNITS_MAX / (stroke_mm * pad.skin_stiffness_n_per_mm)
        # Least-squares sums of the limit-load fit (zeroed by restart_fit, made once).
        self._sx = [0.0, 0.0, 0.0, 0.0, 0.0]
        self._sxf = [0.0, 0.0, 0.0]
        self._before_slip = [0.0] * 7
        self.reset()

    def reset(self) -> None:
        self.active = False
        self.force_n = 0.0  # the set-point (N), rate-limited towards max(level, ratio x shift)
        self.level_n = 0.0  # the hold level: eased down when quiet, stepped up by a slip
        self.floor_n = 0.0  # the level never eases below this
        self.ratio_n_per_mm = 0.0  # grip force per mm of load shift
        self._steady_load_n = 0.0  # the load coupling's force while the skin was still
        self.ratio_floor_n_per_mm = 0.0  # ... eased no lower than this
        self.coupled = False  # the first hold has fixed the ratio
        self.cap_n = self.max_force_n  # the knee, once found
        self.knee_found = False
        self.slips = 0
        self.restart_fit()
        self._x_max = 0.0  # the most squeeze seen past the first point, over the whole grasp
        # The last slip's undo record (unload()): level, floor, trend, ratio, ratio floor,
        # sensed load, transient; made once, filled by slip().
        self._undo = False
        self._before_slip_relax = True
        self.limit_n = float("inf")  # the estimated limit load (the fit's vertex)
        self._proven_n = 0.0  # the highest force the wall has carried so far
        self._knee_hold = 0  # ticks the knee watch waits out after a slip
        self._quiet_ticks = 0
        self._may_relax = True  # until the first slip
        #: The grip the sensors have shown the load needs: the first hold, the load coupling,
        #: the skin's slips. The estimator alone may raise the grip only adapt_rise_max over it.
        self._sensed_n = 0.0
        self.trend_n_s = 0.0  # the load's growth as successive slips showed it (N/s)
        self.transient_n = 0.0  # a violent slip's extra grip, fading once the skin is still
        self._last_slip_t_s: float | None = None
        self._last_slip_n = 0.0
        self._relax_after = self.cfg.ticks(self.cfg.relax_after_s)
        self.probing = False  # the lift's probe for the least force is on
        self.probe_slip_n = 0.0  # the force the probe's slip came at (0: none yet)
        #: The set-point is coming down at grip_fall_n_s towards a lower target: the sensors show
        #: less load than the grip holds for (a pull or a press has ended).
        self.easing = False

    def restart_fit(self) -> None:
        """Real-time. Forget the limit-load fit's points (not the cap they gave): a new grasp,
        or the wall loaded again from an eased grip along a curve of its own."""
        self._anchor_opening = -1.0  # the opening at the first point (x = 0)
        self._last_point_n = 0.0  # the force of the last point taken
        # Least-squares sums for F = c0 + c1 x + c2 x^2 over the points (x = squeeze, units).
        for k in range(5):
            self._sx[k] = 0.0  # sum x^0..x^4
        for k in range(3):
            self._sxf[k] = 0.0  # sum x^0..x^2 times F
        self._sff = 0.0  # sum F^2
        self._n_points = 0
        self._f_min_n = 0.0
        self._fit_x_max = 0.0  # the squeeze the fit's points span

    def start(self, force_n: float) -> None:
        """Real-time. The lift. With ``lift_probe_rate`` > 0 the grip starts from the force the
        initial grasp reached and eases (that fraction per second) while the load comes onto
        the pads, until the skin shows the first slip: that force is what the object needs,
        and the grip settles ``probe_margin`` above it (:meth:`slip`). People lift the same
        way: the grip rises with the load from a light touch, a little above the slip ratio
        (Johansson & Westling 1984). Without the probe: the initial grasp's force plus
        ``lift_boost``. No load coupling yet."""
        c = self.cfg
        self.active = True
        self._undo = False  # an unloading undoes a slip of the hold, not what came before it
        # The fit starts again on the force channel: in the initial grasp the fingers close
        # under position control and the force lags the squeeze, so those points bend the
        # curve less than the wall does and the vertex lands well above the limit load
        # (docs/controller.md, "Crush"). The cap they gave stays until new points refine it.
        self.restart_fit()
        self.probing = c.lift_probe_rate > 0.0
        boost = 0.0 if self.probing else c.lift_boost
        f = min(max(force_n * (1.0 + boost), c.grip_min_n), self.cap_n)
        self.level_n = self.floor_n = self.force_n = f
        self._sensed_n = f
        if self.probing:
            self.floor_n = c.grip_min_n
        self.ratio_n_per_mm = self.ratio_floor_n_per_mm = 0.0

    def couple(self, force_n: float, shift_mm: float) -> None:
        """Real-time. The first hold: the present grip and load shift fix the grip/load ratio;
        the level may ease down to ``relax_floor`` of it. While the probe is on, the level is
        the probe's (the force reading lags the easing set-point)."""
        c = self.cfg
        self.coupled = True
        self._undo = False
        held = self.level_n if self.probing else max(self.level_n, force_n)
        self.level_n = min(max(held, c.grip_min_n), self.cap_n)
        self.ratio_n_per_mm = self.level_n / max(shift_mm, c.load_shift_min_mm)
        relaxed = c.relax_floor * self.level_n
        self.floor_n = c.grip_min_n if self.probing else max(relaxed, c.grip_min_n)
        self.ratio_floor_n_per_mm = c.relax_floor * self.ratio_n_per_mm
        self._sensed_n = self.level_n

    def stop_probe(self) -> None:
        """Real-time. The probe ends where it is (ADAPT, or the floor reached): what the grip
        holds now is the least it has been shown to hold."""
        if self.probing:
            self.probing = False
            self.floor_n = max(self.floor_n, min(self.level_n, self.cap_n))

    def slip(
        self,
        force_n: float,
        shift_mm: float,
        t_s: float = 0.0,
        severity: float = 1.0,
        continuing: bool = False,
    ) -> None:
        """Real-time. A slip: a step of grip at once (the catch-up people make about 70 ms
        after a slip), and the slip calibrates what the load needs: the grip/load ratio becomes
        the new level over the present shift, and the level does not ease below ``slip_boost``
        over the force that slipped. ``severity`` > 1 (a violent slip: a tug, an impulse) adds
        ``(severity - 1) x slip_boost`` more as a transient that fades over
        ``transient_tau_s`` once the skin is still: the load that tore the grip is passing, the
        steady load needs only the ordinary step. ``continuing``: the same slip still shaking
        the skin after the step; only the transient may grow."""
        c = self.cfg
        if self.probing:
            # The probe's slip: the force that slipped is what the object needs now; settle
            # probe_margin above it (a slow ease finds the slip ratio, not a disturbance's
            # peak, so the ordinary step's margin is not needed).
            self.probing = False
            slipped = max(force_n, c.grip_min_n)
            self.probe_slip_n = slipped
            self.level_n = self.floor_n = min(slipped * (1.0 + c.probe_margin), self.cap_n)
            self.ratio_n_per_mm = self.level_n / max(shift_mm, c.load_shift_min_mm)
            self.ratio_floor_n_per_mm = self.ratio_n_per_mm
            self._jump(self.level_n)
            self._slip_seen(t_s, slipped)
            return
        if continuing:
            self._knee_hold = c.ticks(c.slip_blank_s)
            base = self.level_n / (1.0 + c.slip_boost)
            self.transient_n = max(self.transient_n, max(severity - 1.0, 0.0) * c.slip_boost * base)
            self._jump(self.level_n + self.transient_n)
            return
        # What the law held before this slip, should it turn out to be an unloading (unload()).
        b = self._before_slip
        b[0], b[1], b[2] = self.level_n, self.floor_n, self.trend_n_s
        b[3], b[4], b[5] = self.ratio_n_per_mm, self.ratio_floor_n_per_mm, self._sensed_n
        b[6] = self.transient_n
        self._before_slip_relax = self._may_relax
        self._undo = True
        slipped = self._step(force_n, severity, self.cap_n)
        self.ratio_n_per_mm = max(
            self.ratio_n_per_mm, self.level_n / max(shift_mm, c.load_shift_min_mm)
        )
        self.ratio_floor_n_per_mm = max(
            self.ratio_floor_n_per_mm,
            slipped * (1.0 + c.slip_boost) / max(shift_mm, c.load_shift_min_mm),
        )
        # Two slips at a rising force a few seconds apart: the load is growing (water flowing
        # in) at about that rate; the level follows the trend from now on (see update()).
        if (
            self._last_slip_t_s is not None
            and c.trend_min_s <= t_s - self._last_slip_t_s <= c.trend_window_s
        ):
            rate = (slipped - self._last_slip_n) / (t_s - self._last_slip_t_s)
            self.trend_n_s = max(self.trend_n_s, rate * (1.0 + c.slip_boost)) if rate > 0 else 0.0
        self._sensed_n = max(self._sensed_n, self.level_n)
        self._slip_seen(t_s, slipped)

    def unload(self) -> bool:
        """Real-time. The last slip was the load leaving (the skin's pattern springs back when a
        pull ends, which the slip statistic cannot tell from a slip): what it changed is undone
        (with ADAPT's rise on it), and the grip may ease again as it could before. Its time
        still counts as the last slip's. False when there is nothing to undo: the last slip was
        the probe's, or something else has changed the law since (the first hold's coupling,
        an estimator step, or the slip was kept: :meth:`keep_slip`)."""
        if not self._undo:
            return False
        b = self._before_slip
        self.level_n, self.floor_n = min(b[0], self.cap_n), min(b[1], self.cap_n)
        self.trend_n_s = b[2]
        self.ratio_n_per_mm, self.ratio_floor_n_per_mm, self._sensed_n = b[3], b[4], b[5]
        self.transient_n = b[6]
        self._may_relax = self._before_slip_relax
        self._undo = False
        return True

    def keep_slip(self) -> None:
        """Real-time. The last slip stands (the skin is still and the load is there)."""
        self._undo = False

    def estimator_slip(self, force_n: float, shift_mm: float, t_s: float = 0.0) -> None:
        """Real-time. A debounced instability the skin did not show: the step of a slip, but
        never past ``adapt_rise_max`` times the grip the sensors have shown the load needs (the
        first hold, the load coupling, the skin's slips). The step shows nothing of the load:
        the grip/load ratio, the trend and what the sensors have shown stay as they were, so
        an estimator that calls a shaken or firm grasp unstable run after run cannot ratchet
        the grip up entry by entry. During the lift probe it is the probe's slip."""
        c = self.cfg
        if self.probing:
            self.slip(force_n, shift_mm, t_s)
            return
        self._undo = False  # a step of its own: the last skin slip's undo would erase it
        ceiling = min(self.cap_n, c.adapt_rise_max * max(self._sensed_n, c.grip_min_n))
        if self.level_n >= ceiling:
            return
        self._slip_seen(t_s, self._step(force_n, 1.0, ceiling))

    def _step(self, force_n: float, severity: float, top_n: float) -> float:
        """Real-time. A slip's step of grip, the level at most ``top_n``; the floor rises to
        ``slip_boost`` over the force that slipped (at most ``top_n`` too). Returns that force."""
        c = self.cfg
        slipped = max(force_n, c.grip_min_n)
        # The step builds on the steady grip: a transient still on from an earlier tug is not
        # what the load needs.
        base = max(self.force_n - self.transient_n, slipped)
        self.level_n = min(base * (1.0 + c.slip_boost), top_n)
        extra = max(severity - 1.0, 0.0) * c.slip_boost * base
        self.transient_n = max(self.transient_n, extra)
        self._jump(self.level_n + self.transient_n)
        # A slip only ever raises what the load is known to need.
        self.floor_n = max(self.floor_n, min(slipped * (1.0 + c.slip_boost), top_n))
        return slipped

    def _slip_seen(self, t_s: float, slipped_n: float) -> None:
        """Real-time. What every slip leaves behind, the probe's too."""
        self._last_slip_t_s, self._last_slip_n = t_s, slipped_n
        self.slips += 1
        self._quiet_ticks = 0
        # The object moves in the fingers while it slips: the opening's change over the next
        # moments is no wall compliance: the knee watch waits it out.
        self._knee_hold = self.cfg.ticks(self.cfg.slip_blank_s)
        # The slip showed what the load needs: no more easing (while water flows in, easing
        # and slipping would take turns until the object goes).
        self._may_relax = False

    def wall_gives(self) -> bool:
        """Real-time. The wall has shown ``knee_min_units`` of its own squeeze: a thin wall,
        whose limit load the fit must see before the grip gets there."""
        return self._x_max >= self.cfg.knee_min_units

    def _jump(self, want_n: float) -> None:
        """Real-time. Raise the set-point at once towards ``want_n``. On a wall whose squeeze
        shows (a compliant object), only up to the highest force it has already carried: the
        rest comes at the rate limit, so that the limit-load fit sees the curve bend before the
        grip gets there (a 35 % step on a paperboard can is past its limit load)."""
        c = self.cfg
        want = min(want_n, self.cap_n, c.grip_max_n)
        if self.wall_gives():
            want = min(want, max(self.force_n, self._proven_n))
        self.force_n = max(self.force_n, want)

    def enter_adapt(self) -> None:
        """Real-time. ADAPT begins: the probe ends where it is."""
        self.stop_probe()

    def tighten(self) -> None:
        """Real-time. ADAPT while still unstable: the level keeps rising (``adapt_gain`` per
        second, relative), the paper's "adapt until stable" on the force channel, up to
        ``adapt_rise_max`` times the grip the sensors have shown the load needs (an estimator
        that calls a firm grasp unstable must not drive the grip to the cap, nor ratchet it up
        over successive ADAPTs)."""
        c = self.cfg
        top = min(self.cap_n, c.adapt_rise_max * max(self._sensed_n, c.grip_min_n))
        if self.level_n < top:
            self.level_n = min(self.level_n * (1.0 + c.adapt_gain * c.period_s), top)

    def follow(self, target_n: float) -> None:
        """Real-time. ADAPT with a policy that decides the grip (``dforce_n``): the level goes
        up to the grip the policy asks for (easing is HOLD's business, once stable)."""
        self.level_n = min(max(self.level_n, target_n, self.floor_n), self.cap_n)

    def update(
        self,
        opening: float,
        force_n: float,
        shift_mm: float,
        *,
        relax: bool = False,
        still: bool = True,
    ) -> float:
        """Real-time. Observe the measured opening, force and load shift; the new set-point (N).
        ``relax``: the grasp is stable; after ``relax_after_s`` of it the level eases towards
        the least force that holds (``relax_rate`` per second, never below the floor).
        ``still``: the skin shows no slip this tick; a violent slip's transient fades."""
        c = self.cfg
        self._watch_knee(opening, force_n)
        if self.probing:
            # The set-point itself eases (the level leads it by one tick), so the slip comes at
            # a force the gripper was asked for, not at one the level ran ahead to.
            ease = 1.0 - c.lift_probe_rate * c.period_s
            self.level_n = max(self.force_n * ease, c.grip_min_n)
            self.ratio_n_per_mm *= ease
            if self.force_n <= c.grip_min_n:
                self.stop_probe()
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
        if still:
            self.transient_n *= 1.0 - c.period_s / c.transient_tau_s
        load_n = self.ratio_n_per_mm * shift_mm
        if (still and self._knee_hold == 0) or not self.wall_gives():
            self._steady_load_n = load_n
        else:
            # On a wall that gives, while the object slides and for slip_blank_s after, the
            # pads' centroids move with it: that shift is no load, and followed at the rate
            # limit it had pressed a paperboard can close to its limit load. (On a rigid
            # object following it costs only grip, and in a tug part of it is the tug.)
            load_n = min(load_n, self._steady_load_n)
        if load_n > self._sensed_n and self.coupled:
            self._sensed_n = load_n  # the load coupling: what the skin's drag shows
        want = min(
            max(self.level_n + self.transient_n, load_n),
            self.cap_n,
            c.grip_max_n,
        )
        # Rate-limited: a slipping object throws the centroid about, and a wall's knee can only
        # be seen on a force that rises no faster than the compliance can be measured.
        up, down = c.grip_rise_n_s * c.period_s, c.grip_fall_n_s * c.period_s
        if still and self.wall_gives() and self.force_n >= self._proven_n:
            up = min(up, c.wall_rise_n_s * c.period_s)
        self.easing = want < self.force_n - down
        if want > self.force_n:
            self.force_n = min(want, self.force_n + up)
        else:
            self.force_n = max(want, self.force_n - down)
        return self.force_n

    def observe_wall(self, opening: float, force_n: float, setpoint_n: float) -> None:
        """Real-time. Only the limit-load fit: watch the wall's force-squeeze curve at the
        measured ``opening`` and ``force_n`` while another decides the set-point
        (``setpoint_n``, N): the learned grip's crush cap (agpt.control.shell.GripShell)."""
        self.force_n = setpoint_n
        self._watch_knee(opening, force_n)

    @property
    def proven_n(self) -> float:
        """The highest force the wall has carried at the set-point's asking."""
        return self._proven_n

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
        """Real-time. The wall's limit load from its force-squeeze curve. Near a smooth maximum
        every curve is a parabola (F = P - a (x_p - x)^2, the stiffness falls to zero there:
        the idea of Southwell's plot for buckling loads), so a least-squares parabola through
        the points (squeeze x, force F) taken on the way up has its vertex at the limit load
        ``limit_n``. A point is taken each time the force passes the last one by
        ``knee_step_n``, from ``knee_start_n`` up; the fit counts once it has
        ``knee_min_points`` points over ``knee_min_span_n`` and ``knee_min_units`` of squeeze,
        its bend stands ``knee_min_t``
        standard errors out of the scatter and the vertex lies within ``knee_reach`` times the
        present force; the force is then capped at ``knee_margin`` of the vertex, refined with
        every point. A rigid object's curve stays straight: no cap."""
        c = self.cfg
        # Carried at the law's own asking: neither a slip's jolt (the pads chatter while the
        # object slides) nor the touch's overshoot in the initial grasp counts.
        self._proven_n = max(self._proven_n, min(force_n, self.force_n))
        if self._knee_hold > 0:
            self._knee_hold -= 1
            return
        if force_n < c.knee_start_n:
            return  # still the touch: the fingers' own motion, not the wall's give
        if self._anchor_opening < 0.0:
            self._anchor_opening = opening
            self._f_min_n = force_n
        elif force_n < self._last_point_n + c.knee_step_n:
            return
        self._last_point_n = force_n
        # The wall's squeeze: the fingers' travel less the skins' (in series, linear). On a
        # rigid object nothing is left; on a thin wall the skins straighten the curve
        # (the fit's vertex high without this).
        x = self._anchor_opening - opening - (force_n - self._f_min_n) * self.skin_units_per_n
        if x < 0.0:
            return  # the fingers opened: no new squeeze
        sx, sxf = self._sx, self._sxf
        p = 1.0
        for k in range(5):
            sx[k] += p
            if k < 3:
                sxf[k] += p * force_n
            p *= x
        self._sff += force_n * force_n
        self._n_points += 1
        self._x_max = max(self._x_max, x)
        self._fit_x_max = max(self._fit_x_max, x)
        if (
            self._n_points < c.knee_min_points
            or force_n - self._f_min_n < c.knee_min_span_n
            or self._fit_x_max < c.knee_min_units
        ):
            return  # too few points, or too little squeeze to see a bend in whole units
        # Normal equations (3x3, symmetric) by Cramer's rule.
        a0, a1, a2, a3, a4 = sx
        b0, b1, b2 = sxf
        det = a0 * (a2 * a4 - a3 * a3) - a1 * (a1 * a4 - a3 * a2) + a2 * (a1 * a3 - a2 * a2)
        if abs(det) < 1e-9:
            return
        c0 = (b0 * (a2 * a4 - a3 * a3) - a1 * (b1 * a4 - a3 * b2) + a2 * (b1 * a3 - a2 * b2)) / det
        c1 = (a0 * (b1 * a4 - b2 * a3) - b0 * (a1 * a4 - a3 * a2) + a2 * (a1 * b2 - b1 * a2)) / det
        c2 = (a0 * (a2 * b2 - a3 * b1) - a1 * (a1 * b2 - a2 * b1) + b0 * (a1 * a3 - a2 * a2)) / det
        if c2 >= 0.0 or c1 <= 0.0:
            return  # straight (rigid) or stiffening: no limit in sight
        # The bend must stand out of the scatter (the opening is read in whole units): the
        # curvature's t statistic, from the residuals and the normal matrix's inverse.
        n = self._n_points
        rss = max(self._sff - (c0 * b0 + c1 * b1 + c2 * b2), 0.0)
        var_c2 = rss / (n - 3) * (a0 * a2 - a1 * a1) / det if n > 3 else math.inf
        if c2 * c2 < c.knee_min_t**2 * max(var_c2, 1e-18):
            return
        limit = c0 - c1 * c1 / (4.0 * c2)
        if limit > c.knee_reach * force_n:
            return  # too far beyond the data to trust the parabola
        # Each new point refines the estimate and the cap follows it; an estimate below the
        # force the wall already carries holds the force where it is (never above an earlier
        # cap: a force creeping up by steps must not carry the cap with it).
        self.limit_n = limit
        room = c.knee_margin * limit
        cap = room if room >= force_n else min(self.cap_n, force_n)
        self.cap_n = min(cap, self.max_force_n)
        self.knee_found = True
        self.floor_n = min(self.floor_n, self.cap_n)
        self.level_n = min(self.level_n, self.cap_n)

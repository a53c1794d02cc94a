"""The learned grip's safety shell (grip_mode "policy"; docs/controller.md, "Learned grip").

The adaptation policy decides the grip-force set-point from the lift to the release, as a
multiple of the **anchor**: the force at which the skin showed the object start to go while
the lift eased the grip (the probe), or the floor where the probe reached it first. A
multiple, so that one policy serves a 5 g cup and a 160 g jar, whose frictions it cannot see.
The anchor's force and the load cue then are the policy's last two inputs (``anchor_n``,
``anchor_shift_mm``). What stays hand-written is that measurement and what a safety engineer
insists on, and nothing else:

* **the probe** (the lift): from the initial grasp's force the set-point eases by
  ``policy_probe_rate`` per second until the skin's slip statistic passes
  :data:`PROBE_SLIP_FRACTION` of the grip law's ``slip_stat`` (a creep), the probe's floor
  (:data:`PROBE_FLOOR_FRACTION` of the hold's) is reached, or the lift ends; the force read
  then is the anchor. At the slip the set-point steps ``probe_margin`` over that force at once
  (and to no less than the hold's floor): in the simulator an object eased past its slip ratio
  loses the pads' contact a few ticks after the skin's first sign, sooner than a confirmed ask
  could rise. No demonstration can give an unseen object's friction, and the skin shows it
  only when the object goes: the grip it needs differs 2x over the catalog's frictions
  (0.30-0.60). ``policy_probe_rate`` 0: no probe, the anchor is the initial grasp's force;
* **the grip floor** ``grip_min_n``: the set-point never asks for less (a zero would open the
  fingers' force loop on a held object);
* **the force cap** ``grip_max_n`` (and the device's own, ``force_cap`` in the safety layer);
* **the sensed crush cap**: the limit-load fit of the wall's force-squeeze curve
  (:meth:`agpt.control.grip.GripLaw.observe_wall`), from what the fingers feel, never from the
  catalog. Past the highest force a wall that gives has carried, the set-point rises at
  ``policy_wall_rise_n_s`` so that the fit sees the curve bend before the grip gets there; the
  fit's points start again where the probe ends (the eased wall is loaded along a new curve);
* **rate limits**: up at ``policy_rise_n_s`` (a slip is answered within a few ticks), down at
  ``grip_fall_n_s`` (a policy that asks for less eases the object down, it does not let go);
* **a rise is confirmed** while the skin is still: the set-point rises only to the least of
  the last :data:`CONFIRM_TICKS` asks. Fast up and slow down, a network's one- or two-tick
  outliers would otherwise pass at once and stay for seconds: a ratchet that held light
  objects at several times what the policy asked on average (``test_the_shell_ignores_a_short_
  burst_of_asking_for_more``). While the skin's slip statistic shows the object going, the ask
  passes at once: a tug leaves no two ticks.

Faults stay with the state machine and the safety layer (agpt.control.safety).

Real-time: :meth:`GripShell.update` runs every tick and allocates nothing.
"""

from __future__ import annotations

from agpt.control.config import ControllerConfig
from agpt.control.grip import GripLaw
from agpt.hardware.base import UNITS_MAX

#: A rise of the set-point must be asked for this many ticks in a row (the least of them).
CONFIRM_TICKS = 3
#: The probe ends at this fraction of ``slip_stat``: an object eased past its slip ratio
#: creeps first, for a few ticks in which the statistic stands above a still skin's but below
#: the grip law's bar. Ending early on noise only leaves the anchor higher; ending late loses
#: the object.
PROBE_SLIP_FRACTION = 0.5
#: The probe eases down to this fraction of ``grip_min_n`` (0.05 N: 2.5 force units), below the
#: hold's floor: an object that has not gone by the floor gives only an upper bound for what it
#: needs, and a policy cannot tell such objects apart (the lightest need 0.06 N).
PROBE_FLOOR_FRACTION = 0.25


class GripShell:
    """Clamps the policy's grip-force set-point; the loop calls :meth:`update` every tick."""

    def __init__(self, cfg: ControllerConfig, max_force_n: float, stroke_mm: float) -> None:
        self.cfg = cfg
        self.max_force_n = float(max_force_n)
        self.crush = GripLaw(cfg, max_force_n, stroke_mm)  # its limit-load fit, nothing else
        self.reset()

    def reset(self) -> None:
        self.crush.reset()
        self.active = False
        self.probing = False
        self.force_n = 0.0
        #: The probe's result: the force read at its end (N) and the load cue then; while it
        #: runs, its set-point and the load cue now; 0 before the lift.
        self.anchor_n = 0.0
        self.anchor_shift_mm = 0.0
        #: A teacher's ask (N) that replaces the policy's (DAgger's round 0: the teacher drives);
        #: None: the policy's.
        self.teacher_n: float | None = None
        self._asks = [0.0] * CONFIRM_TICKS  # the last asks, a ring (made once)
        self._k = 0
        #: Ticks the policy's ask was cut by the shell (floor, cap, crush cap, rate).
        self.clamped = 0

    @property
    def cap_n(self) -> float:
        """Real-time. The highest set-point allowed now: the force cap or the sensed crush cap."""
        return min(self.crush.cap_n, self.cfg.grip_max_n, self.max_force_n)

    def watch(self, opening: float, force_n: float, setpoint_n: float) -> None:
        """Real-time. Before the lift (the initial grasp's squeeze): only the crush fit."""
        self.crush.observe_wall(opening, force_n, setpoint_n)

    def start(self, force_n: float) -> None:
        """Real-time. The lift: the shell takes over from the initial grasp's force and, with
        ``policy_probe_rate`` > 0, eases it to find the anchor (0: the anchor is this force)."""
        self.active = True
        self.force_n = min(max(force_n, self.cfg.grip_min_n), self.cap_n)
        self.probing = self.cfg.policy_probe_rate > 0.0
        if not self.probing:
            self._end_probe(self.force_n, 0.0)

    def _end_probe(self, force_n: float, shift_mm: float) -> None:
        """Real-time. The anchor is the force read now (at least the probe's floor); the
        policy's asks start from the present set-point."""
        # From the eased grip the wall is loaded again, along a curve of its own: the initial
        # grasp's points, taken before the ease, with the new ones bend the fit's parabola
        # early: the cap they gave stopped the milk bottle's pours well below its crush force.
        if self.probing:
            self.crush.restart_fit()
        self.probing = False
        self.anchor_n = max(force_n, PROBE_FLOOR_FRACTION * self.cfg.grip_min_n)
        self.anchor_shift_mm = shift_mm
        for k in range(CONFIRM_TICKS):
            self._asks[k] = self.force_n

    def ask_n(self, policy_out: float) -> float:
        """Real-time. The policy's output (the grip over the anchor) as an ask in N; the
        teacher's instead while one drives; NaN while probing (the probe sets the grip)."""
        if self.probing:
            return float("nan")
        if self.teacher_n is not None:
            return self.teacher_n
        return policy_out * self.anchor_n

    def update(
        self,
        policy_n: float,
        opening: float,
        force_n: float,
        *,
        skin_stat: float = 0.0,
        shift_mm: float = 0.0,
        lifting: bool = False,
    ) -> float:
        """Real-time. The set-point (N) for the policy's ask ``policy_n``, at the measured
        ``opening`` and force reading ``force_n``. ``skin_stat``: the skin's slip statistic
        (agpt.control.slip; about 1 on a still skin): over ``slip_stat`` a rise is not
        confirmed over ticks, over :data:`PROBE_SLIP_FRACTION` of it the probe ends; while the
        probe is on, ``shift_mm``, the load cue, and ``lifting``, the lift is still on."""
        c = self.cfg
        self.crush.observe_wall(opening, force_n, self.force_n)
        slip = skin_stat > c.slip_stat
        if self.probing:
            going = skin_stat > PROBE_SLIP_FRACTION * c.slip_stat
            if going:
                # The object goes: catch it at once, probe_margin over the force that slipped
                # (the policy's asks are confirmed over ticks the object does not have).
                self.force_n = min(max(force_n * (1.0 + c.probe_margin), c.grip_min_n), self.cap_n)
            floor = PROBE_FLOOR_FRACTION * c.grip_min_n
            if going or not lifting or self.force_n <= floor:
                self._end_probe(force_n, shift_mm)
            else:
                eased = self.force_n * (1.0 - c.policy_probe_rate * c.period_s)
                self.force_n = min(max(eased, floor), self.cap_n)
                # Until it ends, the anchor the policy reads is where the probe is: the
                # window it decides on at the end holds the probe's course, not zeros.
                self.anchor_n = self.force_n
                self.anchor_shift_mm = shift_mm
                return self.force_n
        ask = policy_n if policy_n == policy_n else self.force_n  # NaN: keep the grip
        self._asks[self._k] = ask
        self._k = (self._k + 1) % CONFIRM_TICKS
        # While the skin shows the object going, a rise is not waited for: the outliers the
        # confirmation filters come on a still skin, and a tug does not leave two ticks.
        confirmed = ask if slip else min(self._asks)
        # Down at once (the fall rate limits it); up only as far as the last asks agree.
        want = ask if ask <= self.force_n else max(self.force_n, confirmed)
        top = self.cap_n
        limited = min(max(want, c.grip_min_n), top)
        up = c.policy_rise_n_s * c.period_s
        if self.crush.wall_gives() and self.force_n >= self.crush.proven_n:
            up = min(up, c.policy_wall_rise_n_s * c.period_s)
        down = c.grip_fall_n_s * c.period_s
        new = (
            min(limited, self.force_n + up)
            if limited > self.force_n
            else max(limited, self.force_n - down)
        )
        if abs(new - ask) > 1e-9:
            self.clamped += 1
        self.force_n = min(new, top)
        return self.force_n

    def force_units(self) -> int:
        """Real-time. The set-point in device units, rounded up (the firmer side), 1..1000."""
        u = self.force_n / self.max_force_n * UNITS_MAX - 1e-3
        return int(min(UNITS_MAX, max(1, -int(-u // 1))))

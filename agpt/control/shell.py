"""The learned grip's safety shell (grip_mode "policy"; docs/controller.md, "Learned grip").

The adaptation policy decides the grip-force set-point (N) from the lift to the release; what
stays hand-written is what a safety engineer insists on, and nothing else:

* **the grip floor** ``grip_min_n``: the set-point never asks for less (a zero would open the
  fingers' force loop on a held object);
* **the force cap** ``grip_max_n`` (and the device's own, ``force_cap`` in the safety layer);
* **the sensed crush cap**: the limit-load fit of the wall's force-squeeze curve
  (:meth:`agpt.control.grip.GripLaw.observe_wall`), from what the fingers feel, never from the
  catalog. Past the highest force a wall that gives has carried, the set-point rises at
  ``wall_rise_n_s`` so that the fit sees the curve bend before the grip gets there;
* **rate limits**: up at ``policy_rise_n_s`` (a slip is answered within a few ticks), down at
  ``grip_fall_n_s`` (a policy that asks for less eases the object down, it does not let go);
* **a rise is confirmed**: the set-point rises only to the least of the last
  :data:`CONFIRM_TICKS` asks. Fast up and slow down, a network's one- or two-tick outliers
  would otherwise pass at once and stay for seconds: a ratchet that held light objects at
  several times what the policy asked on average (``test_the_shell_ignores_a_short_burst_of_
  asking_for_more``). Three ticks are 19 ms of lag on a real rise, inside the slip reaction's
  budget.

Faults stay with the state machine and the safety layer (agpt.control.safety).

Real-time: :meth:`GripShell.update` runs every tick and allocates nothing.
"""

from __future__ import annotations

from agpt.control.config import ControllerConfig
from agpt.control.grip import GripLaw
from agpt.hardware.base import UNITS_MAX

#: A rise of the set-point must be asked for this many ticks in a row (the least of them).
CONFIRM_TICKS = 3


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
        self.force_n = 0.0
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
        """Real-time. The lift: the shell takes over from the initial grasp's force."""
        self.active = True
        self.force_n = min(max(force_n, self.cfg.grip_min_n), self.cap_n)
        for k in range(CONFIRM_TICKS):
            self._asks[k] = self.force_n

    def update(self, policy_n: float, opening: float, force_n: float) -> float:
        """Real-time. The set-point (N) for the policy's ask ``policy_n``, at the measured
        ``opening`` and force reading ``force_n``."""
        c = self.cfg
        self.crush.observe_wall(opening, force_n, self.force_n)
        ask = policy_n if policy_n == policy_n else self.force_n  # NaN: keep the grip
        self._asks[self._k] = ask
        self._k = (self._k + 1) % CONFIRM_TICKS
        confirmed = min(self._asks)
        # Down at once (the fall rate limits it); up only as far as the last asks agree.
        want = ask if ask <= self.force_n else max(self.force_n, confirmed)
        top = self.cap_n
        limited = min(max(want, c.grip_min_n), top)
        up = c.policy_rise_n_s * c.period_s
        if self.crush.wall_gives() and self.force_n >= self.crush.proven_n:
            up = min(up, c.wall_rise_n_s * c.period_s)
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

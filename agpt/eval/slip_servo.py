"""The rule-based baseline: a slip servo after Romano et al. 2011 (pr2_gripper_sensor).

A :class:`~agpt.control.loop.Controller` subclass that replaces the two learned decisions with
the classic rules, on the same devices, the same state machine and the same safety layer:

* **Load with a hold force scaled by hardness.** On contact the fingers squeeze slowly
  (``probe_units_per_tick``) until the gripper's force reading has risen ``probe_n`` (0.1 N)
  above the contact force; hardness is that rise over the opening travelled, ``k_s`` (N per
  opening unit: measured 0.7-0.9 on glass, 0.04-0.1 on thin plastic). The hold force is
  ``hold_gain_units * k_s``, clipped to ``[hold_min_n, hold_max_n]`` -- stiff objects are held
  harder, soft ones gently -- and an integral force servo (below) reaches it before the lift.
* **Slip detection on high-passed pressure.** Per pad, the summed calibrated pressure is
  low-passed (``lp_cutoff_hz``, against the 160 Hz white noise) and high-passed (``hp_cutoff_hz``,
  5 Hz as in pr2_gripper_sensor's ``bias_estimator``); slip is ``|hp| > slip_threshold * pad
  load`` (and above ``slip_floor_counts``) on either pad, as in pr2's ``checkSlip``. Detections
  for ``blank_s`` after the servo last moved the fingers are ignored (its own squeeze changes
  the pressure too), and at most one per ``refractory_s`` (the pr2 pressure arrays update at
  24.9 Hz: one detection per sensor update).
* **Slip servo.** Each detection raises the target grip force by ``raise_factor`` (8 %). The
  force target is turned into openings by the integral servo
  ``opening -= servo_gain * (F_target - F_measured) / k_s`` per tick (``k_s`` the measured
  force-vs-opening slope; the safety layer's rate limit bounds each step), so +8 % force is the
  opening step the measured slope says it takes, whatever the servo compliance.

Mapping onto the controller's hooks: :meth:`stability_margin` is the detector (negative for
``latch_ticks`` after a detection, so the state machine's debounce sees it and enters ADAPT);
:meth:`adapt_target` is the force servo. The load phase drives INITIAL_GRASP's set-point from
the same hook (the loop has no "initial grasp" hook; see docs/evaluation.md). The force is the
gripper's own force register (EG2: register 1060), as the previous tick logged it -- the
baseline uses a sensor that he-AGPT does not, which only favours the baseline.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from agpt.control.config import ControllerConfig
from agpt.control.loop import Controller
from agpt.control.states import State
from agpt.core import TickEngine
from agpt.hardware.base import N_TAXELS
from agpt.profiles import EG2_SIM

_PAD = N_TAXELS // 2


@dataclass(frozen=True, slots=True)
class SlipServoParams:
    """The baseline's parameters; the two marked *tuned* are chosen on training objects."""

    slip_threshold: float = 0.02  # tuned: |hp pressure| / pad load that counts as slip
    hold_gain_units: float = 10.0  # tuned: hold force = this x hardness (N per unit)
    hp_cutoff_hz: float = 5.0  # pr2_gripper_sensor's high-pass corner
    lp_cutoff_hz: float = 20.0  # noise low-pass before the high-pass
    slip_floor_counts: float = 40.0  # |hp| below this is sensor noise whatever the load
    raise_factor: float = 1.08  # Romano et al.: +8 % grip force per detection
    refractory_s: float = 0.04  # one detection per pr2 sensor update (24.9 Hz)
    blank_s: float = 0.1  # no detection this long after the servo moved (3 high-pass taus)
    latch_ticks: int = 6  # margin stays negative this long after a detection
    probe_n: float = 0.1  # hardness: force rise measured over the probe squeeze (N)
    probe_units_per_tick: float = 0.5
    probe_min_units: float = 3.0
    probe_max_units: float = 40.0
    hold_min_n: float = 0.3
    hold_max_n: float = EG2_SIM.max_force_n  # the simulated gripper's whole force range
    servo_gain: float = 0.3  # integral force servo: fraction of the force error per tick
    servo_max_units_per_tick: float = 2.0
    servo_tolerance: float = 0.05  # |F - target| below this fraction of target: no change
    min_slope_n_per_unit: float = 0.01

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)

    def replace(self, **changes: Any) -> SlipServoParams:
        values = self.as_dict()
        values.update(changes)
        return SlipServoParams(**values)


class SlipServoController(Controller):
    """Romano et al. 2011-style slip servo on the agpt controller (see the module doc)."""

    def __init__(
        self,
        backend: Any,
        engine: TickEngine,
        cfg: ControllerConfig | None = None,
        *,
        params: SlipServoParams | None = None,
        **kwargs: Any,
    ) -> None:
        super().__init__(backend, engine, cfg, **kwargs)
        self._force_mode = False  # the baseline's own force servo drives the opening
        self.params = p = params or SlipServoParams()
        dt = self.cfg.period_s
        self._a_lp = 1.0 - math.exp(-2.0 * math.pi * p.lp_cutoff_hz * dt)
        self._a_hp = 1.0 / (1.0 + dt * 2.0 * math.pi * p.hp_cutoff_hz)
        self._refractory = max(1, round(p.refractory_s / dt))
        self._blank = max(1, round(p.blank_s / dt))
        self._moved_tick = -(10**9)
        self._lp = np.zeros(2)
        self._lp_prev = np.zeros(2)
        self._hp = np.zeros(2)
        self._filters_ready = False
        self._last_detect_tick = -(10**9)
        self._latch = 0
        self.detections = 0
        self.detect_ticks: list[int] = []
        # Load phase (INITIAL_GRASP) and the servo.
        self._phase = "wait"  # wait | probe | load | hold
        self._theta0 = 0.0
        self._force0 = 0.0
        self.slope_n_per_unit = 0.0
        self.hold_force_n = 0.0
        self.target_force_n = 0.0

    # -- inputs ------------------------------------------------------------------------------
    def _force_n(self) -> float:
        """The gripper's force reading as the previous tick logged it (no extra device read)."""
        n = self.log.n
        return float(self.log.f64["observation.force_n"][n - 1]) if n else 0.0

    def _update_filters(self) -> float:
        """Per-pad pressure filters; returns the larger |hp| / load ratio of the two pads."""
        s = self.features.taxels
        x0, x1 = float(s[:_PAD].sum()), float(s[_PAD:].sum())
        lp, prev, hp = self._lp, self._lp_prev, self._hp
        if not self._filters_ready:
            lp[0], lp[1] = x0, x1
            prev[:] = lp
            hp[:] = 0.0
            self._filters_ready = True
            return 0.0
        a = self._a_lp
        prev[:] = lp
        lp[0] += a * (x0 - lp[0])
        lp[1] += a * (x1 - lp[1])
        hp[0] = self._a_hp * (hp[0] + lp[0] - prev[0])
        hp[1] = self._a_hp * (hp[1] + lp[1] - prev[1])
        floor = self.params.slip_floor_counts
        r = 0.0
        for i in (0, 1):
            h = abs(float(hp[i]))
            if h > floor:
                r = max(r, h / max(float(lp[i]), 1.0))
        return r

    # -- the two hooks -----------------------------------------------------------------------
    def stability_margin(self) -> float:
        """Real-time. The slip detector (and the load phase's set-point, see the module doc)."""
        p = self.params
        st = self.fsm.state
        ratio = self._update_filters() if self.calibrated else 0.0
        if st is State.CLOSING:
            # The generator's opening is not used: INITIAL_GRASP starts at the contact opening
            # and the load phase below squeezes from there.
            self.out[3] = self.fsm.measured_opening
            self._phase = "wait"
        elif st is State.INITIAL_GRASP:
            self._load_phase()
        margin = 1.0
        if st in (State.HOLD, State.ADAPT):
            tick = self.tick_index
            if (
                ratio > p.slip_threshold
                and tick - self._moved_tick >= self._blank
                and tick - self._last_detect_tick >= self._refractory
            ):
                self._last_detect_tick = tick
                self._latch = p.latch_ticks
                self.detections += 1
                self.detect_ticks.append(tick)
                base = max(self.target_force_n, self._force_n(), p.hold_min_n)
                self.target_force_n = min(p.hold_max_n, base * p.raise_factor)
            if self._latch > 0:
                self._latch -= 1
                margin = -1.0
        return margin

    def adapt_target(self) -> float:
        """Real-time. The integral force servo towards the (slip-raised) target force."""
        # The set-point is the integrator: the safety layer writes its clamped value back, so
        # the servo cannot wind up beyond the floor or the rate limit.
        return self._servo(self.fsm.setpoint.opening, self.target_force_n)

    # -- internals ---------------------------------------------------------------------------
    def _servo(self, cmd: float, target_n: float) -> float:
        p = self.params
        err = target_n - self._force_n()
        if abs(err) <= p.servo_tolerance * max(target_n, p.hold_min_n):
            return cmd
        self._moved_tick = self.tick_index
        k = max(self.slope_n_per_unit, p.min_slope_n_per_unit)
        step = p.servo_gain * err / k
        lim = p.servo_max_units_per_tick
        return cmd - max(-lim, min(lim, step))

    def _load_phase(self) -> None:
        p = self.params
        sp = self.fsm.setpoint
        theta = self.fsm.measured_opening
        force = self._force_n()
        cmd = sp.opening
        if self._phase == "wait":
            self._phase = "probe"
            self._theta0, self._force0 = theta, force
            cmd = theta
        if self._phase == "probe":
            travelled = self._theta0 - theta
            rise = force - self._force0
            if (rise >= p.probe_n and travelled >= p.probe_min_units) or (
                travelled >= p.probe_max_units
            ):
                self.slope_n_per_unit = max(p.min_slope_n_per_unit, rise / max(travelled, 1.0))
                self.hold_force_n = min(
                    p.hold_max_n, max(p.hold_min_n, p.hold_gain_units * self.slope_n_per_unit)
                )
                self.target_force_n = self.hold_force_n
                self._phase = "load"
            else:
                cmd -= p.probe_units_per_tick
        if self._phase == "load":
            cmd = self._servo(cmd, self.target_force_n)
        sp.opening = max(cmd, self.fsm.opening_floor)

    def describe(self) -> dict[str, Any]:
        """What the baseline measured and decided in this run (for the report)."""
        return {
            "slope_n_per_unit": round(self.slope_n_per_unit, 4),
            "hold_force_n": round(self.hold_force_n, 3),
            "final_target_force_n": round(self.target_force_n, 3),
            "detections": self.detections,
        }

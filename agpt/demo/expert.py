"""Scripted demonstrators for the simulator: a skilled operator and a careless one.

Both play the paper's demonstration (§III-B): the person drives the gripper's opening θ by hand
while the arm holds the gripper at the object. They *see* the simulator truth (:class:`SimTruth`:
contact, true mass, applied force, slip) as a person sees and feels the object -- through a
reaction delay -- and that truth never reaches a learned model (it goes to ``sim.*`` columns).

:class:`ScriptedExpert` -- closes fast to just outside the object, slowly on to contact, then
squeezes to the *minimal* stable force F* = margin · |m g + F_ext| / (2 μ) (Coulomb, both pads),
declares the grasp stable when the felt force has settled there without slip, lifts, and keeps
F* tracking the load during pulls, presses and pours. What makes it human: a seeded reaction
delay (100-250 ms), first-order tightening and loosening, a per-trial margin of 1.1-1.4 (people
keep 10-40 % above the slip ratio; Johansson & Westling 1984), and perception noise. From the
first contact on it holds on the gripper's *force* channel (0.02 N per unit), pressing with an
opening target a little inside the measured one: on glass one opening unit is 0.5-0.7 N, so a
margin of 1.1-1.4 cannot be held by turning the opening.

:class:`CarelessOperator` -- the same hands, but squeezes to a fraction of the force the object
needs and never reacts: the object slips and drops on the lift or under the disturbance (the
stability estimator's negatives).

An operator is stepped once per 160 Hz tick with the current truth and gripper state and returns
the opening it wants (``None`` = leave the last command) and its phase name.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from agpt.hardware.base import UNITS_MAX, GripperState
from agpt.profiles import EG2_SIM, GripperProfile
from agpt.sim.catalog import GRAVITY_M_S2, ObjectSpec
from agpt.sim.model import PhysicsConfig
from agpt.sim.world import SimTruth

#: Phases, in the order an expert trial goes through them.
PHASES = ("approach", "close", "squeeze", "lift", "hold", "disturb", "release")


@dataclass(frozen=True, slots=True)
class OperatorConfig:
    """How a demonstrator behaves; every number is per trial, drawn with the trial's seed."""

    reaction_delay_s: tuple[float, float] = (0.10, 0.25)  # person's visual/tactile delay
    preshape_clearance_mm: float = 1.5  # fast close to this gap outside the object
    fast_rate_units_s: float = 900.0  # fast close (arm-free pre-shaping)
    contact_rate_units_s: float = 50.0  # slow approach to contact (3.5 mm/s)
    max_rate_units_s: float = 150.0  # how fast a person turns the opening while squeezing
    # Over the Coulomb minimum, held on the force channel (with the opening, 0.35-0.7 N per
    # unit on rigid objects, 1.25 dipped under the limit during the lift and slipped).
    margin: tuple[float, float] = (1.1, 1.4)
    press_lead_units: float = 15.0  # force channel: opening target this far inside the measured
    force_floor_n: float = 0.3  # never squeeze less than this once in contact
    # Force feedback: tighten fast, loosen slowly (a person approaches the minimum from above;
    # undershooting it is a drop). Both time constants exceed nothing the delay would destabilise.
    tighten_tau_s: float = 0.15
    loosen_tau_s: float = 0.35  # while finding the initial hold
    loosen_hold_tau_s: float = 1.0  # once holding
    # Perception noise on the felt force (relative, 1 sigma), correlated over noise_tau_s: a
    # person misjudges a squeeze by a few percent. (Noise on the command itself made rigid
    # objects, 0.35-0.7 N per opening unit, jump in and out of any reasonable band.)
    noise_rel: float = 0.05
    noise_tau_s: float = 0.15
    stable_band: float = 0.2  # felt force in [0.95, 1 + band] x F* ...
    stable_hold_s: float = 0.10  # ... and no slip this long = "stable"
    stable_slip_mm_s: float = 1.0
    slip_boost: float = 0.3  # extra squeeze fraction while slip is seen
    slip_seen_mm_s: float = 3.0
    # The grip's ceiling, this x the object's force cap (the gripper's or the crush force),
    # applied once: to the wanted force and to the device's force set-point. A person keeps
    # well under a wall's give (0.87 let spring transients cross the crush force of the thin
    # plastic cups).
    force_limit_fraction: float = 0.776
    # Paper §III-B: "during demonstration, additional clamping is needed". The person knows
    # when the pull or pour is about to start (they coordinate with whoever disturbs) and adds
    # this fraction of squeeze from then until it is over.
    disturbance_clamp: tuple[float, float] = (0.2, 0.4)
    # A person extrapolates a load they see growing: aim at the need this far ahead.
    lookahead_s: float = 0.3
    #: Teachers only: hold the scenario's peak load over this window ahead of what is seen
    #: (the ``preview`` callable; 0 = none). A force loop cannot follow a vibration, a shake or
    #: a tug, so a grip that knows the load holds the peak of the cycle it is in.
    preview_s: float = 0.0
    need_rate_tau_s: float = 0.1
    command_speed: int = 1000  # device speed set-point: the operator's own rate limit shapes θ
    #: Careless only: squeeze this fraction of what the object needs, never react, and lift
    #: this long after seeing contact without checking the grip.
    careless_fraction: tuple[float, float] = (0.25, 0.75)
    careless_lift_after_s: float = 0.35


def force_per_unit_n(obj: ObjectSpec, gripper: GripperProfile = EG2_SIM) -> float:
    """Approximate squeeze force per opening unit past contact (what an expert 'knows').

    Object wall and pad skin in series per pad, then the finger servo; each finger moves half
    of a gap change. Only a feed-forward guess: the force feedback closes the loop.
    """
    phys = PhysicsConfig()
    across = 1.0 / (1.0 / obj.wall_stiffness_n_per_mm + 1.0 / phys.skin_stiffness_n_per_mm)
    pad = 2.0 * across  # N/mm per pad
    servo = phys.servo_kp_n_per_m / 1000.0  # N/mm per finger
    k_finger = 1.0 / (1.0 / pad + 1.0 / servo)
    return k_finger * gripper.stroke_mm / UNITS_MAX / 2.0


@dataclass(frozen=True, slots=True)
class OperatorEvent:
    """A moment the operator noticed (frame index), for segmenting the log."""

    name: str
    frame: int
    t_s: float


class ScriptedExpert:
    """A skilled operator (see module doc). One instance per trial."""

    careless = False

    def __init__(
        self,
        obj: ObjectSpec,
        *,
        seed: int,
        config: OperatorConfig | None = None,
        frame_dt_s: float = 1.0 / 160.0,
        gripper: GripperProfile = EG2_SIM,
        preview: Callable[[float, float], float] | None = None,
    ) -> None:
        """``preview(t0_s, t1_s)``: the scenario's peak load on the grasp (N) over a window,
        simulator truth (:meth:`agpt.sim.world.SimWorld.peak_grip_load_n`); read only when
        ``config.preview_s`` > 0."""
        self.obj = obj
        self._preview = preview
        self.config = c = config or OperatorConfig()
        self.rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0xE3E7]))
        self.dt_s = frame_dt_s
        self.max_force_n = gripper.max_force_n
        self.stroke_mm = gripper.stroke_mm
        self.delay_s = float(self.rng.uniform(*c.reaction_delay_s))
        self._delay_frames = max(1, round(self.delay_s / frame_dt_s))
        self.margin = float(self.rng.uniform(*c.margin))
        self.fraction = float(self.rng.uniform(*c.careless_fraction))
        self.clamp = float(self.rng.uniform(*c.disturbance_clamp))
        self._need_prev: float | None = None
        self._need_rate = 0.0
        max_force_n = gripper.max_force_n
        self.force_limit_n = c.force_limit_fraction * obj.force_cap_n(max_force_n)
        self.force_limit = int(
            np.clip(round(self.force_limit_n / max_force_n * UNITS_MAX), 1, 1000)
        )
        self.k_units = force_per_unit_n(obj, gripper)
        self.width_units = obj.width_mm * UNITS_MAX / gripper.stroke_mm
        self._seen: deque[SimTruth] = deque(maxlen=self._delay_frames + 1)
        self.phase = "approach"
        self.u = float(UNITS_MAX)  # the opening the operator has in mind (continuous)
        self._last_sent: int | None = None
        self._stable_for = 0
        self._frame = 0
        self.events: list[OperatorEvent] = []
        self.disturbance_active = False
        #: Set by the protocol from the moment the disturbance is announced until it ends.
        self.disturbance_announced = False
        self.release = False
        self.target_force_n = 0.0
        self._tremor = 0.0
        #: The force set-point it sends (device units) and the same in N (continuous).
        self.force_units = self.force_limit
        self._force_cmd_n = -1.0
        self._last_force: int | None = None

    # -- what the person perceives -------------------------------------------------------------
    def _perceived(self) -> SimTruth:
        """The truth as of ``delay`` ago (the oldest entry of the delay line)."""
        return self._seen[0]

    def required_force_n(self, truth: SimTruth) -> float:
        """Minimal per-pad normal force for the load the person sees (Coulomb, two pads)."""
        fx, fy, fz = truth.external_force_n
        m_kg = truth.mass_g / 1000.0
        load = math.sqrt(fx * fx + fy * fy + (fz - m_kg * GRAVITY_M_S2) ** 2)
        return load / (2.0 * self.obj.friction)

    def _target_force(self, seen: SimTruth) -> float:
        c = self.config
        need = self.required_force_n(seen)
        if self._preview is not None and c.preview_s > 0.0:
            # The load ahead of what is seen, from the same moment: a delayed teacher sees the
            # coming cycle as late as it sees the present.
            ahead = self._preview(seen.t_s, seen.t_s + c.preview_s)
            need = max(need, ahead / (2.0 * self.obj.friction))
        if self.careless:
            # Judged once at the empty mass and never revised: "that should do".
            return max(0.05, self.fraction * need)
        if self._need_prev is not None:
            a = min(1.0, self.dt_s / c.need_rate_tau_s)
            rate = (need - self._need_prev) / self.dt_s
            self._need_rate += a * (rate - self._need_rate)
        self._need_prev = need
        f = self.margin * (need + max(0.0, self._need_rate) * c.lookahead_s)
        if self.disturbance_announced:
            f *= 1.0 + self.clamp
        if seen.slip_velocity_mm_s > c.slip_seen_mm_s:
            f *= 1.0 + c.slip_boost
        return float(np.clip(max(f, c.force_floor_n), 0.0, self.force_limit_n))

    def _mark(self, name: str, t_s: float) -> None:
        self.events.append(OperatorEvent(name, self._frame, t_s))

    def event_frame(self, name: str) -> int | None:
        for e in self.events:
            if e.name == name:
                return e.frame
        return None

    # -- one tick ------------------------------------------------------------------------------
    def step(self, t_s: float, truth: SimTruth, state: GripperState) -> int | None:
        """The opening to command this tick (None: keep the last one); updates ``phase``."""
        c = self.config
        self._seen.append(truth)
        seen = self._perceived()
        dt = self.dt_s
        a = min(1.0, dt / c.noise_tau_s)
        self._tremor += -a * self._tremor + math.sqrt(a * (2.0 - a)) * float(
            self.rng.standard_normal()
        )
        felt = 0.5 * (seen.normal_force_n[0] + seen.normal_force_n[1])
        felt *= 1.0 + c.noise_rel * self._tremor
        both = seen.pad_contact[0] and seen.pad_contact[1]
        preshape = self.width_units + c.preshape_clearance_mm * UNITS_MAX / self.stroke_mm
        if self.release:
            if self.phase != "release":
                self._mark("release", t_s)
            self.phase = "release"
            self.u = min(float(UNITS_MAX), self.u + c.fast_rate_units_s * dt)
        elif self.phase == "approach":
            self.u = max(preshape, self.u - c.fast_rate_units_s * dt)
            if self.u <= preshape + 1e-9:
                self.phase = "close"
        elif self.phase == "close":
            self.u -= c.contact_rate_units_s * dt
            if both:
                self.phase = "squeeze"
                self._mark("contact_seen", t_s)
                # Back to where the fingers are: the person stops turning on seeing contact.
                self.u = min(self.u, float(state.opening))
        else:
            target = self._target_force(seen)
            if self.careless and self.target_force_n > 0.0:
                target = self.target_force_n  # never revised
            self.target_force_n = target
            # The force channel: the set-point follows the wanted force, fast up, slowly down;
            # the opening target sits inside the fingers so that the motor presses with it.
            if self._force_cmd_n < 0.0:
                # From what the fingers press with now: a hand does not let go on contact.
                self._force_cmd_n = max(felt, state.force_n, 0.0)
            if target > self._force_cmd_n:
                tau = c.tighten_tau_s
            else:
                tau = c.loosen_tau_s if self.phase == "squeeze" else c.loosen_hold_tau_s
            self._force_cmd_n += (target - self._force_cmd_n) * min(1.0, dt / tau)
            units = math.ceil(self._force_cmd_n / self.max_force_n * UNITS_MAX - 1e-6)
            self.force_units = int(np.clip(units, 1, self.force_limit))
            self.u = max(0.0, float(state.opening) - c.press_lead_units)
            upper = (1.0 + c.stable_band) * target
            if self.phase == "squeeze":
                at_limit = target >= 0.95 * self.force_limit_n
                settled = 0.95 * target <= felt <= upper or (at_limit and felt >= 0.9 * target)
                if settled and seen.slip_velocity_mm_s < c.stable_slip_mm_s:
                    self._stable_for += 1
                else:
                    self._stable_for = 0
                if self.careless:
                    seen_at = self.events[-1].t_s  # contact_seen
                    if t_s - seen_at >= c.careless_lift_after_s:
                        self.phase = "hold"
                        self._mark("lift_ready", t_s)
                elif self._stable_for * dt >= c.stable_hold_s:
                    self.phase = "hold"
                    self._mark("stable", t_s)
            elif self.disturbance_active:
                self.phase = "disturb"
            elif self.phase == "disturb":
                self.phase = "hold"
        self._frame += 1
        cmd = int(np.clip(round(self.u), 0, UNITS_MAX))
        if cmd == self._last_sent and self.force_units == self._last_force:
            return None
        self._last_sent, self._last_force = cmd, self.force_units
        return cmd


class CarelessOperator(ScriptedExpert):
    """Grips with a fraction (25-75 %) of the needed force and never corrects: it drops."""

    careless = True

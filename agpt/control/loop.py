"""The controller: a fixed-rate loop around the state machine and one call into the C++ core.

One tick (docs/architecture.md#one-tick):

1. read the newest tactile frame, the gripper state and the arm pose;
2. build the features into preallocated buffers (:class:`agpt.features.FeaturePipeline`);
3. **one** call into the core: stability score, policy step, initial grasp (:class:`TickEngine`);
4. update the guard inputs; the state machine fires at most one transition;
5. the state's control law moves the set-point (grip_mode "force": the grip-force law of
   :mod:`agpt.control.grip` from the lift on; "opening", the paper's: in ADAPT
   theta' = theta + dtheta from the policy); the safety layer clamps it;
6. send the command when it changed (and arm targets when they changed);
7. record the tick -- with the command actually sent.

Steps 2-5 are the real-time compute path: no allocation of arrays, no I/O, no logging; their
timing is recorded per stage every tick. Faults (stale tactile stream, device fault code, driver
error, non-finite frame) go to the FAULT state, whose behaviour is configurable; by default the
gripper keeps its opening and adaptation stops.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

from agpt.control.config import ControllerConfig
from agpt.control.fsm import GraspMachine
from agpt.control.grip import GripLaw
from agpt.control.runlog import TIMING_STAGES, TickLog
from agpt.control.safety import CLAMP_FLOOR, CLAMP_FORCE, SafetyLayer
from agpt.control.slip import SkinSlip
from agpt.control.states import STATE_CODES, State
from agpt.control.summary import EpisodeSummary, summarize
from agpt.core import ModelError, TickEngine
from agpt.features import FeaturePipeline
from agpt.hardware.base import N_TAXELS, TAXEL_COLS, TAXEL_ROWS, UNITS_MAX, GripperStatus, Pose
from agpt.hardware.errors import HardwareError
from agpt.hardware.tactile import Calibration

_MOVING = frozenset({GripperStatus.CLOSING, GripperStatus.OPENING})
_HOLDING = frozenset({State.LIFT, State.HOLD, State.ADAPT})
_CARRYING = frozenset({State.HOLD, State.ADAPT})  # lifted: the pads should carry the weight
#: The fingers close on the object: a state some milliseconds old lags the opening by whole units.
_CLOSING_IN = frozenset({State.CLOSING, State.INITIAL_GRASP})


class Controller:
    """Runs the grasp on a backend with the three models behind a :class:`TickEngine`."""

    def __init__(
        self,
        backend: Any,
        engine: TickEngine,
        cfg: ControllerConfig | None = None,
        *,
        object_width_mm: float | None = None,
        max_ticks: int = 160 * 120,
        calibration_ticks: int = 16,
    ) -> None:
        self.backend = backend
        self.engine = engine
        self.cfg = cfg or ControllerConfig()
        self.features = FeaturePipeline()
        self.fsm = GraspMachine(self.cfg)
        self.safety = SafetyLayer(self.cfg)
        self.out = np.zeros(TickEngine.OUT_SIZE)
        gripper = backend.gripper
        self.fsm.stroke_mm = float(gripper.stroke_mm)
        # Only the object's width is known (a camera gives it): every object is touched the same
        # way (ControllerConfig.contact_speed) and its crush limit is sensed (GripLaw's knee).
        self._gentle_touch = object_width_mm is not None
        self.grip = GripLaw(self.cfg, float(getattr(gripper, "max_force_n", 20.0)))
        # Without adaptation the hold keeps the initial grasp's opening (the paper's "without").
        self._force_mode = self.cfg.grip_mode == "force" and self.cfg.adapt
        self.slip = SkinSlip(self.cfg, N_TAXELS)  # the skin's slip statistic (force mode)
        # A policy trained on the expert's grip decisions (label.dforce_n) steers the level in
        # ADAPT; one trained on the paper's dtheta only drives the "opening" law.
        self._policy_force = (engine.policy.outputs or []) == ["dforce_n"]
        own_adapt = type(self).adapt_target is not Controller.adapt_target  # e.g. a baseline
        if (
            self._policy_force
            and self.cfg.adapt
            and self.cfg.grip_mode == "opening"
            and not own_adapt
        ):
            raise ModelError(
                f"{engine.policy.path}: the policy predicts dforce_n (grip decisions, for "
                "grip_mode='force'); the opening law needs a policy on dtheta"
            )
        if object_width_mm is not None:
            pre = (object_width_mm + self.cfg.pregrasp_margin_mm) * UNITS_MAX / gripper.stroke_mm
            self.fsm.pregrasp_opening = min(float(UNITS_MAX), pre)
            slow = (object_width_mm + self.cfg.contact_zone_mm) * UNITS_MAX / gripper.stroke_mm
            self.fsm.slow_opening = min(float(UNITS_MAX), slow)
        truth = backend.truth()
        self.log = TickLog(max_ticks, tuple(truth) if truth else ())
        self.tick_index = 0
        self.calibration_ticks = calibration_ticks
        self._cal_frames = np.zeros((calibration_ticks, N_TAXELS))
        self._cal_n = 0
        self._pose = np.zeros(7)
        self._last_pose = Pose(t_s=0.0)  # stands in when the arm cannot be read (a fault)
        self._abs_ds = np.zeros(N_TAXELS)
        self._slip_step_tick = -(10**9)  # the tick of the grip's last step on such a slip
        # Per-pad views of the calibrated taxels, made once (slicing per tick makes objects).
        self._pad0 = self.features.taxels[: N_TAXELS // 2]
        self._pad1 = self.features.taxels[N_TAXELS // 2 :]
        # Row position (mm, down the rows) of each pad taxel, for the pressure centroids.
        rows = np.arange(TAXEL_ROWS * TAXEL_COLS) // TAXEL_COLS  # row-major taxel order
        self._row_mm = (rows - (TAXEL_ROWS - 1) / 2.0) * self.cfg.taxel_pitch_mm
        self._load_alpha = min(1.0, self.cfg.period_s / self.cfg.load_filter_s)
        self._centroid_mm = 0.0  # filtered mean centroid of both pads (valid once in contact)
        self._centroid_valid = False
        self._centroid_ref_mm = 0.0  # its place before the lift (tracked in INITIAL_GRASP)
        self._sent: tuple[int, int, int] | None = None
        self._arm_version = 0
        self._held_once = False
        self._grip_force_n = 0.0  # the gripper's force reading this tick
        self._read_opening = -1.0  # the opening as the gripper reported it last tick
        self._adapt_entry_force_n = 0.0  # ... when ADAPT was entered
        self.adapt_force_hits = 0  # ticks ADAPT's closing was held back by adapt_force_ratio_max
        self._start_wanted = False
        self._last_seq = -1
        self._unstable_at_limit = 0
        self._max_mass_held_g: float | None = None
        self._clock = time.perf_counter_ns
        self._stage = np.zeros(len(TIMING_STAGES) + 1, dtype=np.int64)
        self.on_tick: list[Callable[[Controller], None]] = []

    # -- requests (from the task, the CLI or a test) -------------------------------------------
    def request_start(self) -> None:
        self._start_wanted = True

    def request_release(self) -> None:
        self.fsm.inputs.release_requested = True

    def request_reset(self) -> None:
        self.fsm.inputs.reset_requested = True

    @property
    def state(self) -> State:
        return self.fsm.state

    @property
    def calibrated(self) -> bool:
        return self._cal_n >= self.calibration_ticks

    # -- one tick ------------------------------------------------------------------------------
    def step(self) -> None:
        """One control tick: read, compute (real-time), write, record; then advance time."""
        clock = self._clock
        be = self.backend
        fsm = self.fsm
        i = fsm.inputs
        cfg = self.cfg
        t0 = clock()
        i.tick = self.tick_index
        i.t_s = be.now_s()
        fault = ""

        # 1. read (a device error, a vanished port included, is a fault reason, never raised)
        try:
            frame = be.tactile.latest()
        except HardwareError as exc:
            frame = None
            fault = f"tactile read failed: {exc}"
        try:
            gs = be.gripper.read_state()
        except HardwareError as exc:
            gs = None
            fault = fault or f"gripper read failed: {exc}"
        try:
            pose: Pose = be.arm.read_pose()
            arm_moving = be.arm.is_moving()
        except HardwareError as exc:
            pose, arm_moving = self._last_pose, True
            fault = fault or f"arm read failed: {exc}"
        self._last_pose = pose
        t1 = clock()

        # Watchdog and device faults.
        if frame is None:
            if self.tick_index * cfg.period_s * 1000.0 > cfg.watchdog_ms:
                fault = fault or f"no tactile frame within {cfg.watchdog_ms:.0f} ms of start"
        elif (i.t_s - frame.t_s) * 1000.0 > cfg.watchdog_ms:
            fault = fault or (
                f"tactile stream stale: last frame {1000.0 * (i.t_s - frame.t_s):.0f} ms old "
                f"(watchdog {cfg.watchdog_ms:.0f} ms)"
            )
        if gs is not None and gs.error_code != 0:
            fault = fault or f"gripper reports fault code {gs.error_code}"

        # 2. features
        if frame is not None and gs is not None:
            if not self.calibrated and fsm.state is State.IDLE:
                self._calibrate(frame.counts)
            opening = self._opening_now(float(gs.opening), be.gripper.state_age_s())
            self.features.update(frame.counts, opening, pose.as_vector(self._pose))
            fsm.measured_opening = opening
            self._grip_force_n = float(gs.force_n)
        t2 = clock()

        # 3. the one call into the core
        out = self.out
        try:
            self.engine.tick(
                self.features.stability_x, self.features.policy_x, self.features.grasp_x, out
            )
        except ValueError as exc:
            fault = fault or f"bad tactile frame: {exc}"
        t3 = clock()

        # 4. guard inputs, then the state machine
        p0, p1 = float(self._pad0.sum()), float(self._pad1.sum())
        i.pad_counts = (p0, p1)
        if min(p0, p1) > cfg.contact_counts:
            if i.contact_run == 0:
                i.touch_opening = fsm.measured_opening  # where this contact run began
            i.contact_run += 1
        else:
            i.contact_run = 0
        i.touched = max(p0, p1) > cfg.contact_counts
        in_hold = fsm.state in _HOLDING
        i.lost_run = i.lost_run + 1 if in_hold and max(p0, p1) < cfg.lost_counts else 0
        # The carried-load cue: the grip law's load estimate (and, opt-in, the grounded guard).
        self._update_load_cue(p0, p1, arm_moving)
        margin = self.stability_margin()
        np.abs(self.features.delta_taxels, out=self._abs_ds)
        max_ds = float(self._abs_ds.max())
        if self._force_mode and fsm.state in _HOLDING:
            # A margin just under the threshold is no call to squeeze harder: the estimator
            # calls grasps firmer than any demonstration slightly unstable too.
            margin += cfg.margin_deadband
            if self.slip.update(
                self.features.taxels, self.features.delta_taxels, self.grip.force_n, i.load_shift_mm
            ):
                margin = min(margin, -1.0)  # a slip, whatever the estimator says
            if self.slip.reanchor:
                # The object slid in the fingers: the pads' pressure centroids sit somewhere
                # else on it now, and their offset is no load. The load estimate carries on
                # from its value before the slip.
                self._centroid_ref_mm = self._centroid_mm - self.slip.shift_at_slip
        i.margin = margin
        if margin < 0.0:
            i.unstable_run += 1
            i.stable_run = 0
        else:
            i.stable_run += 1
            i.unstable_run = 0
        i.quiet_run = i.quiet_run + 1 if max_ds < cfg.quiet_ds_counts else 0
        i.grasp_opening = float(out[3])
        i.gripper_moving = gs is not None and gs.status in _MOVING
        i.fingers_open = fsm.measured_opening >= fsm.pregrasp_opening - cfg.open_tolerance_units
        i.arm_moving = arm_moving
        i.fault_reason = fault
        # A start waits for the unloaded calibration frames.
        i.start_requested = self._start_wanted and self.calibrated
        before = fsm.state
        fsm.evaluate()
        if fsm.state is not State.IDLE:
            self._start_wanted = False
        if fsm.state is State.ADAPT and before is not State.ADAPT:
            # Floor of 0.3 N: a reading near zero would freeze the adaptation's closing.
            self._adapt_entry_force_n = max(self._grip_force_n, 0.3)
        if fsm.state is State.HOLD and not self._held_once:
            self._held_once = True
            be.on_hold()
        if self._force_mode:
            self._grip_update(before, margin)
        t4 = clock()

        # 5. control law and safety
        sp = fsm.setpoint
        st = fsm.state
        if (
            st is State.CLOSING
            and self._gentle_touch
            and sp.speed > cfg.contact_speed
            and (i.touched or 0.0 <= fsm.measured_opening <= fsm.slow_opening)
        ):
            # Final approach: touch the object slowly (see ControllerConfig.contact_speed).
            sp.speed = cfg.contact_speed
        elif self._force_mode and self.grip.active and (st in _CARRYING or st is State.LIFT):
            # Press with the grip law's force: the opening target sits a little inside the
            # measured one so that the position servo saturates at the force limit.
            sp.opening = max(fsm.opening_floor, fsm.measured_opening - cfg.press_lead_units)
            sp.force = self.grip.force_units()
        elif st is State.ADAPT and sp.adapting:
            # The paper's theta' = theta + dtheta: the policy gives the command's offset from the
            # measured opening (as the demonstrations label it); the safety layer rate-limits it.
            sp.opening = self.adapt_target()
        elif (
            st is State.RELEASE
            and not i.release_opened
            and i.ticks_in_state >= 2
            and not arm_moving
        ):
            # Open with the full force limit: a light hold's set-point could stall the fingers
            # (until now the grip kept its force while the arm placed the object).
            sp.opening, sp.speed, sp.force = fsm.pregrasp_opening, cfg.grasp_speed, cfg.force_cap
            i.release_opened = True
        cmd = self.safety.clamp(sp, st, fsm.opening_floor)
        if st is State.ADAPT and margin < 0.0 and cmd.clamped & (CLAMP_FLOOR | CLAMP_FORCE):
            self._unstable_at_limit += 1
        t5 = clock()

        # 6. write
        sent = 0
        if not sp.frozen and (
            st is not before or self._sent != (cmd.opening, cmd.speed, cmd.force)
        ):
            try:
                be.gripper.command(cmd.opening, cmd.speed, cmd.force)
                self._sent = (cmd.opening, cmd.speed, cmd.force)
                sent = 1
            except HardwareError as exc:
                i.fault_reason = f"gripper command failed: {exc}"
        if sp.arm_version != self._arm_version:
            self._arm_version = sp.arm_version
            target = be.arm_target(sp.arm_target, cfg.lift_mm)
            if target is not None:
                speed = cfg.approach_speed_mm_s if sp.arm_target == "grasp" else cfg.lift_speed_mm_s
                be.arm.move_to(target, speed / 1000.0)
        t6 = clock()

        # 7. record
        self._record(frame, gs, pose, cmd, sent, (t0, t1, t2, t3, t4, t5, t6))
        for cb in self.on_tick:
            cb(self)
        self.tick_index += 1
        be.advance(cfg.period_s)

    def _opening_now(self, read: float, age_s: float) -> float:
        """Real-time. The opening at this tick from a state ``age_s`` old: while the fingers
        close on the object, the read plus its velocity (the last two reads) times the age.
        A serial gripper's state is part of a round trip old (about 5 ms at 115200 baud), which
        at the closing speeds is a unit or two; the initial grasp is decided from the opening
        at contact, where one unit is about a tenth of a light bottle's grip. Still fingers
        (and the simulator, whose state has no age) read as they are."""
        prev, self._read_opening = self._read_opening, read
        if age_s <= 0.0 or prev < 0.0 or self.fsm.state not in _CLOSING_IN:
            return read
        return read + (read - prev) / self.cfg.period_s * age_s

    @property
    def slip_stat(self) -> float:
        """This tick's slip statistic from the skin (about 1 while still; force mode)."""
        return self.slip.stat

    # -- the two decisions a baseline controller may replace (real-time) ----------------------
    def stability_margin(self) -> float:
        """Real-time. > 0 stable, < 0 unstable; he-AGPT: the GMM score minus its threshold."""
        return float(self.out[1])

    def adapt_target(self) -> float:
        """Real-time. The opening ADAPT asks for; he-AGPT: theta + the policy's dtheta, closing
        no further once the grip force passes ``adapt_force_ratio_max`` x its value at entry."""
        target = self.fsm.measured_opening + float(self.out[2])
        sp = self.fsm.setpoint
        if (
            target < sp.opening
            and self._grip_force_n > self.cfg.adapt_force_ratio_max * self._adapt_entry_force_n
        ):
            self.adapt_force_hits += 1
            return sp.opening
        return target

    def _grip_update(self, before: State, margin: float) -> None:
        """Real-time. Feed the grip law from contact to release; start it at the first hold,
        tell it of slips (entering ADAPT, or a new unstable run while adapting)."""
        st, grip, i = self.fsm.state, self.grip, self.fsm.inputs
        if st is State.APPROACH and before is not State.APPROACH:
            grip.reset()
            return
        if st is State.LIFT and not grip.active:
            grip.start(self._grip_force_n)  # the initial grasp's force carries the lift
        if st in _CARRYING and not grip.coupled:
            grip.couple(self._grip_force_n, i.load_shift_mm)  # lifted: the load is on the pads
        new_run = i.unstable_run == self.cfg.unstable_ticks
        if st is State.ADAPT and before is not State.ADAPT:
            grip.enter_adapt()
        carrying = st is State.LIFT or st in _CARRYING
        slip = self.slip
        if slip.event and carrying:
            # The skin showed the slip: step at once, without waiting for the debounce (the
            # catch-up people make comes about 70 ms after a slip; Johansson & Westling 1984).
            grip.slip(self._grip_force_n, i.load_shift_mm, i.t_s, slip.severity(), slip.continuing)
            self._slip_step_tick = self.tick_index
        elif (
            (st is State.ADAPT and before is not State.ADAPT)
            or (new_run and (st is State.LIFT or st is State.ADAPT))
        ) and self.tick_index - self._slip_step_tick > self.cfg.unstable_ticks:
            # A debounced instability the skin's step has not already answered.
            grip.slip(self._grip_force_n, i.load_shift_mm, i.t_s)
        if st is State.ADAPT and self._policy_force and self.cfg.policy_in_adapt:
            grip.follow(self._grip_force_n + float(self.out[2]))
        if st is State.ADAPT and margin < 0.0:
            grip.tighten()
        if st is State.INITIAL_GRASP or st is State.LIFT or st in _CARRYING:
            relax = st is State.HOLD and margin >= 0.0
            grip.update(
                self.fsm.measured_opening,
                self._grip_force_n,
                i.load_shift_mm,
                relax=relax,
                still=self.slip.stat < self.cfg.slip_stat,
            )
        if st is State.INITIAL_GRASP and grip.knee_found:
            # Position control to the generator's opening: the knee caps its force limit.
            cap = grip.force_units_at(grip.cap_n)
            self.fsm.setpoint.force = min(self.fsm.setpoint.force, cap)

    def _update_load_cue(self, p0: float, p1: float, arm_moving: bool) -> None:
        """Real-time. Is the object carried? The mean pad pressure centroid (down the rows),
        filtered, against its place before the lift; counts the ticks it sits above it."""
        i, cfg, st = self.fsm.inputs, self.cfg, self.fsm.state
        if min(p0, p1) > cfg.contact_counts:
            c0 = float(np.dot(self._pad0, self._row_mm)) / p0
            c1 = float(np.dot(self._pad1, self._row_mm)) / p1
            c = 0.5 * (c0 + c1)
            if self._centroid_valid:
                self._centroid_mm += self._load_alpha * (c - self._centroid_mm)
            else:
                self._centroid_mm, self._centroid_valid = c, True
        else:
            self._centroid_valid = False  # re-seeded at the next contact
        if st is State.INITIAL_GRASP or st is State.CLOSING:
            self._centroid_ref_mm = self._centroid_mm  # the object rests on the table here
            i.load_shift_mm = 0.0
        elif self._centroid_valid:
            i.load_shift_mm = self._centroid_mm - self._centroid_ref_mm
        unloaded = (
            st in _CARRYING
            and self._centroid_valid
            and not arm_moving
            and i.load_shift_mm <= -cfg.unloaded_shift_mm
        )
        i.unloaded_run = i.unloaded_run + 1 if unloaded else 0

    def _calibrate(self, counts: np.ndarray) -> None:
        self._cal_frames[self._cal_n] = counts
        self._cal_n += 1
        if self._cal_n == self.calibration_ticks:
            try:
                cal = Calibration.fit(self._cal_frames, min_frames=self.calibration_ticks)
            except ValueError as exc:
                self.fsm.inputs.fault_reason = f"tactile calibration failed: {exc}"
                return
            self.features.set_calibration(cal)
            self.slip.calibrate(cal)

    def _record(
        self, frame: Any, gs: Any, pose: Pose, cmd: Any, sent: int, t: tuple[int, ...]
    ) -> None:
        log = self.log
        if log.full:
            return
        k = log.n
        f, n = log.f64, log.i64
        f["timestamp"][k] = self.fsm.inputs.t_s
        n["frame_index"][k] = self.tick_index
        if frame is not None:
            log.tactile[k] = frame.counts
            n["observation.tactile_seq"][k] = frame.seq
            n["observation.tactile_t_us"][k] = frame.t_us
        if gs is not None:
            f["observation.opening"][k] = gs.opening
            f["observation.force"][k] = gs.force
            f["observation.force_n"][k] = gs.force_n
            n["observation.gripper_status"][k] = int(gs.status)
            n["observation.error_code"][k] = gs.error_code
        log.pose[k] = self._pose
        out = self.out
        f["core.score"][k] = out[0]
        f["core.margin"][k] = out[1]
        f["core.policy_dtheta"][k] = out[2]
        f["core.grasp_opening"][k] = out[3]
        f["setpoint.opening"][k] = self.fsm.setpoint.opening
        n["action.opening"][k] = cmd.opening
        n["action.speed"][k] = cmd.speed
        n["action.force"][k] = cmd.force
        n["action.sent"][k] = sent
        n["safety.clamped"][k] = cmd.clamped
        n["fsm.state"][k] = STATE_CODES[self.fsm.state]
        n["arm.moving"][k] = int(self.fsm.inputs.arm_moving)
        t0, t1, t2, t3, t4, t5, t6 = t
        f["timing.read_us"][k] = (t1 - t0) / 1e3
        f["timing.features_us"][k] = (t2 - t1) / 1e3
        f["timing.core_us"][k] = (t3 - t2) / 1e3
        f["timing.fsm_us"][k] = (t4 - t3) / 1e3
        f["timing.safety_us"][k] = (t5 - t4) / 1e3
        f["timing.write_us"][k] = (t6 - t5) / 1e3
        f["timing.compute_us"][k] = (t5 - t1) / 1e3
        if log.sim_columns:
            truth = self.backend.truth()
            for name in log.sim_columns:
                f[name][k] = truth[name]
            carried = truth.get("sim.contact", 0.0) > 0.5 and not truth.get("sim.on_table", 0.0)
            if self.fsm.state in _HOLDING and carried:
                mass = truth.get("sim.mass_g")
                intact = not truth.get("sim.dropped", 0.0) and not truth.get("sim.crushed", 0.0)
                if mass is not None and intact:
                    self._max_mass_held_g = max(self._max_mass_held_g or 0.0, mass)
        log.n = k + 1

    # -- whole episodes -------------------------------------------------------------------------
    def run(
        self,
        duration_s: float,
        *,
        release_at_s: float | None = None,
        stop: Callable[[Controller], bool] | None = None,
    ) -> EpisodeSummary:
        """Start a grasp, run until it ends (placed, dropped, fault) or ``duration_s`` passes;
        request the release at ``release_at_s`` (None: hold to the end)."""
        self.backend.connect()
        self.request_start()
        t_end = self.backend.now_s() + duration_s
        started = False
        try:
            while self.backend.now_s() < t_end and not self.log.full:
                if release_at_s is not None and self.backend.now_s() >= release_at_s:
                    self.request_release()
                self.step()
                started = started or self.fsm.state is not State.IDLE
                if started and self.fsm.state is State.IDLE:
                    break  # placed or dropped
                if stop is not None and stop(self):
                    break
        finally:
            self.leave_safe()
        return self.summary()

    def leave_safe(self) -> None:
        """Leave the gripper safe: stop adapting and keep what is held (no new motion)."""
        self.fsm.setpoint.adapting = False

    def summary(self) -> EpisodeSummary:
        """The episode as the log shows it (see :func:`agpt.control.summary.summarize`)."""
        e = self.engine
        return summarize(
            self.log,
            self.fsm.history,
            self.fsm.state,
            adapt_count=self.fsm.adapt_count,
            fault_reason=self.fsm.fault_reason,
            max_mass_held_g=self._max_mass_held_g,
            unstable_at_limit_s=self._unstable_at_limit * self.cfg.period_s,
            clamp_counts={
                "floor": self.safety.floor_hits,
                "force": self.safety.force_hits,
                "rate": self.safety.rate_hits,
                "adapt_force": self.adapt_force_hits,
            },
            placeholder_models=any(m.is_placeholder for m in (e.stability, e.policy, e.grasp)),
            period_s=self.cfg.period_s,
            backend_overruns=int(getattr(self.backend, "overruns", 0)),
            link=dict(getattr(self.backend, "link_stats", dict)()),
        )

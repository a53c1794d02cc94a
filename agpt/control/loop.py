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
from agpt.control.grip_drive import ForceDrive
from agpt.control.load import LoadCue
from agpt.control.runlog import TIMING_STAGES, TickLog
from agpt.control.safety import CLAMP_FLOOR, CLAMP_FORCE, Command, SafetyLayer, tactile_watchdog
from agpt.control.shell import GripShell
from agpt.control.slip import SkinSlip
from agpt.control.states import STATE_CODES, State
from agpt.control.summary import EpisodeSummary, summarize
from agpt.core import ModelError, TickEngine
from agpt.features import FeaturePipeline
from agpt.hardware.base import (
    N_TAXELS,
    UNITS_MAX,
    GripperState,
    GripperStatus,
    Pose,
    TactileFrame,
)
from agpt.hardware.errors import HardwareError
from agpt.hardware.tactile import Calibration
from agpt.layout import GRIP_OUTPUTS, engine_layout
from agpt.profiles import EG2_SIM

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
        # The models decide the layout: the stability vector (the paper's X, or X with the
        # skin's change) and the policy's step (the paper's, or with the grip inputs);
        # load_engine has checked their feature names against it.
        self.features = FeaturePipeline(
            layout=engine_layout(engine.stability.dim, engine.policy.d_in)
        )
        self.fsm = GraspMachine(self.cfg)
        self.safety = SafetyLayer(self.cfg)
        self.out = np.zeros(TickEngine.OUT_SIZE)
        gripper = backend.gripper
        self.fsm.stroke_mm = float(gripper.stroke_mm)
        # Only the object's width is known (a camera gives it): every object is touched the same
        # way (ControllerConfig.contact_speed) and its crush limit is sensed (GripLaw's knee).
        self._gentle_touch = object_width_mm is not None
        max_force_n = getattr(gripper, "max_force_n", EG2_SIM.max_force_n)
        self.grip = GripLaw(self.cfg, float(max_force_n), float(gripper.stroke_mm))
        # Without adaptation the hold keeps the initial grasp's opening (the paper's "without").
        self._force_mode = self.cfg.grip_mode in ("force", "policy") and self.cfg.adapt
        # The learned grip: the policy's grip-force set-point inside the safety shell.
        self._policy_grip = self.cfg.grip_mode == "policy" and self.cfg.adapt
        self.shell = GripShell(self.cfg, float(max_force_n), float(gripper.stroke_mm))
        if self._policy_grip and (engine.policy.outputs or []) != list(GRIP_OUTPUTS):
            raise ModelError(
                f"{engine.policy.path}: grip_mode='policy' needs a policy that predicts "
                f"{GRIP_OUTPUTS[0]} (agpt-train dagger); this one predicts "
                f"{engine.policy.outputs or ['dtheta']}"
            )
        self.slip = SkinSlip(self.cfg, N_TAXELS)  # the skin's slip statistic (force mode, probe)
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
        # Per-pad views of the calibrated taxels, made once (slicing per tick makes objects).
        self._pad0 = self.features.taxels[: N_TAXELS // 2]
        self._pad1 = self.features.taxels[N_TAXELS // 2 :]
        self.load = LoadCue(self.cfg, self._pad0, self._pad1)
        self.drive = ForceDrive(self.cfg, self.grip, self.slip, self.load, self._policy_force)
        self._sent: tuple[int, int, int] | None = None
        self._arm_version = 0
        self._held_once = False
        self._grip_force_n = 0.0  # the gripper's force reading this tick
        self._read_opening = -1.0  # the opening as the gripper reported it last tick
        self._press_from = -1.0  # the measured opening the press target was last set from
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
        fault = fault or tactile_watchdog(frame, i.t_s, self.tick_index, cfg)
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

        # The carried-load cue (the grip law's load estimate, the learned grip's load input and,
        # opt-in, the grounded guard), from this tick's taxels, before the core reads them.
        p0, p1 = float(self._pad0.sum()), float(self._pad1.sum())
        self.load.update(i, fsm.state, p0, p1, arm_moving)
        shell = self.shell
        self.features.set_grip_inputs(self.load.raw_shift_mm, shell.anchor_shift_mm, shell.anchor_n)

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
        holding = fsm.state in _HOLDING
        i.count_contact(p0, p1, fsm.measured_opening, holding, cfg.contact_counts, cfg.lost_counts)
        margin = self.stability_margin()
        np.abs(self.features.delta_taxels, out=self._abs_ds)
        max_ds = float(self._abs_ds.max())
        if self._policy_grip and holding:
            margin += cfg.margin_deadband  # the estimator calls firm grasps slightly unstable
        elif self._force_mode and holding:
            margin = self.drive.margin(
                margin, self.features.taxels, self.features.delta_taxels, i.load_shift_mm
            )
        i.count_margin(margin, max_ds, cfg.quiet_ds_counts)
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
        if self._policy_grip:
            self._update_shell(before, float(out[2]))
        elif self._force_mode:
            self.drive.update(fsm, before, margin, self._grip_force_n, self.tick_index, out)
        t4 = clock()

        # 5. control law and safety
        sp = fsm.setpoint
        st = fsm.state
        pressing = False
        if (
            st is State.CLOSING
            and self._gentle_touch
            and sp.speed > cfg.contact_speed
            and (i.touched or 0.0 <= fsm.measured_opening <= fsm.slow_opening)
        ):
            # Final approach: touch the object slowly (see ControllerConfig.contact_speed).
            sp.speed = cfg.contact_speed
        elif self._force_mode and self._grip_active() and (st in _CARRYING or st is State.LIFT):
            # Press with the grip law's force: the opening target sits a little inside the
            # measured one so that the position servo saturates at the force limit. It moves
            # only once the fingers have moved press_hysteresis_units from where it was set:
            # following every one-unit flicker of the reading, the target flickered too, and
            # where the servo does not saturate (a stiff object held hard) the force followed
            # it frame by frame, a change of the taxels the slip statistic reads as a slip
            # that never ends (a wine bottle held at 10 N stayed in ADAPT).
            read = fsm.measured_opening
            if self._press_from < 0.0 or abs(read - self._press_from) >= cfg.press_hysteresis_units:
                self._press_from = read
            sp.opening = max(fsm.opening_floor, self._press_from - cfg.press_lead_units)
            sp.force = self.shell.force_units() if self._policy_grip else self.grip.force_units()
            pressing = True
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
        if not pressing:
            self._press_from = -1.0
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
        self._record(frame, gs, cmd, sent, (t0, t1, t2, t3, t4, t5, t6))
        for cb in self.on_tick:
            cb(self)
        self.tick_index += 1
        be.advance(cfg.period_s)

    def _grip_active(self) -> bool:
        """Real-time. The force channel's grip has started (the lift): the law's or the shell's."""
        return self.shell.active if self._policy_grip else self.grip.active

    def _update_shell(self, before: State, policy_out: float) -> None:
        """Real-time. The learned grip: reset at the approach, the crush fit from the initial
        grasp's squeeze, the probe in the lift, then the policy's output ``policy_out`` (the
        grip over the probe's anchor force)."""
        fsm, shell = self.fsm, self.shell
        st = fsm.state
        if st is State.APPROACH and before is not State.APPROACH:
            shell.reset()
        elif st is State.INITIAL_GRASP:
            sp_n = fsm.setpoint.force * shell.max_force_n / UNITS_MAX
            shell.watch(fsm.measured_opening, self._grip_force_n, sp_n)
            if shell.crush.knee_found:  # the knee caps the initial grasp's force limit
                cap = shell.crush.force_units_at(shell.cap_n)
                fsm.setpoint.force = min(fsm.setpoint.force, cap)
        elif st is State.LIFT or st in _CARRYING:
            if not shell.active:
                shell.start(self._grip_force_n)
            # The skin's slip statistic, the grip law's (agpt.control.slip).
            stat = self.slip.measure(self.features.taxels, self.features.delta_taxels)
            shell.update(
                shell.ask_n(policy_out),
                fsm.measured_opening,
                self._grip_force_n,
                skin_stat=stat,
                shift_mm=self.load.raw_shift_mm,
                lifting=st is State.LIFT,
            )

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
        """This tick's slip statistic from the skin (about 1 while still; force and policy
        mode)."""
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
        self,
        frame: TactileFrame | None,
        gs: GripperState | None,
        cmd: Command,
        sent: int,
        t: tuple[int, int, int, int, int, int, int],
    ) -> None:
        """Real-time. The tick's row; on the simulator also the heaviest mass held intact."""
        log, fsm = self.log, self.fsm
        if log.full:
            return
        truth = self.backend.truth() if log.sim_columns else None
        log.record(
            fsm.inputs.t_s,
            self.tick_index,
            frame,
            gs,
            self._pose,
            self.out,
            fsm.setpoint.opening,
            cmd,
            sent,
            STATE_CODES[fsm.state],
            fsm.inputs.arm_moving,
            t,
            truth,
        )
        if truth is not None:
            carried = truth.get("sim.contact", 0.0) > 0.5 and not truth.get("sim.on_table", 0.0)
            if fsm.state in _HOLDING and carried:
                mass = truth.get("sim.mass_g")
                intact = not truth.get("sim.dropped", 0.0) and not truth.get("sim.crushed", 0.0)
                if mass is not None and intact:
                    self._max_mass_held_g = max(self._max_mass_held_g or 0.0, mass)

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

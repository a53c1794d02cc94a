"""grip_mode "force": the skin's slip and the grip law, fed tick by tick from the state machine.

The loop owns the tick; this is what the force channel makes of it (docs/controller.md, "Grip"):
the slip statistic overrides the stability margin while the object is held, and the grip law
(:class:`~agpt.control.grip.GripLaw`) is started, coupled to the load, stepped on slips and
updated from contact to release.

Real-time: both methods run every tick and allocate nothing.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from agpt.control.config import ControllerConfig
from agpt.control.fsm import GraspMachine
from agpt.control.grip import GripLaw
from agpt.control.load import LoadCue
from agpt.control.slip import SkinSlip
from agpt.control.states import State

F64 = npt.NDArray[np.float64]

_CARRYING = frozenset({State.HOLD, State.ADAPT})  # lifted: the pads should carry the weight


class ForceDrive:
    """The grip law and the skin's slip between the state machine and the force set-point."""

    def __init__(
        self,
        cfg: ControllerConfig,
        grip: GripLaw,
        slip: SkinSlip,
        load: LoadCue,
        policy_force: bool,
    ) -> None:
        """``policy_force``: the policy predicts grip decisions (dforce_n), which steer the
        level in ADAPT."""
        self.cfg = cfg
        self.grip = grip
        self.slip = slip
        self.load = load
        self.policy_force = policy_force
        self._slip_step_tick = -(10**9)  # the tick of the grip's last step on a skin slip

    def margin(self, margin: float, taxels: F64, delta_taxels: F64, shift_mm: float) -> float:
        """Real-time. The stability margin while held, with the skin's slip statistic over it."""
        # A margin just under the threshold is no call to squeeze harder: the estimator calls
        # grasps firmer than any demonstration slightly unstable too.
        margin += self.cfg.margin_deadband
        if self.cfg.easing_is_stable and self.grip.easing:
            # The grip is coming down because the sensors show less load than it holds for (a
            # pull has ended): by Coulomb that grasp is firmer than what it carries, so only
            # the skin's slip below may call it unstable. The estimator calls grasps firmer
            # than any demonstration unstable: after the suite's 4 W pull the perfume bottle,
            # held at several times what it then needed, stayed in ADAPT to the end of the run
            # while its grip eased.
            margin = max(margin, 0.0)
        slip = self.slip
        rigid = not self.grip.wall_gives()
        if slip.update(taxels, delta_taxels, self.grip.force_n, shift_mm, rigid):
            margin = min(margin, -1.0)  # a slip, whatever the estimator says
        if slip.reanchor:
            # Unless the load left: the load cue stood well above its noise before the "slip"
            # and has fallen to less than half of it once the skin is still (a pull that
            # ended), so nothing tore the grip. Read as a slip it stepped the grip up, set a
            # trend from the slip before, and the re-anchoring held the pull's load in the
            # estimate: a wine bottle went to 20 N after a 4 W pull.
            cfg = self.cfg
            unloaded = (
                cfg.unload_shift_mm > 0.0
                and slip.shift_at_slip >= cfg.unload_shift_mm
                and shift_mm < cfg.unload_fraction * slip.shift_at_slip
                and self.grip.unload()
            )
            if not unloaded:
                # The object slid in the fingers: the load estimate carries on from its value
                # before the slip.
                self.grip.keep_slip()
                self.load.reanchor(slip.shift_at_slip)
        return margin

    def update(
        self,
        fsm: GraspMachine,
        before: State,
        margin: float,
        force_n: float,
        tick: int,
        core_out: F64,
    ) -> None:
        """Real-time. Feed the grip law from contact to release (``force_n``: the gripper's
        reading this tick; ``core_out``: the core's outputs, the policy's at index 2); start it
        at the first hold, tell it of slips (entering ADAPT, or a new unstable run while
        adapting)."""
        st, grip, i, cfg = fsm.state, self.grip, fsm.inputs, self.cfg
        if st is State.APPROACH and before is not State.APPROACH:
            grip.reset()
            self.slip.reset()  # a slip still going on from the last grasp is not this one's
            return
        if st is State.LIFT and not grip.active:
            grip.start(force_n)  # the initial grasp's force carries the lift
        if st in _CARRYING and not grip.coupled:
            grip.couple(force_n, i.load_shift_mm)  # lifted: the load is on the pads
        new_run = i.unstable_run == cfg.unstable_ticks
        if st is State.ADAPT and before is not State.ADAPT:
            grip.enter_adapt()
        carrying = st is State.LIFT or st in _CARRYING
        slip = self.slip
        if slip.event and carrying:
            # The skin showed the slip: step at once, without waiting for the debounce (the
            # catch-up people make comes about 70 ms after a slip; Johansson & Westling 1984).
            grip.slip(force_n, i.load_shift_mm, i.t_s, slip.severity(), slip.continuing)
            self._slip_step_tick = tick
        elif (
            (st is State.ADAPT and before is not State.ADAPT)
            or (new_run and (st is State.LIFT or st is State.ADAPT))
        ) and tick - self._slip_step_tick > cfg.unstable_ticks:
            # A debounced instability the skin's step has not already answered.
            grip.estimator_slip(force_n, i.load_shift_mm, i.t_s)
        if st is State.ADAPT and self.policy_force and cfg.policy_in_adapt:
            grip.follow(force_n + float(core_out[2]))
        if st is State.ADAPT and margin < 0.0:
            grip.tighten()
        if st is State.INITIAL_GRASP or st is State.LIFT or st in _CARRYING:
            relax = st is State.HOLD and margin >= 0.0
            grip.update(
                fsm.measured_opening,
                force_n,
                i.load_shift_mm,
                relax=relax,
                still=slip.stat < cfg.slip_stat,
            )
        if st is State.INITIAL_GRASP and grip.knee_found:
            # Position control to the generator's opening: the knee caps its force limit.
            cap = grip.force_units_at(grip.cap_n)
            fsm.setpoint.force = min(fsm.setpoint.force, cap)

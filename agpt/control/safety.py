"""The safety layer: every command passes through :meth:`SafetyLayer.clamp` before it is sent.

* grip force never above the configured cap;
* opening never below the floor set at contact (object width minus the allowed squeeze), so the
  gripper cannot crush what it holds;
* opening corrections rate-limited while holding and adapting;
* all values inside the device's 0..1000 range.

The tactile watchdog (:func:`tactile_watchdog`) names a stream gone stale, which faults the tick.

It reports what it clamped, so that a hold which stays unstable with the policy pushing against a
limit is visible in the log and the summary instead of hidden.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from agpt.control.config import ControllerConfig
from agpt.control.fsm import Setpoint
from agpt.control.states import State
from agpt.hardware.base import UNITS_MAX, TactileFrame

# States in which the fingers hold the object: the floor and the rate limit apply.
_GRASPING = frozenset({State.INITIAL_GRASP, State.LIFT, State.HOLD, State.ADAPT})
_RATE_LIMITED = frozenset({State.HOLD, State.ADAPT})

CLAMP_FORCE = 1
CLAMP_FLOOR = 2
CLAMP_RATE = 4


@dataclass(slots=True)
class Command:
    """The command as it will be sent (and logged)."""

    opening: int = UNITS_MAX
    speed: int = 500
    force: int = 100
    clamped: int = 0  # CLAMP_* bits of what the safety layer changed this tick


class SafetyLayer:
    def __init__(self, cfg: ControllerConfig) -> None:
        self.cfg = cfg
        self.command = Command()
        self._last_opening: float = float(UNITS_MAX)
        self.floor_hits = 0
        self.force_hits = 0
        self.rate_hits = 0

    def reset(self, opening: float) -> None:
        self._last_opening = float(opening)

    def clamp(self, sp: Setpoint, state: State, floor: float) -> Command:
        """Real-time. The set-point made safe, written into (and returned as) ``self.command``."""
        c = self.cfg
        cmd = self.command
        bits = 0
        opening = sp.opening
        if state in _RATE_LIMITED:
            step = opening - self._last_opening
            if step > c.max_dtheta_per_tick:
                opening, bits = self._last_opening + c.max_dtheta_per_tick, bits | CLAMP_RATE
            elif step < -c.max_dtheta_per_tick:
                opening, bits = self._last_opening - c.max_dtheta_per_tick, bits | CLAMP_RATE
        if state in _GRASPING and opening < floor:
            opening, bits = floor, bits | CLAMP_FLOOR
        force = sp.force
        if force > c.force_cap:
            force, bits = c.force_cap, bits | CLAMP_FORCE
        opening = min(float(UNITS_MAX), max(0.0, opening))
        if bits & CLAMP_FLOOR:
            self.floor_hits += 1
        if bits & CLAMP_FORCE:
            self.force_hits += 1
        if bits & CLAMP_RATE:
            self.rate_hits += 1
        self._last_opening = opening
        # A clamped set-point is pulled back too, so the policy's corrections do not wind up
        # beyond a limit the gripper will never be sent.
        sp.opening = opening
        if state is State.INITIAL_GRASP:
            # The device takes whole units and on glass one unit is about 0.5 N: round the
            # generator's opening towards the firmer grip (a drop at the lift is the worse
            # error), but never past the floor.
            # The set-point takes the whole value too, so the lift and the hold keep it.
            q = math.floor(opening)
            cmd.opening = math.ceil(floor) if q < floor <= opening else q
            sp.opening = self._last_opening = float(cmd.opening)
        else:
            cmd.opening = round(opening)
        cmd.speed = min(UNITS_MAX, max(1, sp.speed))
        cmd.force = min(UNITS_MAX, max(1, force))
        cmd.clamped = bits
        return cmd


def tactile_watchdog(frame: TactileFrame | None, t_s: float, tick: int, c: ControllerConfig) -> str:
    """Real-time. The watchdog's fault reason at ``t_s`` with the newest ``frame`` (None: none
    yet), "" when the stream is fresh. Formats a string only on a fault."""
    if frame is None:
        if tick * c.period_s * 1000.0 > c.watchdog_ms:
            return f"no tactile frame within {c.watchdog_ms:.0f} ms of start"
    elif (t_s - frame.t_s) * 1000.0 > c.watchdog_ms:
        return (
            f"tactile stream stale: last frame {1000.0 * (t_s - frame.t_s):.0f} ms old "
            f"(watchdog {c.watchdog_ms:.0f} ms)"
        )
    return ""

"""The simulated arm: a mocap target moved along straight lines at a given speed.

The position follows a smoothstep from start to end, the orientation a shortest-arc slerp. The
world reads the commanded target every physics step while the arm moves (:meth:`SimArm.target_at`,
:attr:`SimArm.move_end_s`) and writes it into the mocap body.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from agpt.hardware.base import ArmPose, Pose
from agpt.sim.host import SimHost

F64 = npt.NDArray[np.float64]


def _slerp(q0: F64, q1: F64, s: float) -> F64:
    """Spherical interpolation of unit quaternions (w, x, y, z), shortest arc."""
    dot = float(q0 @ q1)
    if dot < 0.0:
        q1, dot = -q1, -dot
    if dot > 0.9995:
        q = q0 + s * (q1 - q0)
    else:
        theta = math.acos(dot)
        q = (math.sin((1.0 - s) * theta) * q0 + math.sin(s * theta) * q1) / math.sin(theta)
    return np.asarray(q / np.linalg.norm(q), dtype=np.float64)


class SimArm(ArmPose):
    """The arm: a mocap target, moved along straight lines at a given speed (orientation slerp)."""

    def __init__(self, world: SimHost) -> None:
        self._w = world
        m = world.model
        self._body = m.body("gripper").id
        self._mocap = int(m.body_mocapid[m.body("arm_target").id])
        self._start_pos = world.data.mocap_pos[self._mocap].copy()
        self._end_pos = self._start_pos.copy()
        self._start_quat = world.data.mocap_quat[self._mocap].copy()
        self._end_quat = self._start_quat.copy()
        self._t0 = 0.0
        self._t1 = 0.0
        self._delta = np.zeros(3)  # end - start
        self._quat_const: F64 | None = self._end_quat  # the slerp when it does not depend on s
        self._gen = 0  # counts move_to() calls (the world caches the static target per move)

    def read_pose(self) -> Pose:
        d = self._w.data
        return Pose(
            t_s=self._w.t_s,
            position_m=d.xpos[self._body].copy(),
            quat_wxyz=d.xquat[self._body].copy(),
        )

    def move_to(self, target: Pose, speed_m_s: float) -> None:
        if speed_m_s <= 0.0:
            raise ValueError(f"speed_m_s={speed_m_s} must be > 0")
        t = self._w.t_s
        self._start_pos, self._start_quat = self.nominal(t)
        self._end_pos = np.asarray(target.position_m, dtype=np.float64).copy()
        q = np.asarray(target.quat_wxyz, dtype=np.float64)
        self._end_quat = q / np.linalg.norm(q)
        dist = float(np.linalg.norm(self._end_pos - self._start_pos))
        self._t0 = t
        self._t1 = t + max(dist / speed_m_s, 1e-9)
        self._delta = self._end_pos - self._start_pos
        q0, q1 = self._start_quat, self._end_quat
        # Same start and end orientation: _slerp takes its lerp branch and returns
        # (q0 + s * 0) / |q0| for every s, so compute it once.
        same = bool(np.array_equal(q0, q1)) and float(q0 @ q0) > 0.9995
        self._quat_const = _slerp(q0, q1, 0.0) if same else None
        self._gen += 1

    @property
    def move_end_s(self) -> float:
        """When the present move reaches its target (s); from then on the target is at rest."""
        return self._t1

    @property
    def move_count(self) -> int:
        """How many moves were commanded: changes with every :meth:`move_to`."""
        return self._gen

    def is_moving(self) -> bool:
        return self._w.t_s < self._t1

    def nominal(self, t_s: float) -> tuple[F64, F64]:
        """The commanded (shake-free) target pose at ``t_s``."""
        pos, quat = self.target_at(t_s)
        return pos.copy(), quat.copy()

    def target_at(self, t_s: float) -> tuple[F64, F64]:
        """:meth:`nominal` without the copies: the arrays may be internal, read them only."""
        if t_s >= self._t1:
            return self._end_pos, self._end_quat
        s = (t_s - self._t0) / (self._t1 - self._t0)
        s = s * s * (3.0 - 2.0 * s)  # smoothstep: no infinite acceleration at the ends
        pos = self._start_pos + s * self._delta
        if self._quat_const is not None:
            return pos, self._quat_const
        return pos, _slerp(self._start_quat, self._end_quat, s)

"""What a simulated device sees of its world: the MuJoCo model and data, the physics settings and
the simulation clock.

:class:`agpt.sim.world.SimWorld` satisfies :class:`SimHost`; the devices (gripper, arm, tactile
stream) take a ``SimHost`` so that they need not import the world that owns them.
"""

from __future__ import annotations

from typing import Any, Protocol

from agpt.sim.model import PhysicsConfig


class SimHost(Protocol):
    """The part of the world a simulated device reads."""

    model: Any  # mujoco.MjModel
    data: Any  # mujoco.MjData
    physics: PhysicsConfig

    @property
    def t_s(self) -> float:
        """Simulation time now (s)."""
        ...

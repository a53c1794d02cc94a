"""agpt.sim: MuJoCo simulator of the gripper, its two 4x4 taxel pads, the arm and the objects.

Quick use::

    from agpt.sim import load_scenario, make_world
    world = make_world(load_scenario("agpt/sim/scenarios/pour_wine.toml"), scripted_grip=False)
    while world.t_s < 8.0:
        frame = world.tactile.latest()          # TactileSensor
        state = world.gripper.read_state()      # Gripper
        pose = world.arm.read_pose()            # ArmPose
        world.gripper.command(opening, speed, force)
        world.tick()                            # one 1/160 s frame of physics
        truth = world.truth()                   # simulator truth: sim.* columns only

Heavy imports (mujoco) happen on first use of this package, never on ``import agpt``.
"""

from agpt.sim.arm import SimArm
from agpt.sim.catalog import (
    ObjectSpec,
    cylinder_spec,
    load_builtin_objects,
    load_objects,
    parse_objects,
    resolve_objects,
)
from agpt.sim.disturbances import Pour, Push, Shake, Twist, Vibration
from agpt.sim.gripper import GripperConfig, GripperFault, SimGripper
from agpt.sim.model import PhysicsConfig
from agpt.sim.scenario import Scenario, ScenarioDriver, load_scenario, make_world, parse_scenario
from agpt.sim.skin import SkinConfig, SkinModel, pressure_centroid_mm
from agpt.sim.tactile import SimTactile, TactileConfig
from agpt.sim.truth import SimTruth, TruthConfig
from agpt.sim.validation import CatalogError, ScenarioError, SimConfigError
from agpt.sim.world import SimWorld

__all__ = [
    "CatalogError",
    "GripperConfig",
    "GripperFault",
    "ObjectSpec",
    "PhysicsConfig",
    "Pour",
    "Push",
    "Scenario",
    "ScenarioDriver",
    "ScenarioError",
    "Shake",
    "SimArm",
    "SimConfigError",
    "SimGripper",
    "SimTactile",
    "SimTruth",
    "SimWorld",
    "SkinConfig",
    "SkinModel",
    "TactileConfig",
    "TruthConfig",
    "Twist",
    "Vibration",
    "cylinder_spec",
    "load_builtin_objects",
    "load_objects",
    "load_scenario",
    "make_world",
    "parse_objects",
    "parse_scenario",
    "pressure_centroid_mm",
    "resolve_objects",
]

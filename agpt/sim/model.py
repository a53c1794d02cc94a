"""MJCF for one trial: table, object, and the gripper (arm target, base, 2 fingers, 2 pads).

Layout (world frame, metres): table top at z = 0; object centred at the origin, standing on the
table; grip axis = x (finger 0 at -x, finger 1 at +x); pad columns along +y, rows top to bottom
(-z). The arm is a mocap target welded (soft weld) to a free gripper base: moving the mocap body
directly would teleport the pads, and friction -- a velocity constraint -- would not see that
motion (measured: the pads slid off a held object), so the base must have a real velocity.

Each finger is a carriage on a slide joint driven by the motor: an integrator-dynamics actuator
whose activation is the position set-point (ramped at the commanded speed, clamped at the target
by ``actrange``), a stiff position servo, and ``forcerange`` = the commanded force limit. The pad
rides on the carriage through a second slide joint with a spring: the series stiffness of the
object's wall and the pad skin, so a position-controlled squeeze gives force = stiffness x
squeeze as on the real gripper, and the measured opening (carriage) differs from the pad gap.

Each pad is a 4x4 grid of sphere "domes" (one MuJoCo contact each). Boxes were tried: box-box
pairs give up to 8 contacts per taxel and ran 10x slower, a single box per pad gives no map.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from agpt.profiles import PAD_4X4, PadProfile
from agpt.sim.catalog import ObjectSpec


@dataclass(frozen=True, slots=True)
class PhysicsConfig:
    """MuJoCo settings and the mechanical parameters of the rig (see docs/simulator.md)."""

    # 1/640 s: about 1.5 ms (docs/simulator.md, MuJoCo settings) and exactly 4 steps per 160 Hz
    # tactile frame.
    timestep_s: float = 1.0 / 640.0
    noslip_iterations: int = 1  # 1-3 (docs/simulator.md); 1 is 1.5x faster and within 5 % (tests)
    impratio: float = 10.0
    # Newton solver tolerance. MuJoCo's default 1e-8 took 3.0 iterations per step on the
    # pour_wine trial, 1e-7 takes 2.2 (physics -25 %) with the same slip, creep and drop figures
    # (docs/simulator.md, "MuJoCo settings").
    solver_tolerance: float = 1e-7
    contact_timeconst_s: float = 0.005  # >= 2 timesteps (MuJoCo clamps below)
    weld_timeconst_s: float = 0.01
    skin_stiffness_n_per_mm: float = PAD_4X4.skin_stiffness_n_per_mm  # both skins, across
    pad_mass_kg: float = 0.04
    carriage_mass_kg: float = 0.05
    base_mass_kg: float = 0.45
    servo_kp_n_per_m: float = 2.0e4  # finger position servo stiffness (0.5 mm lag at 10 N)
    # Light damping: it eats into the force limit, and at 1 N a heavier one capped free speed.
    servo_kv_n_s_per_m: float = 20.0
    # Gearbox/drive friction as joint damping: outside the force clamp (so it still damps a
    # stalled finger) and implicit in implicitfast. 10 N s/m: 100 mm/s free speed at 1 N.
    finger_damping_n_s_per_m: float = 10.0
    pad_travel_mm: float = 15.0  # how far a pad may be pushed back into its spring
    taxel_radius_mm: float = 2.4
    table_friction: float = 0.6


def pad_spring_n_per_m(obj: ObjectSpec, cfg: PhysicsConfig) -> float:
    """Per-pad spring: object wall and skins in series across the grip = 2 springs in series.

    The initial (small-squeeze) stiffness; a wall with a crush force softens past it
    (:class:`WallCurve`)."""
    across = 1.0 / (1.0 / obj.wall_stiffness_n_per_mm + 1.0 / cfg.skin_stiffness_n_per_mm)
    return 2.0 * across * 1000.0


@dataclass(frozen=True, slots=True)
class WallShape:
    """Shape of a thin wall's force against squeeze under two opposed pads (docs/simulator.md).

    A thin-walled shell (PET or HDPE bottle, paperboard can) loaded across by two small pads is
    linear at first, then softens as the load spreads into bending of the shell, reaches a limit
    load and snaps through into a dent, after which it carries much less (the limit-point
    behaviour of shells under concentrated loads; Calladine, *Theory of Shell Structures*, 1983,
    ch. 13 and 18; Yamaki, *Elastic Stability of Circular Cylindrical Shells*, 1984). The curve
    here is that shape with the catalog's ``wall_stiffness_n_per_mm`` as the initial slope and
    its ``crush_force_n`` as the limit load:

    * up to the peak, F = F_peak (2u - u^2) with u = squeeze / x_peak and x_peak = 2 F_peak / k0
      (a parabola: slope k0 at zero, k0·sqrt(1 - F/F_peak) on the way, zero at the peak);
    * past the peak the wall dents: F falls linearly to ``dented_fraction`` x F_peak over
      ``dent_u`` x x_peak, then stays there.

    The shape numbers are documented defaults, not fitted to a measured object.
    """

    dented_fraction: float = 0.3
    dent_u: float = 0.5


class WallCurve:
    """Force across the grip against pad deflection for one object: the wall's curve in series
    with the (linear) skins, tabulated once per trial. Rigid objects (no crush force) are linear.
    """

    def __init__(
        self, obj: ObjectSpec, cfg: PhysicsConfig, shape: WallShape | None = None, n: int = 400
    ) -> None:
        sh = shape or WallShape()
        self.k0_n_per_mm = obj.wall_stiffness_n_per_mm
        self.k_skin_n_per_mm = cfg.skin_stiffness_n_per_mm
        self.peak_n = obj.crush_force_n
        self.linear = obj.crush_force_n is None
        if self.peak_n is None:
            self.x_peak_mm = math.inf
            self.pad_mm = self.wall_mm = self.force_n = [0.0, 1.0]
            return
        self.x_peak_mm = 2.0 * self.peak_n / self.k0_n_per_mm
        u_max = 1.0 + sh.dent_u + 2.0
        wall_mm, force_n, pad_mm = [], [], []
        for j in range(n + 1):
            u = u_max * j / n
            if u <= 1.0:
                f = self.peak_n * (2.0 * u - u * u)
            elif u <= 1.0 + sh.dent_u:
                f = self.peak_n * (1.0 - (1.0 - sh.dented_fraction) * (u - 1.0) / sh.dent_u)
            else:
                f = self.peak_n * sh.dented_fraction
            xw = u * self.x_peak_mm
            wall_mm.append(xw)
            force_n.append(f)
            # Each pad's spring takes half the squeeze across the grip (wall + both skins).
            pad_mm.append(0.5 * (xw + f / self.k_skin_n_per_mm))
        self.wall_mm, self.force_n, self.pad_mm = wall_mm, force_n, pad_mm

    def wall_peak_pad_mm(self) -> float:
        """Pad deflection at the limit load (inf for a rigid object)."""
        if self.linear or self.peak_n is None:
            return math.inf
        return 0.5 * (self.x_peak_mm + self.peak_n / self.k_skin_n_per_mm)

    def force_at_pad_n(self, pad_mm: float) -> float:
        """Grip force (per pad = across) at a pad deflection (mm)."""
        if self.linear:
            k = 1.0 / (1.0 / self.k0_n_per_mm + 1.0 / self.k_skin_n_per_mm)
            return 2.0 * k * max(pad_mm, 0.0)
        return _interp(pad_mm, self.pad_mm, self.force_n)

    def wall_at_pad_mm(self, pad_mm: float) -> float:
        """The wall's own squeeze (mm) at a pad deflection."""
        if self.linear:
            return 0.0
        return _interp(pad_mm, self.pad_mm, self.wall_mm)


def _interp(x: float, xs: list[float], ys: list[float]) -> float:
    """Piecewise-linear interpolation, clamped at both ends, without numpy (per frame)."""
    if x <= xs[0]:
        return ys[0]
    if x >= xs[-1]:
        return ys[-1] + (x - xs[-1]) * (ys[-1] - ys[-2]) / max(xs[-1] - xs[-2], 1e-12)
    lo, hi = 0, len(xs) - 1
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if xs[mid] <= x:
            lo = mid
        else:
            hi = mid
    w = (x - xs[lo]) / max(xs[hi] - xs[lo], 1e-12)
    return ys[lo] + w * (ys[hi] - ys[lo])


def build_mjcf(
    obj: ObjectSpec,
    cfg: PhysicsConfig,
    *,
    stroke_mm: float,
    pad: PadProfile,
    base_pos_m: tuple[float, float, float],
) -> str:
    """The MJCF text of one trial: the gripper's stroke, one sphere per taxel of ``pad``."""
    half_stroke = stroke_mm / 2000.0
    r = cfg.taxel_radius_mm / 1000.0
    k_pad = pad_spring_n_per_m(obj, cfg)
    c_pad = 2.0 * math.sqrt(k_pad * cfg.pad_mass_kg)  # critical damping
    solref = f"{cfg.contact_timeconst_s} 1"
    rows, cols, pitch_mm = pad.rows, pad.cols, pad.pitch_mm
    pad_half = (cols * pitch_mm / 2000.0, rows * pitch_mm / 2000.0)

    def pad_geoms(finger: int) -> str:
        sign = 1.0 if finger == 0 else -1.0  # direction towards the centre
        out = []
        for row in range(rows):
            for col in range(cols):
                y = (col - (cols - 1) / 2.0) * pitch_mm / 1000.0
                z = ((rows - 1) / 2.0 - row) * pitch_mm / 1000.0
                out.append(
                    f'<geom name="taxel{finger}_{row}{col}" type="sphere" size="{r}" '
                    f'pos="{-sign * r:.6f} {y:.6f} {z:.6f}" contype="2" conaffinity="0" '
                    f'solref="{solref}" friction="0.01" rgba="0.85 0.3 0.25 1" group="1"/>'
                )
        backing_x = -sign * (r + 0.0015)
        out.append(
            f'<geom type="box" size="0.0015 {pad_half[0] + 0.001} {pad_half[1] + 0.001}" '
            f'pos="{backing_x:.6f} 0 0" mass="{cfg.pad_mass_kg}" contype="0" conaffinity="0" '
            'rgba="0.2 0.2 0.2 1"/>'
        )
        return "\n      ".join(out)

    def finger(i: int) -> str:
        sign = 1.0 if i == 0 else -1.0
        x0 = -sign * half_stroke
        travel = cfg.pad_travel_mm / 1000.0
        return f"""
    <body name="carriage{i}" pos="{x0:.6f} 0 0">
      <joint name="finger{i}" type="slide" axis="{sign} 0 0" range="0 {half_stroke:.6f}"
             damping="{cfg.finger_damping_n_s_per_m}"/>
      <geom type="box" size="0.004 0.011 0.02" pos="{-sign * 0.0085:.6f} 0 0.012"
            mass="{cfg.carriage_mass_kg}" contype="0" conaffinity="0" rgba="0.6 0.6 0.65 1"/>
      <body name="pad{i}">
        <joint name="pad{i}" type="slide" axis="{sign} 0 0" stiffness="{k_pad:.3f}"
               damping="{c_pad:.4f}" range="{-travel} 0.0005" limited="true"/>
      {pad_geoms(i)}
      </body>
    </body>"""

    if obj.shape == "cylinder":
        d_mm, h_mm = obj.size_mm
        geom = f'type="cylinder" size="{d_mm / 2000.0:.6f} {h_mm / 2000.0:.6f}"'
        half_h = h_mm / 2000.0
    else:
        x, y, z = obj.size_mm
        geom = f'type="box" size="{x / 2000.0:.6f} {y / 2000.0:.6f} {z / 2000.0:.6f}"'
        half_h = z / 2000.0
    bx, by, bz = base_pos_m
    act = []
    for i in range(2):
        act.append(
            f'<general name="motor{i}" joint="finger{i}" dyntype="integrator" '
            f'gainprm="{cfg.servo_kp_n_per_m}" biastype="affine" '
            f'biasprm="0 {-cfg.servo_kp_n_per_m} {-cfg.servo_kv_n_s_per_m}" '
            f'actlimited="true" actrange="0 {half_stroke:.6f}" ctrllimited="false" '
            f'forcelimited="true" forcerange="-1 1"/>'
        )
    return f"""<mujoco model="agpt_grasp">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{cfg.timestep_s!r}" integrator="implicitfast" cone="elliptic"
          impratio="{cfg.impratio}" noslip_iterations="{cfg.noslip_iterations}"
          tolerance="{cfg.solver_tolerance!r}"/>
  <visual><global offwidth="640" offheight="480"/></visual>
  <worldbody>
    <light pos="0.3 -0.3 0.6" dir="-0.5 0.5 -1"/>
    <geom name="table" type="box" size="0.3 0.3 0.01" pos="0 0 -0.01" contype="4"
          conaffinity="1" friction="{cfg.table_friction} 0.005 0.0001" rgba="0.7 0.65 0.55 1"/>
    <body name="arm_target" mocap="true" pos="{bx} {by} {bz}"/>
    <body name="gripper" pos="{bx} {by} {bz}">
      <freejoint name="gripper"/>
      <geom type="box" size="0.045 0.02 0.02" pos="0 0 0.045" mass="{cfg.base_mass_kg}"
            contype="0" conaffinity="0" rgba="0.3 0.3 0.35 1"/>
      {finger(0)}
      {finger(1)}
    </body>
    <body name="object" pos="0 0 {half_h:.6f}">
      <freejoint name="object"/>
      <geom name="object" {geom} mass="{obj.mass_g / 1000.0}" priority="1" condim="3"
            friction="{obj.friction} 0.005 0.0001" solref="{solref}" contype="1"
            conaffinity="7" rgba="0.3 0.5 0.8 0.9"/>
    </body>
  </worldbody>
  <equality>
    <weld body1="arm_target" body2="gripper" solref="{cfg.weld_timeconst_s} 1"/>
  </equality>
  <actuator>
    {act[0]}
    {act[1]}
  </actuator>
</mujoco>
"""

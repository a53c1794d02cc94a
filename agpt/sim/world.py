"""SimWorld: owns the MuJoCo model and data, steps physics in lock-step with the controller.

A controller sees only the three device interfaces (``world.gripper``, ``world.tactile``,
``world.arm``) and advances time with :meth:`SimWorld.tick` (one 1/160 s frame) or
:meth:`SimWorld.step_until`. Simulator truth (true mass, slip, contact, drop, load) comes from
:meth:`SimWorld.truth` and is for logging and evaluation only (``sim.`` columns), never a policy
input. See docs/simulator.md for the full API and the timing model.

The world owns the stepping, the contact reading and the truth bookkeeping; the devices live in
their own modules (:mod:`agpt.sim.gripper`, :mod:`agpt.sim.arm`, :mod:`agpt.sim.tactile`) and see
the world only as a :class:`agpt.sim.host.SimHost`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import mujoco
import numpy as np
import numpy.typing as npt

from agpt.hardware.base import N_FINGERS, Pose, TactileFrame
from agpt.profiles import PAD_4X4, PadProfile
from agpt.sim.arm import SimArm
from agpt.sim.catalog import ObjectSpec
from agpt.sim.contacts import empty_contact_map, map_contacts
from agpt.sim.disturbances import Disturbance, DisturbanceSet
from agpt.sim.gripper import GripperConfig, SimGripper
from agpt.sim.model import PhysicsConfig, WallCurve, build_mjcf
from agpt.sim.skin import SkinConfig, SkinModel
from agpt.sim.tactile import SimTactile, TactileConfig
from agpt.sim.truth import SimTruth, TruthConfig, TruthState

__all__ = ["SimArm", "SimTactile", "SimTruth", "SimWorld", "TactileConfig", "TruthConfig"]

F64 = npt.NDArray[np.float64]
_UV_SIGN = np.array([1.0, -1.0])  # gripper (y, z) -> pad (u, v)
_INSTABILITY_WARNINGS = tuple(
    int(w)
    for w in (
        mujoco.mjtWarning.mjWARN_BADQPOS,
        mujoco.mjtWarning.mjWARN_BADQVEL,
        mujoco.mjtWarning.mjWARN_BADQACC,
    )
)


class SimWorld:
    """One trial: an object on a table and the gripper on the arm above it.

    Construct, ``connect()`` (or connect each device), then alternate: read the devices, command,
    ``tick()``. ``grasp_height_mm`` puts the pad centre above (+) or below the object centre;
    ``approach_mm`` starts the gripper that far above the grasp pose (the scenario moves it).
    """

    def __init__(
        self,
        obj: ObjectSpec,
        *,
        seed: int = 0,
        physics: PhysicsConfig | None = None,
        gripper: GripperConfig | None = None,
        pad: PadProfile = PAD_4X4,
        skin: SkinConfig | None = None,
        tactile: TactileConfig | None = None,
        truth: TruthConfig | None = None,
        disturbances: Sequence[Disturbance] = (),
        grasp_height_mm: float = 0.0,
        approach_mm: float = 0.0,
    ) -> None:
        self.object = obj
        self.seed = int(seed)
        self.physics = physics or PhysicsConfig()
        self.gripper_config = gripper or GripperConfig()
        if pad.pads != N_FINGERS:
            raise ValueError(f"pad {pad.name}: the simulated gripper has {N_FINGERS} fingers")
        self.pad = pad
        self.skin_config = skin or SkinConfig()
        self.tactile_config = tactile or TactileConfig()
        self.truth_config = truth or TruthConfig()
        self._half_h_m = obj.height_mm / 2000.0
        grasp_z = self._half_h_m + grasp_height_mm / 1000.0
        self._grasp_pos = np.array([0.0, 0.0, grasp_z])
        xml = build_mjcf(
            obj,
            self.physics,
            stroke_mm=self.gripper_config.stroke_mm,
            pad=pad,
            base_pos_m=(0.0, 0.0, grasp_z + approach_mm / 1000.0),
        )
        self.mjcf = xml
        self.model = mujoco.MjModel.from_xml_string(xml)
        self.data = mujoco.MjData(self.model)
        mujoco.mj_forward(self.model, self.data)
        m = self.model
        self.dt_s = float(m.opt.timestep)
        self.frame_dt_s = 1.0 / self.tactile_config.rate_hz
        self._k = 0  # physics steps taken
        self._frame = 0  # frames sampled
        self._obj_body = m.body("object").id
        self._obj_geom = m.geom("object").id
        self._table_geom = m.geom("table").id
        self._grip_body = m.body("gripper").id
        self._obj_dof = int(m.jnt_dofadr[m.joint("object").id])
        self._taxel_of_geom = np.full(m.ngeom, -1, dtype=np.int64)
        per_pad = pad.taxels_per_pad
        for finger in range(pad.pads):
            for t in range(per_pad):
                gid = m.geom(f"taxel{finger}_{t // pad.cols}{t % pad.cols}").id
                self._taxel_of_geom[gid] = finger * per_pad + t
        self._taxel_of_geom_list: list[int] = self._taxel_of_geom.tolist()
        # The contact list is mapped to taxels once per change of the list (geoms, efc rows),
        # not once per frame: during a hold it stays the same for seconds.
        self._contact_key = b""
        self._contact_map = empty_contact_map()
        self._mass0_kg = float(m.body_mass[self._obj_body])
        self._inertia0 = m.body_inertia[self._obj_body].copy()
        self._body_mass = m.body_mass  # views into mjModel (its buffers never move)
        self._obj_inertia = m.body_inertia[self._obj_body]
        self.water_g = 0.0
        self._dist = DisturbanceSet(disturbances, seed, self._half_h_m)
        self._wrench = np.zeros(6)  # applied to the object: force, torque (world frame)
        self._force = self._wrench[:3]
        self._torque = self._wrench[3:]
        self._wrench_live = True  # the last step applied a disturbance wrench (or: not known)
        self._mocap_static_gen = -1  # arm move whose resting target is in mocap_pos (-1: none)
        d = self.data
        # Views into mjData (its buffers never move): no per-step lookups.
        self._mocap_pos = d.mocap_pos[0]
        self._mocap_quat = d.mocap_quat[0]
        self._xfrc = d.xfrc_applied[self._obj_body]
        self._obj_xmat = d.xmat[self._obj_body]
        self._obj_pos = d.xpos[self._obj_body]
        self._grip_pos = d.xpos[self._grip_body]
        self._grip_rot = d.xmat[self._grip_body].reshape(3, 3)
        self._grip_rot_t = self._grip_rot.T
        self._obj_rot = self._obj_xmat.reshape(3, 3)
        self._taxel_normal = np.zeros((pad.pads, per_pad))
        self._taxel_normal_flat = self._taxel_normal.reshape(-1)
        self._truth = TruthState()
        self._tangential_world_flat = self._truth.tangential_world.reshape(-1)
        self.skin = SkinModel(self.skin_config, seed, pad)
        self.gripper = SimGripper(self, self.gripper_config)
        self.tactile = SimTactile(self, self.tactile_config)
        self.arm = SimArm(self)
        # A wall with a crush force softens towards it (WallCurve): the pad springs' stiffness
        # is set once per frame to the curve's secant at the present deflection (quasi-static;
        # the squeeze changes little within 6 ms).
        self.wall = WallCurve(obj, self.physics)
        self._pad_jnt = [m.joint(f"pad{i}").id for i in range(N_FINGERS)]
        self._pad_qadr = [int(m.jnt_qposadr[j]) for j in self._pad_jnt]
        self._jnt_stiffness = m.jnt_stiffness
        self._pad_k0 = [float(m.jnt_stiffness[j]) for j in self._pad_jnt]
        #: Called after every frame with the world (scenario scripts, recorders).
        self.on_frame: list[Callable[[SimWorld], None]] = []

    # -- time ----------------------------------------------------------------------------------
    @property
    def t_s(self) -> float:
        return self._k * self.dt_s

    @property
    def frame_index(self) -> int:
        return self._frame

    def connect(self) -> None:
        self.gripper.connect()
        self.tactile.connect()

    def disconnect(self) -> None:
        self.gripper.disconnect()
        self.tactile.disconnect()

    def _frame_step(self, n: int) -> int:
        """Physics step index at which frame ``n`` is sampled (first step at or after n/rate)."""
        return math.ceil(n * self.frame_dt_s / self.dt_s - 1e-9)

    def tick(self) -> float:
        """Advance to the next frame time (1/160 s); returns the new ``t_s``."""
        self._advance_to(self._frame_step(self._frame + 1))
        return self.t_s

    def step_until(self, t_s: float) -> None:
        """Advance physics until ``t_s`` (to the last step at or before it)."""
        self._advance_to(math.floor(t_s / self.dt_s + 1e-9))

    def run_for(self, duration_s: float) -> None:
        self.step_until(self.t_s + duration_s)

    def add_disturbance(self, d: Disturbance) -> None:
        self._dist = DisturbanceSet((*self._dist.items, d), self.seed, self._half_h_m)
        self._wrench_live = True
        self._mocap_static_gen = -1

    def peak_grip_load_n(self, t0_s: float, t1_s: float) -> float:
        """The scenario's peak load on the grasp over ``[t0_s, t1_s]`` at the present mass
        (:meth:`DisturbanceSet.peak_grip_load_n`): simulator truth, for teachers only."""
        mass_kg = float(self._body_mass[self._obj_body])
        return self._dist.peak_grip_load_n(t0_s, t1_s, mass_kg)

    def segment_at(self, t_s: float) -> int:
        """The scenario's part at ``t_s`` (:meth:`DisturbanceSet.segment_at`: 0 hold,
        1 disturbance, 2 recovery): simulator truth, for labels and figures only."""
        return self._dist.segment_at(t_s)

    def grasp_pose(self, offset_mm: Sequence[float] = (0.0, 0.0, 0.0)) -> Pose:
        """The arm pose that puts the pad centres at the grasp point (plus ``offset_mm``)."""
        return Pose(t_s=self.t_s, position_m=self._grasp_pos + np.asarray(offset_mm) / 1000.0)

    def set_water_g(self, water_g: float) -> None:
        """Set the water content (capped at capacity): mass and inertia, effective next step."""
        self.water_g = float(min(max(water_g, 0.0), self.object.capacity_g))
        mass = self._mass0_kg + self.water_g / 1000.0
        self._body_mass[self._obj_body] = mass
        # Water modelled as mass spread like the container's: inertia scales with mass.
        np.multiply(self._inertia0, mass / self._mass0_kg, out=self._obj_inertia)

    def reset_slip_reference(self) -> None:
        """Measure slip from the present object pose relative to the fingers."""
        rel, rmat = self._relative_pose()
        self._truth.ref_pos, self._truth.ref_mat = rel, rmat

    # -- stepping ------------------------------------------------------------------------------
    def _advance_to(self, k_end: int) -> None:
        m, d = self.model, self.data
        arm, dist, gripper = self.arm, self._dist, self.gripper
        dt = self.dt_s
        next_frame = self._frame_step(self._frame + 1)
        while self._k < k_end:
            t = self._k * dt  # = self.t_s
            gripper.service(t)
            self._update_inputs(t)
            if t < arm.move_end_s or dist.needs_fine_steps(t):
                n = 1  # the arm target or a disturbance changes every step
            else:
                n = min(k_end, next_frame) - self._k
                t_cmd = gripper.next_event_t_s()
                if math.isfinite(t_cmd):
                    n = min(n, max(1, math.ceil(t_cmd / dt - 1e-9) - self._k))
            # Pour: mass follows the flow at the chunk rate (<= one frame, 6.25 ms).
            rate = dist.pour_rate_g_s(t, n * dt)
            if rate > 0.0:
                self.set_water_g(self.water_g + rate * n * dt)
            mujoco.mj_step(m, d, nstep=n)
            self._k += n
            if self._k >= next_frame:
                self._frame += 1
                self._on_frame()
                next_frame = self._frame_step(self._frame + 1)

    def _warn_unstable(self) -> bool:
        """MuJoCo counts a bad state in ``data.warning`` (kept across its reset of the data)."""
        w = self.data.warning
        return any(w[k].number for k in _INSTABILITY_WARNINGS)

    def _update_inputs(self, t: float) -> None:
        arm, dist = self.arm, self._dist
        shake = dist.shake_active(t)
        if shake or t < arm.move_end_s:
            pos, quat = arm.target_at(t)
            np.add(pos, dist.arm_offset_m(t), out=self._mocap_pos)
            self._mocap_quat[:] = quat
            self._mocap_static_gen = -1
        elif self._mocap_static_gen != arm.move_count:
            # At rest: the target is constant until the next move (or shake), write it once.
            pos, quat = arm.target_at(t)  # the move's end pose
            np.add(pos, 0.0, out=self._mocap_pos)  # + the zero shake offset
            self._mocap_quat[:] = quat
            self._mocap_static_gen = arm.move_count
        if dist.wrench_active(t):
            dist.wrench(t, self.dt_s, self._obj_xmat, self._force, self._torque)
            self._xfrc[:] = self._wrench
            self._wrench_live = True
        elif self._wrench_live:
            self._wrench[:] = 0.0
            self._xfrc[:] = self._wrench
            self._wrench_live = False

    # -- sensing -------------------------------------------------------------------------------
    def _relative_pose(self) -> tuple[F64, F64]:
        rg_t = self._grip_rot_t
        rel: F64 = rg_t @ (self._obj_pos - self._grip_pos)
        rmat: F64 = rg_t @ self._obj_rot
        return rel, rmat

    def _read_contacts(self) -> None:
        """Per-taxel normal force and per-pad tangential force (gripper frame) from contacts."""
        d = self.data
        tr = self._truth
        nc = d.ncon
        if nc == 0:
            self._taxel_normal[:] = 0.0
            tr.tangential_world[:] = 0.0
            tr.on_table = False
            tr.normal[:] = 0.0
            tr.tangential[:] = 0.0
            return
        con = d.contact
        geom = con.geom
        adr = con.efc_address
        key = geom.tobytes() + adr.tobytes()
        if key != self._contact_key:
            self._contact_map = map_contacts(
                geom,
                adr,
                self._obj_geom,
                self._table_geom,
                self._taxel_of_geom_list,
                self.pad.taxels_per_pad,
            )
            self._contact_key = key
        cm = self._contact_map
        tr.on_table = cm.on_table
        if cm.idx.size:
            # Elliptic cones: the efc rows of a contact are its contact-frame force components.
            if cm.contacts is not None and cm.efc_rows is not None:
                f = d.efc_force[cm.efc_rows].reshape(-1, 3)
                frame = con.frame[cm.contacts].reshape(-1, 3, 3)
            else:
                f = d.efc_force.take(cm.rows)
                frame = con.frame.take(cm.idx, axis=0).reshape(-1, 3, 3)
            f_on_pad = np.einsum("ci,cij->cj", f, frame)
            # The contact force acts from geom1 on geom2; flip so it is the object's on the pad.
            f_on_pad *= cm.sign
            self._taxel_normal_flat[:] = np.bincount(
                cm.taxel, weights=np.maximum(f[:, 0], 0.0), minlength=self.pad.n_taxels
            )
            self._tangential_world_flat[:] = np.bincount(
                cm.pad_xyz, weights=f_on_pad.reshape(-1), minlength=N_FINGERS * 3
            )
        else:
            self._taxel_normal[:] = 0.0
            tr.tangential_world[:] = 0.0
        local = tr.tangential_world @ self._grip_rot  # rows: pads, columns: gripper x, y, z
        np.add.reduce(self._taxel_normal, axis=1, out=tr.normal)
        # u: along the columns (+y), v: down the rows (-z).
        np.multiply(local[:, 1:], _UV_SIGN, out=tr.tangential)

    def _on_frame(self) -> None:
        # Once per frame, not per physics step: the warning counters accumulate.
        if self._truth.unstable_t_s is None and self._warn_unstable():
            self._truth.unstable_t_s = self.t_s
        if not self.wall.linear:
            self._soften_walls()
        self._read_contacts()
        self._update_truth()
        counts = self.skin.sample(
            self._taxel_normal, self._truth.tangential, self._truth.slip_v, self.frame_dt_s
        )
        t_sample = self._frame * self.frame_dt_s
        frame = TactileFrame(
            seq=self._frame & 0xFFFF,
            t_us=round(t_sample * 1e6) & 0xFFFFFFFF,
            counts=counts,
            t_s=t_sample + self.tactile_config.transport_latency_s,
        )
        self.tactile.deliver(frame)
        self.gripper.on_tick(self.frame_dt_s)
        for cb in self.on_frame:
            cb(self)

    def _soften_walls(self) -> None:
        """Per frame: each pad spring's stiffness = the wall curve's secant at its deflection;
        a wall pushed past its limit load is crushed (latched)."""
        qpos, wall = self.data.qpos, self.wall
        for j, qa, k0 in zip(self._pad_jnt, self._pad_qadr, self._pad_k0, strict=True):
            pad_mm = -float(qpos[qa]) * 1000.0
            if pad_mm <= 1e-3:
                self._jnt_stiffness[j] = k0
                continue
            self._jnt_stiffness[j] = wall.force_at_pad_n(pad_mm) / (pad_mm / 1000.0)
            if wall.wall_at_pad_mm(pad_mm) > wall.x_peak_mm:
                self._truth.crushed = True

    def _update_truth(self) -> None:
        tr, tc = self._truth, self.truth_config
        n0, n1 = tr.normal.tolist()
        c0, c1 = n0 > tc.contact_threshold_n, n1 > tc.contact_threshold_n
        rel, rmat = self._relative_pose()
        if c0 and c1:
            tr.settle += 1
            tr.lost = 0
            if not tr.was_grasped and tr.settle >= tc.grasp_settle_frames:
                tr.was_grasped, tr.lifted = True, False
                tr.ref_pos, tr.ref_mat = rel, rmat
            if tr.was_grasped and not tr.on_table:
                tr.lifted = True
        else:
            tr.settle = 0
        if tr.ref_pos is not None and tr.ref_mat is not None:
            disp = rel - tr.ref_pos
            tr.slip_mm = float(np.hypot(disp[1], disp[2])) * 1000.0
            c = (float((tr.ref_mat.T @ rmat).trace()) - 1.0) / 2.0
            tr.slip_rot_deg = math.degrees(math.acos(max(-1.0, min(1.0, c))))
        if tr.prev_rel is not None:
            v = (rel - tr.prev_rel) / self.frame_dt_s
            tr.slip_v = float(np.hypot(v[1], v[2])) * 1000.0
        tr.prev_rel = rel
        if tr.was_grasped and not (c0 or c1):
            tr.lost += 1
            if tr.lost == 1:
                tr.lost_off_table = not tr.on_table
            opened = self.gripper.target_gap_mm > self.object.width_mm
            if tr.on_table and (opened or not tr.lifted):
                # Put down and let go (the fingers opened, the table carries it): a release,
                # not a drop. A new grasp re-arms everything.
                tr.was_grasped = False
                tr.ref_pos = tr.ref_mat = None
            elif (
                not tr.dropped
                and tr.lifted
                and (
                    tr.lost >= tc.contact_lost_frames
                    or (tr.lost_off_table and tr.on_table and not opened)
                )
            ):
                # Contact went in the air, or without the fingers opening: a drop, also when
                # the object lands on the table before contact_lost_frames (a short fall from
                # a low lift) or never left it (the fingers slid up it).
                tr.dropped, tr.drop_t_s = True, self.t_s
        # Sliding down the pads while the table carries the object is putting it down, not a
        # drop (a light grip gives way as the arm places it).
        if tr.was_grasped and tr.slip_mm > tc.drop_slip_mm and not tr.dropped and not tr.on_table:
            tr.dropped, tr.drop_t_s = True, self.t_s

    def truth(self) -> SimTruth:
        """Simulator truth now (as of the last frame for contact-derived fields)."""
        tr = self._truth
        thr = self.truth_config.contact_threshold_n
        n0, n1 = tr.normal.tolist()
        c0, c1 = n0 > thr, n1 > thr
        t0, t1 = np.hypot(tr.tangential[:, 0], tr.tangential[:, 1]).tolist()
        load = tr.tangential_world.sum(axis=0)
        px, py, pz = self._obj_pos.tolist()
        fx, fy, fz = self._force.tolist()
        return SimTruth(
            t_s=self.t_s,
            mass_g=float(self.model.body_mass[self._obj_body]) * 1000.0,
            water_g=self.water_g,
            slip_mm=tr.slip_mm,
            slip_velocity_mm_s=tr.slip_v,
            slip_rotation_deg=tr.slip_rot_deg,
            pad_contact=(c0, c1),
            normal_force_n=(n0, n1),
            tangential_force_n=(t0, t1),
            load_force_n=math.sqrt(float(load @ load)),  # = np.linalg.norm(load)
            external_force_n=(fx, fy, fz),
            grasped=tr.was_grasped and c0 and c1,
            contact_lost=tr.was_grasped and not (c0 or c1),
            on_table=tr.on_table,
            dropped=tr.dropped,
            drop_t_s=tr.drop_t_s,
            crushed=tr.crushed,
            object_pos_m=(px, py, pz),
            unstable_t_s=tr.unstable_t_s,
        )

"""One demonstration trial on the simulator, as data (:class:`TrialSpec`) and as a run.

A trial follows the paper's demonstration (§III-B): the gripper is pre-shaped at the grip
position, the operator closes to contact and squeezes to a stable minimal-force hold, the arm
lifts, then a person disturbs the object once -- pulls it, presses it or pours water in -- while
the operator keeps it held. :func:`run_trial` plays it tick by tick and records every tick in the
run-log schema (with ``sim.*`` truth). It then makes, from truth, the marks a person at the
gripper would make during teleoperation (:mod:`agpt.demo.labels`), and labels the trial from
those marks through the same code as a teleoperated recording:

* ``contact`` -- first contact (truth: either pad touches);
* ``stable``  -- the tick the expert judged the hold stable (the careless operator never does);
* ``lifted``  -- the end of the lift; ``unstable`` -- the ticks of the hold where truth shows the
  object sliding faster than ``HOLD_SLIP_MM_S``;
* ``disturb_start`` / ``disturb_end`` -- the disturbance's first and last tick;
* ``slipped`` -- the drop (truth ``dropped`` latches) or ``SLIPPED_MM`` down the pads (careless
  trials); ``discard`` -- an expert trial that dropped.

Segments from them: ``grasp`` = contact .. stable, ``hold`` = lifted .. the end, ``adapt`` =
the disturbance .. its end + ``agpt.demo.labels.SETTLE_S`` (expert trials that never drop);
``drop`` = contact .. the drop (careless trials). :func:`record_trial` writes a trial as a run
log with its marks, as ``agpt-teleop`` writes a demonstration, for ``agpt-dataset build``.
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

from agpt.data.recorder import RowBuffer, sim_row, tick_row
from agpt.data.schema import Column, make_schema
from agpt.demo.expert import CarelessOperator, OperatorConfig, ScriptedExpert
from agpt.demo.labels import Mark, label_table, runs, segments_from_marks
from agpt.hardware.base import GripperCommand
from agpt.sim.catalog import MAX_GRIP_WIDTH_MM, ObjectSpec, resolve_objects
from agpt.sim.disturbances import Disturbance, Pour, Push
from agpt.sim.lift import LiftProgram
from agpt.sim.world import SimWorld

OPERATORS = ("expert", "careless")
DISTURBANCES = ("none", "pour", "pull", "press")

#: Extra columns every demonstration log carries (declared, not free-form).
TRIAL_COLUMNS: tuple[Column, ...] = (
    Column("demo.target_force_n", "float32", "N", "force the operator is aiming at", float("nan")),
)


@dataclass(frozen=True, slots=True)
class TrialSpec:
    """Everything that defines one trial; the same spec and seed give the same log bit for bit."""

    trial_index: int
    object: str
    seed: int
    catalog: str = "train"  # "train" | "test" | a catalog path
    operator: str = "expert"  # "expert" | "careless"
    grasp_height_mm: float = 0.0  # grip position: pad centre above (+) the object centre
    width_scale: float = 1.0  # size / curvature variant of the object (grip-axis extent)
    disturbance: str = "pour"  # "none" | "pour" | "pull" | "press"
    amount: float = 0.0  # pour: grams poured in total; pull / press: peak force in N
    profile: str = "ramp"  # pull / press: "step" | "ramp" | "impulse"
    direction: tuple[float, float, float] = (0.0, 0.0, -1.0)
    disturb_duration_s: float = 1.2
    lift_mm: float = 30.0
    lift_speed_mm_s: float = 120.0
    hold_before_s: float = 0.25  # after the lift, announce, then the person disturbs
    settle_s: float = 0.3  # recorded after the disturbance ends
    after_drop_s: float = 0.15  # recorded after a drop
    max_t_s: float = 6.0

    def __post_init__(self) -> None:
        if self.operator not in OPERATORS:
            raise ValueError(f"operator {self.operator!r} not one of {OPERATORS}")
        if self.disturbance not in DISTURBANCES:
            raise ValueError(f"disturbance {self.disturbance!r} not one of {DISTURBANCES}")

    def as_info(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["direction"] = list(self.direction)
        return d


@dataclass(slots=True)
class TrialResult:
    spec: TrialSpec
    table: pa.Table
    segments: dict[str, tuple[int, int]]  # name -> (first frame, last frame), inclusive
    info: dict[str, Any] = field(default_factory=dict)
    marks: list[Mark] = field(default_factory=list)

    @property
    def dropped(self) -> bool:
        return bool(self.info.get("dropped"))


def object_variant(obj: ObjectSpec, width_scale: float) -> ObjectSpec:
    """The object with its grip-axis extent scaled (curvature / size variation)."""
    if width_scale == 1.0:
        return obj
    w = min(obj.size_mm[0] * width_scale, MAX_GRIP_WIDTH_MM)
    return dataclasses.replace(obj, size_mm=(w, *obj.size_mm[1:]))


def make_disturbance(spec: TrialSpec, start_s: float) -> Disturbance | None:
    if spec.disturbance == "none":
        return None
    if spec.disturbance == "pour":
        rate = spec.amount / spec.disturb_duration_s
        return Pour(start_s=start_s, duration_s=spec.disturb_duration_s, rate_g_s=rate, jitter=0.1)
    return Push(
        kind=spec.disturbance,
        start_s=start_s,
        duration_s=spec.disturb_duration_s,
        force_n=spec.amount,
        direction=spec.direction,
        profile=spec.profile,
        rise_s=spec.disturb_duration_s,  # a person pulls harder and harder, then lets go
    )


def run_trial(
    spec: TrialSpec,
    *,
    objects: dict[str, ObjectSpec] | None = None,
    config: OperatorConfig | None = None,
) -> TrialResult:
    """Play one trial on a fresh world; returns its log table (one episode) and segments."""
    catalog = objects if objects is not None else resolve_objects(spec.catalog)
    base = catalog[spec.object]
    obj = object_variant(base, spec.width_scale)
    world = SimWorld(obj, seed=spec.seed, grasp_height_mm=spec.grasp_height_mm, approach_mm=0.0)
    world.connect()
    op_cls = CarelessOperator if spec.operator == "careless" else ScriptedExpert
    op = op_cls(obj, seed=spec.seed, config=config, frame_dt_s=world.frame_dt_s)
    schema = make_schema(TRIAL_COLUMNS, sim=True)
    buf = RowBuffer(schema, where=f"trial {spec.trial_index}")
    last = GripperCommand(opening=1000, speed=0, force=0)  # nothing sent yet
    contact_frame: int | None = None
    drop_frame: int | None = None
    lift = LiftProgram(world, spec.lift_mm, spec.lift_speed_mm_s)
    lift_frame: int | None = None
    lifted = False
    hold_frame: int | None = None
    slip_frame: int | None = None
    dist: Disturbance | None = None
    dist_start = dist_end = float("inf")
    dist_frames: list[int] = []
    end_t = spec.max_t_s
    frame_i = 0
    while True:
        t = world.t_s
        frame = world.tactile.latest()
        state = world.gripper.read_state()
        pose = world.arm.read_pose()
        truth = world.truth()
        # The protocol around the operator: lift once the grasp is judged stable, then one
        # disturbance after a short hold (the times depend on the operator, so the disturbance
        # is added to the world when it is due rather than fixed in advance).
        step = lift.step(ready=op.phase == "hold", holding=op.phase == "lift")
        if step == "lift":
            lift_frame = frame_i
            op.phase = "lift"
        elif step == "lifted":
            op.phase = "hold"
            lifted = True
            hold_frame = frame_i
            dist = make_disturbance(spec, t + spec.hold_before_s)
            if dist is not None:
                world.add_disturbance(dist)
                dist_start = dist.start_s
                dist_end = dist.start_s + dist.duration_s
                end_t = min(end_t, dist_end + spec.settle_s)
            else:
                end_t = min(end_t, t + spec.hold_before_s + spec.settle_s)
        op.disturbance_active = dist_start <= t < dist_end
        op.disturbance_announced = dist_start - spec.hold_before_s <= t < dist_end
        if op.disturbance_active:
            dist_frames.append(frame_i)
        u = op.step(t, truth, state)
        sent = u is not None
        if u is not None:
            last = world.gripper.command(u, op.config.command_speed, op.force_units)
        if contact_frame is None and (truth.pad_contact[0] or truth.pad_contact[1]):
            contact_frame = frame_i
        if slip_frame is None and truth.slip_mm > SLIPPED_MM:
            slip_frame = frame_i
        if drop_frame is None and truth.dropped:
            drop_frame = frame_i
            end_t = min(end_t, t + spec.after_drop_s)
        row = tick_row(frame=frame, state=state, pose=pose, command=last, sent=sent, phase=op.phase)
        row.update(sim_row(truth))
        row["timestamp"] = t
        row["demo.target_force_n"] = op.target_force_n if op.phase != "approach" else float("nan")
        buf.append(row, {"episode_index": spec.trial_index, "frame_index": frame_i})
        frame_i += 1
        if t >= end_t - 1e-9:
            break
        world.tick()
    table = buf.take()
    stable_frame = op.event_frame("stable")
    expert = spec.operator == "expert"
    # What a person at the gripper would mark, from truth (the one labelling path: the marks
    # become segments and labels in agpt.demo.labels, for these trials as for a teleoperated
    # demonstration). The careless operator never judges the grasp ("grasp holds" is the
    # expert's), and an expert trial that dropped is a failed demonstration: discarded.
    marks: list[Mark] = []
    if contact_frame is not None:
        marks.append(Mark("contact", contact_frame, "truth"))
    if expert and stable_frame is not None:
        marks.append(Mark("stable", stable_frame, "truth"))
    if hold_frame is not None:
        marks.append(Mark("lifted", hold_frame, "truth"))
    if dist_frames:
        marks.append(Mark("disturb_start", dist_frames[0], "truth"))
        marks.append(Mark("disturb_end", dist_frames[-1], "truth"))
    if expert and drop_frame is not None:
        marks.append(Mark("discard", drop_frame, "truth", note="the expert dropped it"))
    if not expert and contact_frame is not None:
        # A careless grasp that slid well down the pads is as unstable as one that fell (it may
        # have come to rest on the table before the drop distance).
        end = drop_frame if drop_frame is not None else slip_frame
        if end is not None:
            marks.append(Mark("slipped", end, "truth"))
    if expert and drop_frame is None and hold_frame is not None and frame_i - 1 > hold_frame:
        # Lifted and held, disturbance included: unstable where truth shows the object sliding,
        # so firm grasps under load are stable examples too.
        slip = np.nan_to_num(table.column("sim.slip_velocity_mm_s").to_numpy())
        for a, b in runs(slip[hold_frame:frame_i] > HOLD_SLIP_MM_S, offset=hold_frame):
            marks.append(Mark("unstable", a, "truth", end_frame=b))
    found = segments_from_marks(marks, frame_i, world.frame_dt_s, where=f"trial {spec.trial_index}")
    segments = {name: (a, b) for name, a, b in found.spans}
    table = label_table(
        table, found, max_force_n=world.gripper.max_force_n, frame_dt_s=world.frame_dt_s
    )
    final = world.truth()
    info: dict[str, Any] = {
        "object": spec.object,
        "operator": spec.operator,
        "width_mm": obj.width_mm,
        "reaction_delay_s": round(op.delay_s, 4),
        "margin": round(op.margin, 4) if expert else round(op.fraction, 4),
        "contact_frame": contact_frame,
        "stable_frame": stable_frame,
        "lift_frame": lift_frame,
        "lifted": lifted,
        "drop_frame": drop_frame,
        "dropped": drop_frame is not None,
        "crushed": final.crushed,
        "frames": frame_i,
        "duration_s": round(frame_i * world.frame_dt_s, 4),
        "final_water_g": round(final.water_g, 2),
        "segments": found.as_json(),
        "marks": [m.as_json() for m in marks],
        "max_force_n": world.gripper.max_force_n,
    }
    return TrialResult(spec=spec, table=table, segments=segments, info=info, marks=marks)


#: A careless grasp is unstable once the object slid this far down the pads (truth).
SLIPPED_MM = 5.0
#: In a held segment a tick is unstable when the object slides faster than this (truth).
HOLD_SLIP_MM_S = 1.0


def record_trial(
    result: TrialResult, path: str | os.PathLike[str], *, overwrite: bool = False
) -> Path:
    """Write one trial as a run log (one episode, its marks in ``meta.json``): a scripted
    demonstration's recording, which ``agpt-dataset build`` reads like a teleoperated one."""
    from agpt.data.recorder import RunRecorder

    spec = result.spec
    info = result.info
    with RunRecorder(
        path,
        extra_columns=TRIAL_COLUMNS,
        sim=True,
        source="sim",
        object_name=spec.object,
        seed=spec.seed,
        info={"demonstrator": f"scripted {spec.operator}", "max_force_n": info["max_force_n"]},
        overwrite=overwrite,
    ) as rec:
        keep = ("width_mm", "reaction_delay_s", "margin", "dropped", "crushed", "final_water_g")
        rec.write_episode(
            result.table,
            **spec.as_info(),
            **{f"result.{k}": info[k] for k in keep},
            max_force_n=info["max_force_n"],
            marks=[m.as_json() for m in result.marks],
        )
    return Path(path)

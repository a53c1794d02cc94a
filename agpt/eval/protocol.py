"""One evaluation run: a picklable :class:`~agpt.eval.spec.RunSpec` in, a flat result dict out.

Every run builds its own world and engine (so it can run in a worker process) and ends as a
:class:`Series` -- the same per-tick arrays whatever drove the gripper -- from which
:mod:`agpt.eval.metrics` computes the numbers. The controllers (their table is
:mod:`agpt.eval.controllers`):

* ``no_adapt``   -- the agpt controller with ``ControllerConfig(adapt=False)``: initial grasp by
  the generator, then hold only (the paper's "without");
* ``grip_law``   -- the agpt controller as shipped (generator, GMM stability, the grip-force
  law of :mod:`agpt.control.grip` on the force channel);
* ``he_agpt_paper`` -- the same models with the paper's literal law: theta' = theta + dtheta from
  the attention policy in ADAPT, the force limit at its cap (``grip_mode="opening"``);
* ``slip_servo`` -- :class:`agpt.eval.slip_servo.SlipServoController`, the rule-based baseline;
* ``expert``     -- :class:`agpt.demo.expert.ScriptedExpert`, the skilled operator who sees the
  simulator truth (true mass, applied force, slip) through a human reaction delay: the upper
  reference, not a deployable controller;
* ``truth_bound`` -- the same expert without its human limits
  (:data:`agpt.eval.controllers.TRUTH_BOUND`): the best a truth-driven grip reaches here.

All of them lift by the same height at the same speed and get the same disturbances, timed from the
moment the object is first held after the lift (the controller's first HOLD; the expert's lift
end). The expert is not told in advance when a disturbance comes (``disturbance_announced`` stays
False), so its reaction time is a reaction, not an anticipation.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from agpt.control.config import ControllerConfig
from agpt.control.states import STATE_CODES, State
from agpt.eval.controllers import BY_NAME, CONTROLLERS
from agpt.eval.slip_servo import SlipServoParams
from agpt.eval.spec import LOST_TICKS, RunSpec, Series
from agpt.profiles import EG2_SIM
from agpt.sim.catalog import ObjectSpec
from agpt.sim.disturbances import Pour

if TYPE_CHECKING:
    from agpt.control.loop import Controller

F64 = npt.NDArray[np.float64]
BOOL = npt.NDArray[np.bool_]

#: The simulated gripper's force at force = 1000 (docs/simulator.md, "Why 20 N"): the profile's.
MAX_FORCE_N = EG2_SIM.max_force_n
APPROACH_MM = 30.0
#: Before the first hold: calibration, approach, close, initial grasp, lift (measured 2-3 s).
PRE_HOLD_BUDGET_S = 7.0
AFTER_DROP_S = 0.25

_HOLD_CODE = STATE_CODES[State.HOLD]
_ADAPT_CODE = STATE_CODES[State.ADAPT]
_HOLDING_CODES = [STATE_CODES[s] for s in (State.LIFT, State.HOLD, State.ADAPT)]


# -- stop rule ---------------------------------------------------------------------------------
class Watch:
    """The stop rule, fed one tick at a time: a drop (the simulator's, or no contact for
    ``LOST_TICKS`` once the object is held: a grasp that slid out onto the table is lost too),
    then ``AFTER_DROP_S``; a pour that filled the object, then ``full_hold_s``; a suite window
    that is over, then ``settle_s``."""

    def __init__(self, spec: RunSpec) -> None:
        self.spec = spec
        # The evaluation's own stop rule reads the object and the simulator's truth; none of
        # it reaches the controller, built from the width alone (tests/eval/test_no_oracle.py).
        self.cap = spec.obj.capacity_g - 1e-6
        self.t_hold: float | None = None
        self.t_full: float | None = None
        self.t_drop: float | None = None
        self.held_once = False
        self.lifted_once = False
        self.no_contact = 0
        self.back_on_table = 0

    def update(
        self,
        t: float,
        *,
        holding: bool,
        hold: bool,
        contact: bool,
        on_table: bool,
        dropped: bool,
        water_g: float,
    ) -> bool:
        """One tick; ``hold`` = the first-hold reference point is now. True = stop."""
        spec = self.spec
        if hold and self.t_hold is None:
            self.t_hold = t
        self.held_once = self.held_once or holding
        self.lifted_once = self.lifted_once or (holding and contact and not on_table)
        self.no_contact = 0 if contact or not self.held_once else self.no_contact + 1
        self.back_on_table = self.back_on_table + 1 if on_table and self.lifted_once else 0
        lost = self.no_contact >= LOST_TICKS or self.back_on_table >= LOST_TICKS
        if self.t_drop is None and (dropped or lost):
            self.t_drop = t
        if self.t_drop is not None:
            return t >= self.t_drop + AFTER_DROP_S
        if self.t_hold is None:
            return False
        if spec.pour:
            if water_g >= self.cap and self.t_full is None:
                self.t_full = t
            return self.t_full is not None and t >= self.t_full + spec.full_hold_s
        return t >= self.t_hold + spec.window_s[1] + spec.settle_s


def _stopper(spec: RunSpec, on_table: BOOL) -> Callable[[Any], bool]:
    """:class:`Watch` on the controller's last logged tick (``on_table`` recorded per tick)."""
    watch = Watch(spec)

    def stop(ctrl: Any) -> bool:
        log = ctrl.log
        k = log.n - 1
        if k < 0:
            return False
        f = log.f64
        code = int(log.i64["fsm.state"][k])
        return watch.update(
            float(f["timestamp"][k]),
            holding=code in _HOLDING_CODES,
            hold=code == _HOLD_CODE,
            contact=bool(f["sim.contact"][k] > 0.5),
            on_table=bool(on_table[k]) if k < on_table.size else False,
            dropped=bool(f["sim.dropped"][k] > 0.5),
            water_g=float(f["sim.water_g"][k]),
        )

    return stop


#: The paper-literal controller's model files, beside the shipped ones: a one-class density and a
#: policy on the paper's dtheta label (agpt-train --set stability.mode=density
#: --set adaptation.target=dtheta; README "Reproducing the shipped models").
def _engine_for(spec: RunSpec) -> Any:
    from agpt.control.episode import load_engine
    from agpt.core import MODELS_DIR

    root = Path(spec.models_dir) if spec.models_dir else Path(MODELS_DIR)
    entry = BY_NAME[spec.controller]
    sub = entry.models_subdir
    return load_engine(root / sub if sub else root, entry.policy_file)


def _run_controller(
    spec: RunSpec, on_tick: Sequence[Callable[[Controller], None]] = ()
) -> tuple[Series, dict[str, Any]]:
    """One run; ``on_tick``: more of the controller's tick hooks (a tool's probes)."""
    from agpt.control.backend import SimBackend
    from agpt.control.loop import Controller
    from agpt.eval.slip_servo import SlipServoController
    from agpt.sim.sensors import sensor_variant
    from agpt.sim.world import SimWorld

    sensor = sensor_variant(spec.sensor)
    world = SimWorld(
        spec.obj,
        seed=spec.seed,
        approach_mm=APPROACH_MM,
        skin=sensor.skin(),
        tactile=sensor.tactile(),
    )
    backend = SimBackend(world, spec.disturbances)
    engine = _engine_for(spec)
    entry = BY_NAME[spec.controller]
    cfg = ControllerConfig(adapt=entry.adapt, grip_mode=entry.grip_mode)
    if entry.configurable and spec.law_config:
        cfg = cfg.replace(**dict(spec.law_config))
    max_ticks = int(spec.max_duration_s * cfg.rate_hz) + 16
    ctrl: Controller
    if entry.kind == "slip_servo":
        ctrl = SlipServoController(
            backend,
            engine,
            cfg,
            params=spec.servo,
            object_width_mm=spec.obj.width_mm,
            max_ticks=max_ticks,
        )
    else:
        ctrl = Controller(
            backend,
            engine,
            cfg,
            object_width_mm=spec.obj.width_mm,
            max_ticks=max_ticks,
        )
    # The run log has no table-contact column: record it from the truth after every tick.
    on_table = np.zeros(max_ticks, dtype=bool)

    def record_table(c: Controller) -> None:
        k = c.log.n - 1
        if 0 <= k < max_ticks:
            on_table[k] = world.truth().on_table

    ctrl.on_tick.append(record_table)
    ctrl.on_tick.extend(on_tick)
    summary = ctrl.run(spec.max_duration_s, stop=_stopper(spec, on_table))
    c = ctrl.log.columns()
    state = c["fsm.state"]
    hold_ticks = np.flatnonzero(state == _HOLD_CODE)
    series = Series(
        t_s=c["timestamp"].copy(),
        holding=np.isin(state, _HOLDING_CODES),
        adapting=state == _ADAPT_CODE,
        command=c["action.opening"].astype(np.float64),
        command_force=c["action.force"].astype(np.float64),
        force_channel=ctrl._force_mode,
        opening=c["observation.opening"].copy(),
        force_n=c["observation.force_n"].copy(),
        normal_n=0.5 * (c["sim.normal_force_n.0"] + c["sim.normal_force_n.1"]),
        load_n=c["sim.load_force_n"].copy(),
        mass_g=c["sim.mass_g"].copy(),
        water_g=c["sim.water_g"].copy(),
        contact=c["sim.contact"] > 0.5,
        on_table=on_table[: ctrl.log.n].copy(),
        dropped=c["sim.dropped"] > 0.5,
        crushed=c["sim.crushed"] > 0.5,
        slip_mm=c["sim.slip_mm"].copy(),
        t_hold_s=float(c["timestamp"][hold_ticks[0]]) if hold_ticks.size else None,
    )
    info: dict[str, Any] = {
        "controller_outcome": summary.outcome,
        "adapt_count": summary.adapt_count,
        "fault_reason": summary.fault_reason,
        # MuJoCo reset an unstable state at this time (None: never); later ticks are not physics.
        "sim_unstable_t_s": world.truth().unstable_t_s,
        "placeholder_models": any(
            m.is_placeholder for m in (engine.stability, engine.policy, engine.grasp)
        ),
    }
    if isinstance(ctrl, SlipServoController):
        info["servo"] = ctrl.describe()
    return series, info


# -- the scripted expert -------------------------------------------------------------------------
def _run_expert(spec: RunSpec) -> tuple[Series, dict[str, Any]]:
    from agpt.demo.expert import OperatorConfig, ScriptedExpert
    from agpt.sim.lift import LiftProgram
    from agpt.sim.world import SimWorld

    cfg = ControllerConfig()
    config = BY_NAME[spec.controller].operator
    if spec.operator_config:  # a bad field fails here, before a world is built
        config = replace(config or OperatorConfig(), **dict(spec.operator_config))
    world = SimWorld(spec.obj, seed=spec.seed, approach_mm=0.0)
    world.connect()
    op = ScriptedExpert(
        spec.obj,
        seed=spec.seed,
        config=config,
        frame_dt_s=world.frame_dt_s,
        preview=world.peak_grip_load_n,  # read only by a teacher with preview_s > 0
    )
    n_max = int(spec.max_duration_s / world.frame_dt_s) + 2
    cols = {
        name: np.zeros(n_max)
        for name in (
            "t",
            "command",
            "command_force",
            "opening",
            "force",
            "normal",
            "load",
            "mass",
            "water",
            "slip",
        )
    }
    flags = {
        name: np.zeros(n_max, dtype=bool)
        for name in ("holding", "contact", "on_table", "dropped", "crushed")
    }
    watch = Watch(spec)
    windows: list[tuple[float, float]] = []
    lift = LiftProgram(world, cfg.lift_mm, cfg.lift_speed_mm_s)
    command = 1000.0
    n = 0
    while n < n_max:
        t = world.t_s
        gs = world.gripper.read_state()
        truth = world.truth()
        # The one lift-then-disturb program (agpt.sim.lift): lift once the operator judges the
        # grasp stable, then the disturbances, timed from the end of the lift.
        first_hold = False
        step = lift.step(ready=op.phase == "hold", holding=op.phase == "lift")
        if step == "lift":
            op.phase = "lift"
        elif step == "lifted":
            op.phase = "hold"
            first_hold = True
            for d in spec.disturbances:
                world.add_disturbance(replace(d, start_s=d.start_s + t))
                windows.append((d.start_s + t, d.start_s + t + d.duration_s))
        op.disturbance_active = any(a <= t < b for a, b in windows)
        op.disturbance_announced = False
        u = op.step(t, truth, gs)
        if u is not None:
            command = float(
                world.gripper.command(u, op.config.command_speed, op.force_units).opening
            )
        cols["t"][n] = t
        cols["command"][n] = command
        cols["command_force"][n] = op.force_units
        cols["opening"][n] = gs.opening
        cols["force"][n] = gs.force_n
        cols["normal"][n] = 0.5 * (truth.normal_force_n[0] + truth.normal_force_n[1])
        cols["load"][n] = truth.load_force_n
        cols["mass"][n] = truth.mass_g
        cols["water"][n] = truth.water_g
        cols["slip"][n] = truth.slip_mm
        holding = op.phase in ("lift", "hold", "disturb")
        contact = truth.pad_contact[0] and truth.pad_contact[1]
        flags["holding"][n] = holding
        flags["contact"][n] = contact
        flags["on_table"][n] = truth.on_table
        flags["dropped"][n] = truth.dropped
        flags["crushed"][n] = truth.crushed
        n += 1
        if watch.update(
            t,
            holding=holding,
            hold=first_hold,
            contact=contact,
            on_table=truth.on_table,
            dropped=truth.dropped,
            water_g=truth.water_g,
        ):
            break
        world.tick()
    series = Series(
        t_s=cols["t"][:n],
        holding=flags["holding"][:n],
        adapting=np.zeros(n, dtype=bool),
        command=cols["command"][:n],
        command_force=cols["command_force"][:n],
        force_channel=True,
        opening=cols["opening"][:n],
        force_n=cols["force"][:n],
        normal_n=cols["normal"][:n],
        load_n=cols["load"][:n],
        mass_g=cols["mass"][:n],
        water_g=cols["water"][:n],
        contact=flags["contact"][:n],
        on_table=flags["on_table"][:n],
        dropped=flags["dropped"][:n],
        crushed=flags["crushed"][:n],
        slip_mm=cols["slip"][:n],
        t_hold_s=watch.t_hold,
    )
    outcome = "holding" if watch.t_hold is not None else "not_grasped"
    return series, {
        "controller_outcome": outcome,
        "adapt_count": 0,
        "fault_reason": "",
        "placeholder_models": False,
        "expert_delay_s": round(float(op.delay_s), 4),
        "sim_unstable_t_s": world.truth().unstable_t_s,
    }


# -- one run -------------------------------------------------------------------------------------
def run_spec(spec: RunSpec, on_tick: Sequence[Callable[[Controller], None]] = ()) -> dict[str, Any]:
    """Run one spec (in this process) and return its flat result dict; ``on_tick``: more of
    the controller's tick hooks (a controller run only: the DAgger rollouts' recorder)."""
    from agpt.eval.metrics import load_class, pour_metrics, suite_metrics

    if spec.controller not in CONTROLLERS:
        raise ValueError(
            f"unknown controller {spec.controller!r} (known: {', '.join(CONTROLLERS)})"
        )
    t0 = time.perf_counter()
    if BY_NAME[spec.controller].kind == "expert":
        series, info = _run_expert(spec)
    else:
        series, info = _run_controller(spec, on_tick)
    cpu_s = time.perf_counter() - t0
    metrics = pour_metrics(series, spec) if spec.pour else suite_metrics(series, spec)
    result: dict[str, Any] = {
        **spec.row_head(),
        "limit_g": round(spec.obj.holding_limit_g(MAX_FORCE_N), 2),
        "full_g": round(spec.obj.full_mass_g, 2),
        "sim_s": round(float(series.t_s[-1]) if series.t_s.size else 0.0, 3),
        "wall_s": round(cpu_s, 3),
        **info,
        **metrics,
    }
    if not spec.pour:
        result["peak_load_n"] = round(spec.peak_load_n, 4)
        result["below_limit"] = spec.below_limit
        result["load_fraction"] = round(spec.load_fraction, 4)
        result["load_class"] = load_class(spec.load_fraction)
    if spec.keep_series:
        result["series"] = series.downsample(4)
    return result


def pour_spec(
    obj: ObjectSpec,
    controller: str,
    seed: int,
    *,
    rate_g_s: float,
    start_s: float = 1.0,
    jitter: float = 0.1,
    full_hold_s: float = 1.0,
    protocol: str = "table1",
    models_dir: str = "",
    servo: SlipServoParams | None = None,
    keep_series: bool = False,
) -> RunSpec:
    """The Table I protocol for one object: pour at ``rate_g_s`` from ``start_s`` after the first
    hold until the object drops or is full (then ``full_hold_s`` more)."""
    fill_s = obj.capacity_g / rate_g_s  # the scenario's pour (the world's), not the controller's
    pour = Pour(start_s=start_s, duration_s=fill_s * 1.5 + 5.0, rate_g_s=rate_g_s, jitter=jitter)
    return RunSpec(
        protocol=protocol,
        case="pour",
        controller=controller,
        obj=obj,
        seed=seed,
        disturbances=(pour,),
        window_s=(start_s, start_s + pour.duration_s),
        full_hold_s=full_hold_s,
        max_duration_s=PRE_HOLD_BUDGET_S
        + start_s
        + fill_s * (1.0 + 3.0 * jitter)
        + full_hold_s
        + 1.0,
        models_dir=models_dir,
        servo=servo or SlipServoParams(),
        keep_series=keep_series,
    )

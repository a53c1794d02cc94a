"""The loop on the simulator: a whole grasp, what is sent is what is logged, each fault path."""

from __future__ import annotations

import subprocess
import sys
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

from agpt.control.backend import SimBackend
from agpt.control.config import ControllerConfig
from agpt.control.episode import SimEpisode, load_engine, make_sim
from agpt.control.loop import Controller
from agpt.control.states import STATE_CODES, State
from agpt.core import ModelError
from agpt.hardware.base import TactileFrame, TactileSensor

pytest.importorskip("mujoco")

# Hold-only for the sequencing and fault tests: with the placeholder models the stability score
# is meaningless, so adaptation is tested on its own below.
FAST = ControllerConfig(approach_timeout_s=3.0, adapt=False)


def controller(engine_factory, cfg: ControllerConfig = FAST, **episode: object) -> Controller:
    ep = SimEpisode(**{"object_name": "wine_bottle", "approach_mm": 10.0, **episode})  # type: ignore[arg-type]
    world, backend = make_sim(ep)
    return Controller(
        backend, engine_factory(), cfg, object_width_mm=world.object.width_mm, max_ticks=2000
    )


class SentRecorder:
    """Wraps the gripper to keep every command that reached it."""

    def __init__(self, ctrl: Controller) -> None:
        self.sent: list[tuple[int, int, int, int]] = []
        gripper = ctrl.backend.gripper
        inner = gripper.command

        def command(opening: int, speed: int, force: int):  # type: ignore[no-untyped-def]
            self.sent.append((ctrl.tick_index, opening, speed, force))
            return inner(opening, speed, force)

        gripper.command = command  # type: ignore[method-assign]


def states_of(ctrl: Controller) -> list[State]:
    codes = {v: k for k, v in STATE_CODES.items()}
    seq: list[State] = []
    for c in ctrl.log.columns()["fsm.state"]:
        s = codes[int(c)]
        if not seq or seq[-1] is not s:
            seq.append(s)
    return seq


def test_whole_grasp_is_placed(engine_factory) -> None:
    ctrl = controller(engine_factory)
    summary = ctrl.run(6.0, release_at_s=3.5)
    assert summary.outcome == "placed", summary.format()
    assert states_of(ctrl) == [
        State.IDLE,
        State.APPROACH,
        State.CLOSING,
        State.INITIAL_GRASP,
        State.LIFT,
        State.HOLD,
        State.RELEASE,
        State.IDLE,
    ]
    cols = ctrl.log.columns()
    assert np.all(np.diff(cols["timestamp"]) > 0)
    assert summary.timing["compute"].median_us > 0
    assert not ctrl.backend.world.truth().dropped


def test_what_is_sent_is_what_is_logged(engine_factory) -> None:
    ctrl = controller(engine_factory)
    rec = SentRecorder(ctrl)
    ctrl.run(3.0)
    cols = ctrl.log.columns()
    rows = np.flatnonzero(cols["action.sent"] == 1)
    logged = [
        (
            int(cols["frame_index"][k]),
            int(cols["action.opening"][k]),
            int(cols["action.speed"][k]),
            int(cols["action.force"][k]),
        )
        for k in rows
    ]
    assert logged == rec.sent
    assert len(rec.sent) >= 3  # approach, close, initial grasp at least


class FrozenAfter(TactileSensor):
    """A tactile stream that stops delivering new frames at t_s (a cable pulled)."""

    def __init__(self, inner: TactileSensor, backend: SimBackend, t_s: float) -> None:
        self.inner, self.backend, self.t_s = inner, backend, t_s
        self.last: TactileFrame | None = None

    def connect(self) -> None:
        self.inner.connect()

    def disconnect(self) -> None:
        self.inner.disconnect()

    def latest(self) -> TactileFrame | None:
        if self.backend.now_s() < self.t_s:
            self.last = self.inner.latest()
        return self.last

    def drain(self) -> list[TactileFrame]:
        return []


class NaNAt(FrozenAfter):
    """Delivers one frame of NaN readings at t_s (a broken driver or a corrupt replay)."""

    def latest(self) -> TactileFrame | None:
        f = self.inner.latest()
        if f is not None and abs(self.backend.now_s() - self.t_s) < 0.004:
            return TactileFrame(f.seq, f.t_us, np.full(32, np.nan), f.t_s)  # type: ignore[arg-type]
        return f


def _held_after_fault(ctrl: Controller, rec: SentRecorder) -> None:
    fault_tick = next(h.tick for h in ctrl.fsm.history if h.dest is State.FAULT)
    assert [s for s in rec.sent if s[0] >= fault_tick] == []  # default: no new command
    assert not ctrl.backend.world.truth().dropped  # the object is still held


def test_stale_tactile_stream_faults_and_keeps_the_grasp(engine_factory) -> None:
    ctrl = controller(engine_factory)
    ctrl.backend.tactile = FrozenAfter(ctrl.backend.tactile, ctrl.backend, 3.0)
    rec = SentRecorder(ctrl)
    summary = ctrl.run(4.0)
    assert summary.outcome == "fault"
    assert "tactile stream stale" in summary.fault_reason
    fault_t = next(h.t_s for h in ctrl.fsm.history if h.dest is State.FAULT)
    # The last frame arrived within a tick before 3.0 s; the watchdog fires 50 ms after it.
    assert fault_t == pytest.approx(3.0 + FAST.watchdog_ms / 1000, abs=2 / 160)
    _held_after_fault(ctrl, rec)


def test_gripper_fault_code(engine_factory) -> None:
    ctrl = controller(engine_factory)
    rec = SentRecorder(ctrl)
    ctrl.on_tick.append(
        lambda c: c.backend.world.gripper.inject_fault(4) if c.state is State.HOLD else None
    )
    summary = ctrl.run(4.0)
    assert summary.outcome == "fault"
    assert "gripper reports fault code 4" in summary.fault_reason
    _held_after_fault(ctrl, rec)


def test_nan_frame_faults(engine_factory) -> None:
    ctrl = controller(engine_factory)
    ctrl.backend.tactile = NaNAt(ctrl.backend.tactile, ctrl.backend, 2.5)
    summary = ctrl.run(3.0)
    assert summary.outcome == "fault"
    assert "bad tactile frame" in summary.fault_reason and "NaN" in summary.fault_reason


def test_fault_can_open_when_configured(engine_factory) -> None:
    ctrl = controller(engine_factory, FAST.replace(on_fault="open"))
    ctrl.backend.tactile = FrozenAfter(ctrl.backend.tactile, ctrl.backend, 3.0)
    rec = SentRecorder(ctrl)
    ctrl.run(3.5)
    fault_tick = next(h.tick for h in ctrl.fsm.history if h.dest is State.FAULT)
    after = [s for s in rec.sent if s[0] >= fault_tick]
    assert after and after[0][1] == 1000


def test_adaptation_applies_policy_within_the_safety_limits() -> None:
    from agpt.core import MODELS_DIR

    # The paper's law, with the paper-literal models (a policy on dtheta).
    cfg = FAST.replace(adapt=True, unstable_ticks=1, grip_mode="opening")
    ctrl = controller(lambda: load_engine(Path(MODELS_DIR) / "paper"), cfg)
    ctrl.run(3.5)
    cols = ctrl.log.columns()
    adapt = np.flatnonzero(cols["fsm.state"] == STATE_CODES[State.ADAPT])
    assert adapt.size > 10, "the placeholder stability model should call for adaptation"
    cmd = cols["action.opening"][adapt].astype(float)
    assert np.all(np.abs(np.diff(cmd)) <= cfg.max_dtheta_per_tick + 0.5 + 1e-9)  # rounding
    assert np.all(cmd >= np.floor(ctrl.fsm.opening_floor) - 0.5)
    # theta' = theta + dtheta, moved towards at most max_dtheta_per_tick per tick, above the floor.
    sp = cols["setpoint.opening"][adapt]
    wanted = cols["observation.opening"][adapt][1:] + cols["core.policy_dtheta"][adapt][1:]
    lim = cfg.max_dtheta_per_tick
    expected = np.maximum(np.clip(wanted, sp[:-1] - lim, sp[:-1] + lim), ctrl.fsm.opening_floor)
    assert np.allclose(sp[1:], expected, atol=1e-6)


def test_missing_model_file(tmp_path: Path) -> None:
    with pytest.raises(ModelError, match=r"stability\.safetensors"):
        load_engine(tmp_path)


def test_mismatched_model_file(tmp_path: Path) -> None:
    import shutil

    from agpt.core import MODELS_DIR
    from agpt.learning.export import export_stability
    from tests.core.helpers import synthetic_gmm

    for name in ("initial_grasp", "adaptation"):
        shutil.copy(MODELS_DIR / f"{name}.safetensors", tmp_path)
    export_stability(synthetic_gmm(2, 8, seed=0), tmp_path / "stability.safetensors", threshold=0.0)
    with pytest.raises(ModelError, match=r"stability\.safetensors: a stability model of 8 inputs"):
        load_engine(tmp_path)


def test_cli_reports_model_errors(tmp_path: Path) -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "agpt.cli.controller", "--models", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2
    assert "error:" in proc.stderr and "stability.safetensors" in proc.stderr


@pytest.mark.parametrize("mode", ["hold_only", "grip_law", "learned_grip"])
def test_tick_path_does_not_grow_memory(engine_factory, mode: str) -> None:
    from agpt.control.episode import LEARNED_GRIP_FILE, load_engine
    from agpt.sim.catalog import load_builtin_objects
    from agpt.sim.world import SimWorld, TactileConfig

    # The simulated board keeps the last frames for drain() in a bounded buffer; make it small
    # so that it is full before the measurement and only the controller's own growth shows.
    obj = load_builtin_objects("test")["wine_bottle"]
    world = SimWorld(obj, approach_mm=10.0, tactile=TactileConfig(buffer_frames=64))
    # grip_law: the shipped force-channel path (grip law, slip statistic, limit-load fit);
    # learned_grip: the policy's set-point through the safety shell (its crush fit, the ring of
    # asks that confirms a rise).
    cfg = FAST.replace(adapt=mode != "hold_only")
    engine = engine_factory()
    if mode == "learned_grip":
        cfg = cfg.replace(grip_mode="policy")
        engine = load_engine(policy_file=LEARNED_GRIP_FILE)
    ctrl = Controller(SimBackend(world), engine, cfg, object_width_mm=obj.width_mm, max_ticks=2000)
    ctrl.backend.connect()
    ctrl.request_start()
    for _ in range(600):  # through the grasp into HOLD
        ctrl.step()
    assert ctrl.state in (State.HOLD, State.ADAPT)
    tracemalloc.start()
    try:
        before = tracemalloc.get_traced_memory()[0]
        for _ in range(800):
            ctrl.step()
        grown = tracemalloc.get_traced_memory()[0] - before
    finally:
        tracemalloc.stop()
    assert grown < 64 * 1024, f"{grown} bytes retained over 800 ticks"


def test_initial_grasp_rounds_towards_the_firmer_grip_but_not_past_the_floor() -> None:
    from agpt.control.fsm import Setpoint
    from agpt.control.safety import SafetyLayer

    safety = SafetyLayer(ControllerConfig())
    sp = Setpoint()
    sp.opening = 425.9
    assert safety.clamp(sp, State.INITIAL_GRASP, 400.0).opening == 425  # not 426
    assert sp.opening == 425.0  # kept by the set-point: the lift does not round it back
    sp.opening = 425.2
    assert safety.clamp(sp, State.INITIAL_GRASP, 425.2).opening == 426  # the floor wins
    sp.opening = 425.9
    assert safety.clamp(sp, State.LIFT, 400.0).opening == 426  # elsewhere: nearest


def test_adapt_closes_no_further_past_the_force_ratio(engine_factory) -> None:
    ctrl = controller(engine_factory, FAST.replace(adapt_force_ratio_max=3.0))
    ctrl.fsm.setpoint.opening = ctrl.fsm.measured_opening = 500.0
    ctrl._adapt_entry_force_n = 2.0
    ctrl.out[2] = -3.0  # the policy asks to close
    ctrl._grip_force_n = 5.9  # under 3 x 2 N: allowed
    assert ctrl.adapt_target() == pytest.approx(497.0)
    ctrl._grip_force_n = 6.1  # over it: hold the set-point
    assert ctrl.adapt_target() == 500.0 and ctrl.adapt_force_hits == 1
    ctrl.out[2] = 2.0  # loosening is never held back
    assert ctrl.adapt_target() == pytest.approx(502.0)


def test_press_target_does_not_follow_a_one_unit_flicker(engine_factory) -> None:
    """Held hard on glass the finger servo does not saturate (15 units of lead give about 10 N),
    so a target that followed the opening reading's flicker by one unit moved the force with it
    every frame, which the skin's slip statistic read as a slip that never ended."""
    cfg = ControllerConfig(approach_timeout_s=3.0, grip_min_n=14.0, lift_boost=0.0)
    ctrl = controller(engine_factory, cfg)
    stat: list[float] = []
    ctrl.on_tick.append(lambda c: stat.append(c.slip_stat))
    ctrl.run(3.5)
    cols = ctrl.log.columns()
    hold = np.flatnonzero(cols["fsm.state"] == STATE_CODES[State.HOLD])
    assert hold.size > 80
    last = hold[-80:]  # the last half second of the hold
    assert np.ptp(cols["action.opening"][last]) == 0.0
    assert np.ptp(cols["observation.force_n"][last]) < 0.1
    assert np.median(np.asarray(stat)[last]) < cfg.slip_stat

"""A recorded controller run, replayed through a fresh controller, makes the same decisions."""

from __future__ import annotations

from pathlib import Path

import pytest

from agpt.control.config import ControllerConfig
from agpt.control.episode import SimEpisode, load_engine, make_sim
from agpt.control.loop import Controller
from agpt.control.replay import command_differences, replay_run, replay_with_plan
from agpt.control.runlog_io import RunLogWriter

pytest.importorskip("mujoco")


def test_replay_reproduces_transitions_and_commands(tmp_path: Path) -> None:
    from agpt.sim.disturbances import Pour

    cfg = ControllerConfig()
    ep = SimEpisode(
        "tea_can", disturbances=[Pour(1.0, 10.0, 20.0)], duration_s=5.0, release_at_s=4.0
    )
    world, backend = make_sim(ep)
    ctrl = Controller(
        backend, load_engine(), cfg, object_width_mm=world.object.width_mm, max_ticks=900
    )
    with RunLogWriter(ctrl, tmp_path / "run") as w:
        original = ctrl.run(ep.duration_s, release_at_s=ep.release_at_s)
    replayed_ctrl, replayed = replay_run(w.path, load_engine(), cfg, release_at_s=4.0)
    assert replayed_ctrl.log.n == ctrl.log.n
    assert [(h.tick, h.trigger) for h in replayed.transitions] == [
        (h.tick, h.trigger) for h in original.transitions
    ]
    assert command_differences(replayed_ctrl) == []
    a, b = ctrl.log.columns(), replayed_ctrl.log.columns()
    assert (a["core.score"] == b["core.score"]).all()
    assert (a["core.policy_dtheta"] == b["core.policy_dtheta"]).all()


def test_replay_of_the_default_run_needs_only_the_log(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A plain agpt-controller (the wine bottle, 48 mm: its pre-grasp opening 900, not the
    saturated 1000 of a wide object; placed at 11 s) replays with identical commands from the
    log alone: meta.json carries the width, the release tick, the config, the gripper and the
    models' hashes."""
    import json

    from agpt.cli import controller, replay

    out = tmp_path / "runs"
    assert controller.main(["--no-png", "--out", str(out)]) == 0
    log = out / "sim_wine_bottle_adapt_seed0"
    meta = json.loads((log / "meta.json").read_text())
    rec = meta["controller"]
    assert rec["object_width_mm"] == 48.0 and rec["pregrasp_opening"] == 900.0
    assert rec["release_tick"] is not None and rec["release_tick"] > 0
    assert rec["gripper"] == {"profile": None, "max_force_n": 20.0, "stroke_mm": 70.0}
    assert rec["config"]["adapt"] is True
    assert all(len(m["sha256"]) == 64 for m in rec["models"].values())
    assert meta["episodes"][0]["frames"] == meta["counts"]["frames"] > 1000
    capsys.readouterr()
    assert replay.main([str(log)]) == 0
    captured = capsys.readouterr()
    assert "commands differ from the recorded run: 0" in captured.out
    assert "outcome: placed" in captured.out
    assert "warning" not in captured.err


def test_replay_names_models_that_differ_and_refuses_a_demonstration(tmp_path: Path) -> None:
    import json

    from agpt.cli import replay
    from agpt.data.replay import ReplayError

    cfg = ControllerConfig()
    ep = SimEpisode("wine_bottle", duration_s=1.5)
    world, backend = make_sim(ep)
    ctrl = Controller(
        backend, load_engine(), cfg, object_width_mm=world.object.width_mm, max_ticks=400
    )
    with RunLogWriter(ctrl, tmp_path / "run") as w:
        ctrl.run(ep.duration_s)
    meta_path = w.path / "meta.json"
    meta = json.loads(meta_path.read_text())
    meta["controller"]["models"]["stability"]["sha256"] = "0" * 64
    meta_path.write_text(json.dumps(meta))
    _, _, plan = replay_with_plan(w.path, load_engine())
    assert len(plan.model_mismatches) == 1 and plan.model_mismatches[0].startswith("stability")
    meta["info"]["writer"] = "agpt-teleop"
    meta_path.write_text(json.dumps(meta))
    with pytest.raises(ReplayError, match="written by agpt-teleop"):
        replay_with_plan(w.path, load_engine())
    assert replay.main([str(w.path)]) == 2


def test_a_run_that_fails_before_its_first_tick_leaves_no_log(tmp_path: Path) -> None:
    from agpt.hardware.errors import HardwareError

    _, backend = make_sim(SimEpisode("wine_bottle"))
    ctrl = Controller(backend, load_engine(), ControllerConfig(), max_ticks=100)

    def refuse() -> None:
        raise HardwareError("/dev/ttyUSB9: no such port")

    backend.connect = refuse  # type: ignore[method-assign]
    with pytest.raises(HardwareError), RunLogWriter(ctrl, tmp_path / "run"):
        ctrl.run(1.0)
    assert not (tmp_path / "run").exists()

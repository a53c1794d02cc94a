"""The DAgger loop end to end on a tiny set: behaviour cloning (the teacher drives) then a
round driven by the student, each round's closed-loop figures and decision errors, the best
round exported as a policy file the controller loads for grip_mode "policy"; and bad arguments
refused."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from agpt.control.episode import LEARNED_GRIP_FILE, load_engine
from agpt.eval.dagger import DaggerConfig, main, run_dagger
from agpt.executors import ProcessExecutor
from agpt.layout import GRIP_INPUTS, GRIP_OUTPUTS

pytestmark = pytest.mark.sim

#: One light training object (the shipped catalog's water bottle), so that a round is one run.
ONE_OBJECT = """
[water_bottle]
shape = "cylinder"
size_mm = [55.0, 160.0]
mass_g = 12.0
capacity_g = 330.0
friction = 0.40
wall_stiffness_n_per_mm = 1.2
crush_force_n = 3.0
"""


def test_dagger_on_a_tiny_set_end_to_end(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    objects = tmp_path / "one.toml"
    objects.write_text(ONE_OBJECT)
    cfg = DaggerConfig(
        rounds=2, objects=str(objects), cases=("pull_ramp_1w",), epochs=1, epochs_per_round=1
    )
    with ProcessExecutor(2, start_method="fork") as ex:
        summary = run_dagger(cfg, tmp_path / "out", tmp_path / "work", executor=ex, quiet=True)
    rounds = summary["rounds"]
    # Round 0: the teacher drives (through the shell); round 1: round 0's student; then round
    # 1's student is scored.
    assert [r["driver"] for r in rounds] == ["teacher", "learned_grip", "learned_grip"]
    assert all(r["runs"] == 1 for r in rounds)
    assert rounds[0]["ticks"] > 100 and rounds[1]["set_size"] > rounds[0]["set_size"]
    for r in rounds:
        f = r["figures"]
        assert f["errors"] == 0 and f["within_runs"] == 1
        assert f["vs_bound_mean"] is None or f["vs_bound_mean"] > 0.5
    # The decision errors on the held-out episodes: round 1's set holds two.
    f = rounds[1]["figures"]
    assert f["mae_policy_n"] > 0.0 and f["mae_keep_n"] > 0.0 and f["mae_mean_n"] > 0.0
    assert summary["chosen_round"] in (0, 1)
    written = json.loads((tmp_path / "work" / "dagger.json").read_text())
    assert written["chosen_round"] == summary["chosen_round"]
    assert "round 1 (learned_grip drives)" in capsys.readouterr().err
    exported = (tmp_path / "out" / LEARNED_GRIP_FILE).read_bytes()
    chosen = tmp_path / "work" / f"round{summary['chosen_round']}"
    assert (chosen / LEARNED_GRIP_FILE).read_bytes() == exported
    engine = load_engine(chosen, policy_file=LEARNED_GRIP_FILE)  # beside the other two models
    assert engine.policy.outputs == list(GRIP_OUTPUTS)
    assert engine.policy.features[-len(GRIP_INPUTS) :] == list(GRIP_INPUTS)


def test_bad_dagger_arguments_are_clear_errors(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["--rounds", "0", "--out", str(tmp_path), "--work", str(tmp_path)]) == 2
    assert "at least one round" in capsys.readouterr().err

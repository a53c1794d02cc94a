"""The sensor variants the evaluation can run on (agpt.sim.sensors): what each changes, and that
an evaluation run is built on the variant its spec names."""

from __future__ import annotations

import dataclasses

import pytest

from agpt.sim.sensors import VARIANTS, sensor_variant
from agpt.sim.skin import SkinConfig
from agpt.sim.tactile import TactileConfig


def test_each_variant_changes_one_thing() -> None:
    skin, board = SkinConfig(), TactileConfig()
    assert sensor_variant("nominal").skin() == skin
    assert sensor_variant("nominal").tactile() == board
    assert sensor_variant("noise_x2").skin().noise_counts == 2 * skin.noise_counts
    assert sensor_variant("noise_x2").tactile() == board
    assert sensor_variant("gains_20").skin() == dataclasses.replace(skin, gain_scatter=0.2)
    late = sensor_variant("latency_10ms").tactile()
    assert late.transport_latency_s == pytest.approx(board.transport_latency_s + 0.010)
    assert sensor_variant("latency_10ms").skin() == skin
    assert set(VARIANTS) == {"nominal", "noise_x2", "gains_20", "latency_10ms"}


def test_an_unknown_variant_is_named() -> None:
    with pytest.raises(ValueError, match=r"unknown sensor variant 'noisy'.*noise_x2"):
        sensor_variant("noisy")


@pytest.mark.sim
def test_an_evaluation_run_uses_its_specs_sensor(monkeypatch: pytest.MonkeyPatch) -> None:
    pytest.importorskip("mujoco")
    from agpt.eval import protocol
    from agpt.sim import world as world_mod
    from agpt.sim.catalog import find_object

    built: list[tuple[SkinConfig, TactileConfig]] = []
    original = world_mod.SimWorld.__init__

    def spy(self: world_mod.SimWorld, *args: object, **kwargs: object) -> None:
        original(self, *args, **kwargs)  # type: ignore[arg-type]
        built.append((self.skin_config, self.tactile_config))

    monkeypatch.setattr(world_mod.SimWorld, "__init__", spy)
    spec = protocol.pour_spec(find_object("test", "ink"), "grip_law", seed=0, rate_g_s=20.0)
    spec = dataclasses.replace(spec, max_duration_s=0.1, sensor="noise_x2")
    protocol.run_spec(spec)
    assert built and built[0][0].noise_counts == 2 * SkinConfig().noise_counts

"""No object fact but the width reaches a controller: the agpt controller and every evaluation
controller are built from the sensors, the models, a configuration and ``object_width_mm``."""

from __future__ import annotations

import dataclasses
import inspect
from typing import Any

import pytest

from agpt.control.config import ControllerConfig
from agpt.control.loop import Controller
from agpt.eval.controllers import CONTROLLERS
from agpt.eval.slip_servo import SlipServoController
from agpt.sim.catalog import ObjectSpec

#: What a controller may be given (besides self): devices, models, settings, the width, sizes.
ALLOWED = {
    "backend",
    "engine",
    "cfg",
    "params",
    "object_width_mm",
    "max_ticks",
    "calibration_ticks",
}
OBJECT_FIELDS = {f.name for f in dataclasses.fields(ObjectSpec)} - {"name"}


@pytest.mark.parametrize("cls", [Controller, SlipServoController])
def test_constructors_take_no_object_fact(cls: type) -> None:
    # **kwargs only forwards to Controller (the run-time test below checks what is passed).
    params = set(inspect.signature(cls.__init__).parameters) - {"self", "kwargs"}
    assert params <= ALLOWED, params - ALLOWED


def test_config_has_no_object_fact() -> None:
    names = {f.name for f in dataclasses.fields(ControllerConfig)}
    assert not names & OBJECT_FIELDS
    assert not any("crush" in n or "stiffness" in n or "friction" in n for n in names)


@pytest.mark.sim
@pytest.mark.parametrize(
    "controller", [c for c in CONTROLLERS if c not in ("expert", "truth_bound")]
)
def test_evaluation_builds_controllers_from_the_width_only(
    controller: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    pytest.importorskip("mujoco")
    from agpt.eval import protocol
    from agpt.sim.catalog import find_object

    seen: list[tuple[tuple[Any, ...], dict[str, Any]]] = []
    for cls in (Controller, SlipServoController):
        original = cls.__init__

        def spy(self: Any, *args: Any, _orig: Any = original, **kwargs: Any) -> None:
            if type(self) in (Controller, SlipServoController) and not seen:
                seen.append((args, kwargs))
            _orig(self, *args, **kwargs)

        monkeypatch.setattr(cls, "__init__", spy)
    obj = find_object("test", "milk_bottle")
    spec = protocol.pour_spec(obj, controller, seed=0, rate_g_s=20.0)
    spec = dataclasses.replace(spec, max_duration_s=0.2)
    protocol.run_spec(spec)
    assert seen, "no controller was constructed"
    args, kwargs = seen[0]
    for value in (*args, *kwargs.values()):
        assert not isinstance(value, ObjectSpec)
        if isinstance(value, ControllerConfig):
            assert value == ControllerConfig(adapt=value.adapt, grip_mode=value.grip_mode)
    assert set(kwargs) <= ALLOWED
    assert kwargs.get("object_width_mm") == obj.width_mm

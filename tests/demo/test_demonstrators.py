"""The scripted expert holds a training object through a pour; the careless operator drops it."""

from __future__ import annotations

import numpy as np
import pyarrow as pa
import pytest

pytest.importorskip("mujoco")

from agpt.demo.trial import TrialSpec, run_trial

# Jam jar (140 g, 140 g capacity, glass): 100 g poured over 1.2 s.
POUR = TrialSpec(
    trial_index=0,
    object="jam_jar",
    seed=5,
    disturbance="pour",
    amount=100.0,
    disturb_duration_s=1.2,
)


def test_expert_holds_through_a_pour() -> None:
    r = run_trial(POUR)
    t = r.table
    assert not r.dropped
    assert r.info["final_water_g"] > 95.0
    assert set(r.segments) == {"grasp", "hold", "adapt"}
    phases = t.column("phase").to_pylist()
    for p in ("approach", "close", "squeeze", "lift", "hold", "disturb"):
        assert p in phases
    # It answered the pour on the force channel: a firmer set-point as the water went in.
    a, b = r.segments["adapt"]
    stable = r.segments["grasp"][1]
    target = t.column("demo.target_force_n").to_numpy()
    assert target[b] > 1.3 * target[stable]
    force_units = t.column("action.force").to_numpy()
    assert force_units[b] > force_units[a]
    # ... a human margin (1.1-1.4 over the Coulomb minimum) when the hold was judged stable ...
    normal = t.column("sim.normal_force_n.0").to_numpy()
    load = t.column("sim.load_force_n").to_numpy()
    h0 = r.segments["hold"][0]
    need = load[h0 : h0 + 16].mean() / (2 * 0.6)  # jam jar: glass, mu 0.6
    assert 1.0 < normal[h0 : h0 + 16].mean() / need < 1.8
    # ... and a light grip: well under the 20 N cap, no crush.
    assert float(np.nanmax(normal[a : b + 1])) < 10.0
    assert not r.info["crushed"]
    # Labels: the held segment is stable where truth shows no slip; the grip decision label
    # is the set-point a quarter second ahead against the grip now.
    lab = t.column("label.stable").to_numpy()
    hb = r.segments["hold"][1]
    assert (lab[h0 : hb + 1] >= 0).all() and lab[h0 : hb + 1].mean() > 0.9
    dforce = t.column("label.dforce_n").to_numpy()
    assert np.isfinite(dforce).all()
    assert dforce[a : b + 1].mean() > 0.0  # tightening through the pour
    # The human delay is drawn per trial in 100..250 ms.
    assert 0.1 <= r.info["reaction_delay_s"] <= 0.25
    assert r.segments["grasp"][0] < r.segments["grasp"][1] < a


def test_careless_operator_drops_it() -> None:
    r = run_trial(TrialSpec(**{**POUR.as_info(), "operator": "careless", "direction": (0, 0, -1)}))
    assert r.dropped
    assert "drop" in r.segments
    lab = r.table.column("label.stable").to_numpy()
    a, b = r.segments["drop"]
    assert (lab[a : b + 1] == 0).all() and (lab[:a] == -1).all()


def test_same_spec_same_log() -> None:
    spec = TrialSpec(
        trial_index=3,
        object="plastic_cup",
        seed=2,
        disturbance="press",
        amount=0.2,
        profile="impulse",
        disturb_duration_s=0.3,
    )
    a, b = run_trial(spec).table, run_trial(spec).table
    assert a.schema == b.schema and a.num_rows == b.num_rows
    for name in a.column_names:
        x, y = a.column(name).combine_chunks(), b.column(name).combine_chunks()
        if pa.types.is_floating(x.type):  # NaN (unknown) compares unequal in Arrow
            assert np.array_equal(x.to_numpy(), y.to_numpy(), equal_nan=True), name
        else:
            assert x.equals(y), name

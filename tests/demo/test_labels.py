"""Marks -> segments -> labels (agpt.demo.labels): the rules, the errors, the label columns."""

from __future__ import annotations

import numpy as np
import pytest

from agpt.demo.labels import (
    SETTLE_S,
    Mark,
    MarkError,
    label_columns,
    marks_from_json,
    runs,
    segments_from_marks,
)

DT = 1.0 / 160.0
SETTLE = round(SETTLE_S / DT)


def seg(marks: list[Mark], n: int = 1000) -> dict[str, tuple[int, int]]:
    return {name: (a, b) for name, a, b in segments_from_marks(marks, n, DT).spans}


def test_a_held_demonstration() -> None:
    marks = [
        Mark("contact", 50, "sensor"),
        Mark("contact", 100, "sensor"),  # re-grasped: the last contact before "holds" counts
        Mark("stable", 200),
        Mark("lifted", 300, "sensor"),
        Mark("disturb_start", 400),
        Mark("disturb_end", 600),
        Mark("unstable", 450, "suggestion", end_frame=470),
        Mark("unstable", 150, "suggestion", end_frame=160),  # before the hold: not used
    ]
    found = segments_from_marks(marks, 1000, DT)
    assert [s[0] for s in found.spans] == ["grasp", "hold", "adapt"]
    assert seg(marks) == {"grasp": (100, 200), "hold": (300, 999), "adapt": (400, 600 + SETTLE)}
    assert found.unstable == [(450, 470)] and found.outcome == "grasp"
    assert any("outside the hold" in n for n in found.notes)
    # The adapt segment's settle is clipped to the episode.
    assert seg(marks, 610)["adapt"] == (400, 609)


def test_a_drop_wins_over_everything_but_a_discard() -> None:
    marks = [Mark("contact", 10), Mark("stable", 90), Mark("lifted", 120), Mark("slipped", 150)]
    found = segments_from_marks(marks, 400, DT)
    assert found.spans == [("drop", 10, 150)] and found.outcome == "drop"
    assert "the grasp is not used" in found.notes[0]
    assert segments_from_marks([*marks, Mark("discard", 200)], 400, DT).outcome == "discarded"
    assert segments_from_marks([*marks, Mark("discard", 200)], 400, DT).spans == []


def test_several_disturbances_and_a_missing_end() -> None:
    marks = [
        Mark("contact", 0),
        Mark("stable", 10),
        Mark("disturb_start", 100),
        Mark("disturb_end", 150),
        Mark("disturb_start", 300),
        Mark("disturb_end", 50),  # before any start: not used
    ]
    found = segments_from_marks(marks, 500, DT)
    assert [s for s in found.spans if s[0] == "adapt"] == [
        ("adapt", 100, 150 + SETTLE),
        ("adapt", 300, 499),
    ]
    assert any("no end mark" in n for n in found.notes)
    assert any("without a start" in n for n in found.notes)
    assert found.as_json()["adapt.1"] == [300, 499]


def test_marks_without_a_grasp_make_no_segment() -> None:
    found = segments_from_marks([Mark("contact", 5), Mark("disturb_start", 30)], 100, DT)
    assert found.spans == [] and found.outcome == "unmarked"
    assert "no 'stable'" in found.notes[0]


@pytest.mark.parametrize(
    ("marks", "message"),
    [
        ([Mark("stable", 20)], "'stable' at frame 20 with no 'contact' before it"),
        ([Mark("contact", 30), Mark("slipped", 20)], "'slipped' at frame 20 with no 'contact'"),
        ([Mark("contact", 0), Mark("stable", 5), Mark("stable", 9)], "2 'stable' marks"),
        ([Mark("contact", 0), Mark("stable", 100)], "outside the episode"),
    ],
)
def test_contradicting_marks_are_errors(marks: list[Mark], message: str) -> None:
    with pytest.raises(MarkError, match=message) as exc:
        segments_from_marks(marks, 50, DT, where="log x: episode 3")
    assert "log x: episode 3" in str(exc.value)


def test_mark_checks_and_json() -> None:
    with pytest.raises(MarkError, match="unknown mark kind"):
        Mark("grasp", 3)
    with pytest.raises(MarkError, match="unknown source"):
        Mark("stable", 3, "oracle")
    with pytest.raises(MarkError, match="end_frame is for unstable and takeover"):
        Mark("unstable", 3)
    with pytest.raises(MarkError, match="end_frame is for"):
        Mark("stable", 3, end_frame=5)
    with pytest.raises(MarkError, match="bad mark"):
        marks_from_json([{"frame": 3}])
    m = Mark("unstable", 3, "truth", end_frame=9, note="n")
    assert marks_from_json([m.as_json()]) == [m]


def test_label_columns() -> None:
    n = 400
    opening = np.linspace(700, 600, n).astype(np.int16)
    action = (opening - 5).astype(np.int16)
    force_units = np.full(n, 100, np.int16)
    force_units[200:] = 300
    force_n = np.full(n, 2.0, np.float32)
    found = segments_from_marks(
        [
            Mark("contact", 10),
            Mark("stable", 50),
            Mark("lifted", 100),
            Mark("unstable", 150, end_frame=155),
            Mark("disturb_start", 180),
            Mark("disturb_end", 220),
        ],
        n,
        DT,
    )
    cols = label_columns(
        opening=opening,
        action_opening=action,
        action_force=force_units,
        force_n=force_n,
        segments=found,
        max_force_n=20.0,
        frame_dt_s=DT,
    )
    seg_ = np.array(cols["label.segment"].to_pylist())
    assert (seg_[10:51] == "grasp").all() and seg_[9] == "" and seg_[51] == ""
    assert (seg_[100:180] == "hold").all() and (seg_[180 : 220 + SETTLE + 1] == "adapt").all()
    stable = cols["label.stable"].to_numpy()
    assert (stable[10:51] == 1).all() and (stable[:10] == -1).all()
    assert (stable[150:156] == 0).all() and stable[149] == 1 and stable[156] == 1
    target = cols["label.target_opening"].to_numpy()
    assert (target[10:51] == opening[50]).all() and (target[51:] == -1).all()
    assert np.allclose(cols["label.dtheta"].to_numpy(), -5.0)
    # dforce: the set-point 40 ticks (0.25 s) ahead, in N, minus the grip now (2 N).
    dforce = cols["label.dforce_n"].to_numpy()
    assert dforce[0] == pytest.approx(0.0) and dforce[160] == pytest.approx(4.0)
    assert dforce[-1] == pytest.approx(4.0)  # the last ticks look as far as the episode goes


def test_runs() -> None:
    assert runs([0, 1, 1, 0, 1], offset=10) == [(11, 12), (14, 14)]
    assert runs(np.zeros(4, bool)) == []

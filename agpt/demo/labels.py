"""Marks -> segments -> ``label.*`` columns: the one labelling code path (docs/data.md).

Every demonstration, teleoperated on hardware or on the simulator or played by the scripted
demonstrators, is labelled from the same thing: a list of :class:`Mark` per episode, each a
moment (a tick) and what happened there. A person makes them with keys during teleoperation
(:mod:`agpt.demo.teleop`); the sensors add the ones they can tell on their own (first contact,
the arm up); the simulated trials derive theirs from simulator truth (:mod:`agpt.demo.trial`).
:func:`segments_from_marks` turns the marks into the paper's segments and :func:`label_columns`
turns the segments into the label columns. Neither looks at a ``sim.*`` column: truth reaches
the labels of a simulated trial only through its marks, as a person's judgement does.

Marks (``kind``, the tick ``frame`` it refers to, ``source``):

=================  =========================================================================
``contact``        a pad touches the object (sensor / truth); starts a ``grasp`` or ``drop``
``stable``         "grasp holds" (key ``g``): ends the ``grasp`` segment; its opening is the
                   initial grasp's target
``lifted``         the arm is up with the object (the arm's pose, or key ``l``): the ``hold``
                   segment runs from here to the end of the episode
``disturb_start``  "disturbance starts" (key ``d``) ...
``disturb_end``    ... "ends" (``d`` again): an ``adapt`` segment to the end + ``settle_s``
``slipped``        "slipped" (key ``x``, or a confirmed drop suggestion): the grasp failed; a
                   ``drop`` segment from the contact before it to here, unstable
``unstable``       ticks ``frame`` .. ``end_frame`` of a hold where the object slid (a
                   confirmed slip suggestion; truth in simulated trials): unstable there
``discard``        this demonstration is not used (key ``k``)
``takeover``       ticks ``frame`` .. ``end_frame`` of a hold where a person set the grip over
                   a running learned grip (``agpt-teleop --policy``, agpt.demo.takeover):
                   the log's ``shell.teacher_n`` there is the person's ask
=================  =========================================================================

Segments, in the order they are written to ``label.segment`` (a later one shows over an
earlier one): ``grasp`` = the last ``contact`` at or before the ``stable`` mark .. that mark;
``hold`` = ``lifted`` .. the last tick (when there is a grasp, ``lifted`` after it and at least
one tick after it); ``adapt`` = each ``disturb_start`` .. its ``disturb_end`` + ``settle_s``
(clipped to the episode; only with a grasp); ``takeover`` = each ``takeover`` mark's ticks
within the hold; or, when the episode has a ``slipped`` mark, only ``drop`` = the last
``contact`` at or before it .. the mark.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt
import pyarrow as pa

from agpt.data.schema import DFORCE_HORIZON_S, LABEL_COLUMNS, SPAN_MARKS
from agpt.hardware.base import UNITS_MAX

#: Every mark kind and what it means (the key that makes it during teleoperation).
MARK_KINDS: dict[str, str] = {
    "contact": "a pad touches the object (sensors)",
    "stable": "grasp holds [g]: ends the grasp segment, its opening is the target",
    "lifted": "the arm is up with the object [l, or the arm]: the hold segment starts",
    "disturb_start": "disturbance starts [d]: an adapt segment starts",
    "disturb_end": "disturbance ends [d]: the adapt segment ends (plus settle_s)",
    "slipped": "slipped / dropped [x, or a confirmed drop suggestion]: a drop segment",
    "unstable": "the object slid over these ticks of the hold (a confirmed slip suggestion)",
    "discard": "do not use this demonstration [k]",
    "takeover": "a person set the grip over these ticks of a running learned grip [f, s]",
}
#: Who made a mark.
MARK_SOURCES = ("key", "sensor", "suggestion", "truth")
#: Marks that segment an episode (``contact`` alone does not).
SEGMENTING = (
    "stable", "slipped", "disturb_start", "disturb_end", "lifted", "unstable", "discard",
    "takeover",
)  # fmt: skip
#: How long after a disturbance ends its adapt segment goes on (the settle of the protocol).
SETTLE_S = 0.3
SEGMENT_ORDER = ("grasp", "hold", "adapt", "takeover", "drop")
#: A log's sidecar: one JSON line ``{"episode_index": e, "marks": [...]}`` per change, written as
#: the marks are made (agpt-teleop), so a recording whose meta.json never got its episode entry
#: (kill -9) keeps them; meta.json's episode entries win where they have marks.
MARKS_SIDECAR = "marks.jsonl"
LABEL_NAMES = tuple(c.name for c in LABEL_COLUMNS)


class MarkError(ValueError):
    """Marks that cannot be turned into segments; the message names the episode and marks."""


@dataclass(frozen=True, slots=True)
class Mark:
    """One event of a demonstration: ``kind`` at tick ``frame`` (see the module doc)."""

    kind: str
    frame: int
    source: str = "key"
    end_frame: int | None = None  # span kinds only (SPAN_MARKS): the last tick of the interval
    note: str = ""

    def __post_init__(self) -> None:
        if self.kind not in MARK_KINDS:
            raise MarkError(f"unknown mark kind {self.kind!r} (known: {', '.join(MARK_KINDS)})")
        if self.source not in MARK_SOURCES:
            raise MarkError(f"mark {self.kind!r}: unknown source {self.source!r}")
        if (self.end_frame is None) == (self.kind in SPAN_MARKS):
            raise MarkError(
                f"mark {self.kind!r}: end_frame is for {' and '.join(SPAN_MARKS)} marks only, "
                "and they need one"
            )
        if self.end_frame is not None and self.end_frame < self.frame:
            raise MarkError(f"mark {self.kind!r} ends ({self.end_frame}) before it starts")

    def as_json(self) -> dict[str, Any]:
        d: dict[str, Any] = {"kind": self.kind, "frame": int(self.frame), "source": self.source}
        if self.end_frame is not None:
            d["end_frame"] = int(self.end_frame)
        if self.note:
            d["note"] = self.note
        return d

    @classmethod
    def from_json(cls, d: Mapping[str, Any]) -> Mark:
        try:
            end = d.get("end_frame")
            return cls(
                kind=str(d["kind"]),
                frame=int(d["frame"]),
                source=str(d.get("source", "key")),
                end_frame=None if end is None else int(end),
                note=str(d.get("note", "")),
            )
        except (KeyError, TypeError, ValueError) as exc:
            if isinstance(exc, MarkError):
                raise
            raise MarkError(f"bad mark {dict(d)!r}: {exc}") from exc


def marks_from_json(items: Iterable[Mapping[str, Any]]) -> list[Mark]:
    return [Mark.from_json(d) for d in items]


@dataclass(slots=True)
class Segments:
    """What :func:`segments_from_marks` found in one episode."""

    #: (name, first tick, last tick), inclusive, in :data:`SEGMENT_ORDER` order.
    spans: list[tuple[str, int, int]] = field(default_factory=list)
    #: Ticks (first, last) of the hold labelled unstable.
    unstable: list[tuple[int, int]] = field(default_factory=list)
    #: "grasp" (a grasp segment), "drop", "discarded" or "unmarked" (no segment).
    outcome: str = "unmarked"
    #: Things the builder reports (marks that were not used, and why).
    notes: list[str] = field(default_factory=list)

    def first(self, name: str) -> tuple[int, int] | None:
        for n, a, b in self.spans:
            if n == name:
                return a, b
        return None

    def as_json(self) -> dict[str, Any]:
        """``{name: [first, last]}`` (several adapt segments: ``adapt``, ``adapt.1`` ...)."""
        out: dict[str, Any] = {}
        for n, a, b in self.spans:
            key, k = n, 1
            while key in out:
                key, k = f"{n}.{k}", k + 1
            out[key] = [a, b]
        return out


def _contact_before(contacts: Sequence[int], mark: Mark, where: str, hint: str) -> int:
    """The last 'contact' mark's frame at or before ``mark``; a MarkError naming ``hint`` (what
    to do about it) when there is none."""
    before = [f for f in contacts if f <= mark.frame]
    if not before:
        raise MarkError(
            f"{where}: '{mark.kind}' at frame {mark.frame} with no 'contact' before it (the pads "
            f"never touched: {hint})"
        )
    return max(before)


def segments_from_marks(
    marks: Sequence[Mark],
    n_frames: int,
    frame_dt_s: float,
    *,
    settle_s: float = SETTLE_S,
    where: str = "episode",
) -> Segments:
    """The segments of one episode of ``n_frames`` ticks from its marks (see the module doc).

    Raises :class:`MarkError` (naming ``where``) for marks that contradict each other: a tick
    outside the episode, a grasp or drop without a contact before it, two ``stable`` marks."""
    seg = Segments()
    for m in marks:
        last = m.end_frame if m.end_frame is not None else m.frame
        if m.frame < 0 or last >= n_frames:
            raise MarkError(
                f"{where}: mark {m.kind!r} at frame {m.frame} outside the episode "
                f"(frames 0..{n_frames - 1})"
            )
    by: dict[str, list[Mark]] = {k: [] for k in MARK_KINDS}
    for m in sorted(marks, key=lambda m: (m.frame, m.kind)):
        by[m.kind].append(m)
    if by["discard"]:
        seg.outcome = "discarded"
        return seg
    contacts = [m.frame for m in by["contact"]]
    last = n_frames - 1
    if by["slipped"]:
        s = by["slipped"][0].frame
        c = _contact_before(
            contacts, by["slipped"][0], where, "undo the mark, or check the tactile calibration"
        )
        seg.spans.append(("drop", c, s))
        seg.outcome = "drop"
        if len(by["slipped"]) > 1:
            seg.notes.append(f"{len(by['slipped'])} 'slipped' marks: the first one is used")
        if by["stable"]:
            seg.notes.append(
                f"'stable' at frame {by['stable'][0].frame}, then 'slipped' at {s}: a drop "
                "segment, the grasp is not used"
            )
        return seg
    if len(by["stable"]) > 1:
        frames = ", ".join(str(m.frame) for m in by["stable"])
        raise MarkError(
            f"{where}: {len(by['stable'])} 'stable' marks (frames {frames}): one grasp per "
            "demonstration (undo a mark with z, or start the next demonstration with t)"
        )
    if not by["stable"]:
        if by["disturb_start"] or by["lifted"] or by["unstable"] or by["takeover"]:
            seg.notes.append("no 'stable' (grasp holds) mark: its other marks are not used")
        return seg
    b = by["stable"][0].frame
    a = _contact_before(contacts, by["stable"][0], where, "check the tactile calibration")
    seg.spans.append(("grasp", a, b))
    seg.outcome = "grasp"
    hold: tuple[int, int] | None = None
    if by["lifted"]:
        h = by["lifted"][0].frame
        if h < b:
            seg.notes.append(f"'lifted' at frame {h} before the grasp held ({b}): no hold")
        elif last > h:
            hold = (h, last)
            seg.spans.append(("hold", h, last))
    settle = round(settle_s / frame_dt_s)
    starts = [m.frame for m in by["disturb_start"]]
    ends = [m.frame for m in by["disturb_end"]]
    for i, s in enumerate(starts):
        nxt = starts[i + 1] if i + 1 < len(starts) else n_frames
        mine = [e for e in ends if s <= e < nxt]
        if mine:
            e = mine[0]
        else:
            e = min(nxt, n_frames) - 1
            seg.notes.append(f"disturbance from frame {s} has no end mark: ends at frame {e}")
        seg.spans.append(("adapt", s, min(last, e + settle)))
    stray = [e for e in ends if not any(s <= e for s in starts)]
    if stray:
        seg.notes.append(f"'disturb_end' at frames {stray} without a start: not used")
    for kind in SPAN_MARKS:
        for m in by[kind]:
            assert m.end_frame is not None
            if hold is None or m.end_frame < hold[0] or m.frame > hold[1]:
                seg.notes.append(f"{kind!r} {m.frame}..{m.end_frame} outside the hold: not used")
                continue
            span = (max(m.frame, hold[0]), min(m.end_frame, hold[1]))
            if kind == "unstable":
                seg.unstable.append(span)
            else:
                seg.spans.append((kind, *span))
    return seg


def runs(mask: npt.ArrayLike, offset: int = 0) -> list[tuple[int, int]]:
    """(first, last) index of every run of True in ``mask``, shifted by ``offset``."""
    m = np.asarray(mask, dtype=bool)
    if not m.any():
        return []
    d = np.diff(np.concatenate([[0], m.astype(np.int8), [0]]))
    starts = np.flatnonzero(d == 1)
    ends = np.flatnonzero(d == -1) - 1
    return [(int(a) + offset, int(b) + offset) for a, b in zip(starts, ends, strict=True)]


def label_columns(
    *,
    opening: npt.ArrayLike,
    action_opening: npt.ArrayLike,
    action_force: npt.ArrayLike,
    force_n: npt.ArrayLike,
    segments: Segments,
    max_force_n: float,
    frame_dt_s: float,
) -> dict[str, pa.Array]:
    """The ``label.*`` columns of one episode (docs/data.md) from its segments and the four
    observation / action columns they are defined on -- nothing else of the log.

    * ``label.segment``: the segment name per tick (``""`` outside);
    * ``label.stable``: 1 in ``grasp``, 0 in ``drop``, in ``hold`` 1 except the ``unstable``
      ticks (0); -1 elsewhere;
    * ``label.target_opening``: over a ``grasp`` segment, the opening at its last tick; -1;
    * ``label.dtheta``: ``action.opening - observation.opening``;
    * ``label.dforce_n``: the force set-point (``action.force`` in N) ``DFORCE_HORIZON_S``
      ahead minus the measured grip ``observation.force_n`` (the last ticks look as far ahead
      as the episode goes).
    """
    theta = np.asarray(opening)
    n = len(theta)
    seg = np.full(n, "", dtype=object)
    stable = np.full(n, -1, dtype=np.int8)
    target = np.full(n, -1, dtype=np.int16)
    for name, a, b in segments.spans:
        seg[a : b + 1] = name
        if name == "grasp":
            stable[a : b + 1] = 1
            target[a : b + 1] = theta[b]
        elif name == "drop":
            stable[a : b + 1] = 0
        elif name == "hold":
            stable[a : b + 1] = 1
            for u0, u1 in segments.unstable:
                stable[u0 : u1 + 1] = 0
    action = np.asarray(action_opening).astype(np.float32)
    dtheta = action - theta.astype(np.float32)
    h = max(1, round(DFORCE_HORIZON_S / frame_dt_s))
    cmd_n = np.asarray(action_force).astype(np.float64) * max_force_n / UNITS_MAX
    ahead = np.concatenate([cmd_n[h:], np.full(min(h, n), cmd_n[-1] if n else 0.0)])[:n]
    measured_n = np.nan_to_num(np.asarray(force_n).astype(np.float64))
    dforce = (ahead - measured_n).astype(np.float32)
    return {
        "label.segment": pa.array(seg.tolist(), type=pa.string()),
        "label.stable": pa.array(stable),
        "label.target_opening": pa.array(target),
        "label.dtheta": pa.array(dtheta),
        "label.dforce_n": pa.array(dforce),
    }


#: The log columns :func:`label_table` reads (and nothing else).
LABEL_INPUTS = ("observation.opening", "action.opening", "action.force", "observation.force_n")


def label_table(
    table: pa.Table, segments: Segments, *, max_force_n: float, frame_dt_s: float
) -> pa.Table:
    """``table`` (one episode, tick order) with its ``label.*`` columns (re)computed from
    ``segments``; columns missing from the table are added after the others."""

    def col(name: str) -> np.ndarray:
        return np.asarray(table.column(name).to_numpy(zero_copy_only=False))

    cols = label_columns(
        opening=col("observation.opening"),
        action_opening=col("action.opening"),
        action_force=col("action.force"),
        force_n=col("observation.force_n"),
        segments=segments,
        max_force_n=max_force_n,
        frame_dt_s=frame_dt_s,
    )
    for name, arr in cols.items():
        i = table.schema.get_field_index(name)
        table = table.append_column(name, arr) if i < 0 else table.set_column(i, name, arr)
    return table

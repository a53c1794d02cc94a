"""Training data: per-episode features from ``episodes/`` and the three training sets.

Features come from :mod:`agpt.features` (the definition the controller runs), computed per
episode with the calibration the controller takes: the first ``calibration_ticks`` frames, pads
unloaded. The sets (``initial_grasp``, ``stability``, ``adaptation``; docs/data.md) point at
ticks of those episodes.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from agpt.layout import INITIAL_GRASP_FEATURES, LAYOUT, N_TAXELS, Layout
from agpt.learning.fit import GraspTrainConfig

F64 = npt.NDArray[np.float64]
F32 = npt.NDArray[np.float32]


#: The run-log columns the learned grip's inputs read beyond the skin (agpt.control.runlog),
#: by features_from_log's keyword: the raw load cue and the lift probe's result.
GRIP_LOG_COLUMNS = {
    "load_shift_mm": "load.raw_shift_mm",
    "anchor_shift_mm": "shell.anchor_shift_mm",
    "anchor_n": "shell.anchor_n",
}


class TrainingDataError(ValueError):
    """The dataset cannot be trained on; the message names the file, set or column."""


#: Adaptation labels the policy can learn (``adaptation.target``; docs/data.md).
ADAPT_TARGETS = ("dforce_n", "dtheta")


# -- data ----------------------------------------------------------------------------------------
@dataclass
class EpisodeFeatures:
    stability: dict[int, F64]
    policy: dict[int, F32]
    grasp: dict[int, F32]
    objects: dict[int, str]


def _fixed_list(table: Any, name: str, width: int) -> np.ndarray:
    col = table.column(name).combine_chunks()
    return np.asarray(col.flatten().to_numpy(zero_copy_only=False)).reshape(-1, width)


def load_episode_features(
    data_dir: Path, calibration_ticks: int = 16, layout: Layout = LAYOUT
) -> EpisodeFeatures:
    """Every episode's features (agpt.features.features_from_log); ``layout`` decides the
    stability vector (the paper's X, or X with the skin's change) and, for the learned grip's
    layout, reads its load cue and probe inputs from the log's columns (agpt.control.runlog)."""
    from agpt.data.reader import LogSchemaError, read_log
    from agpt.features import features_from_log
    from agpt.hardware.tactile import Calibration

    path = data_dir / "episodes"
    try:
        log = read_log(path)
    except (LogSchemaError, OSError, FileNotFoundError) as exc:
        raise TrainingDataError(f"{path}: cannot read the episodes ({exc})") from exc
    t = log.table
    for col in (
        "episode_index",
        "frame_index",
        "observation.tactile",
        "observation.opening",
        "observation.pose",
        *(GRIP_LOG_COLUMNS.values() if layout.grip else ()),
    ):
        if col not in t.column_names:
            why = (
                " (the learned grip's inputs: a run of the learned grip)"
                if col in GRIP_LOG_COLUMNS.values()
                else ""
            )
            raise TrainingDataError(f"{path}: column {col!r} missing{why}")
    ep = t.column("episode_index").to_numpy()
    frame = t.column("frame_index").to_numpy()
    counts = _fixed_list(t, "observation.tactile", N_TAXELS)
    opening = t.column("observation.opening").to_numpy().astype(np.float64)
    pose = _fixed_list(t, "observation.pose", 7).astype(np.float64)
    objects = {
        int(e["episode_index"]): str(e.get("object", "?")) for e in log.meta.get("episodes", [])
    }
    out = EpisodeFeatures({}, {}, {}, objects)
    order = np.lexsort((frame, ep))
    ep, frame = ep[order], frame[order]
    counts, opening, pose = counts[order], opening[order], pose[order]
    grip_columns = GRIP_LOG_COLUMNS if layout.grip else {}
    grip = {k: t.column(c).to_numpy()[order] for k, c in grip_columns.items()}
    bounds = np.flatnonzero(np.diff(ep)) + 1
    for rows in np.split(np.arange(len(ep)), bounds):
        if not len(rows):
            continue
        e = int(ep[rows[0]])
        if not np.array_equal(frame[rows], np.arange(len(rows))):
            raise TrainingDataError(f"{path}: episode {e} has missing or repeated frames")
        try:
            cal = Calibration.fit(counts[rows[:calibration_ticks]], min_frames=calibration_ticks)
        except ValueError as exc:
            raise TrainingDataError(
                f"{path}: episode {e}: tactile calibration failed: {exc}"
            ) from exc
        cues = {k: v[rows] for k, v in grip.items()}
        s, p, g = features_from_log(counts[rows], opening[rows], pose[rows], cal, layout, **cues)
        out.stability[e], out.policy[e], out.grasp[e] = s, p, g
    if not out.stability:
        raise TrainingDataError(f"{path}: no episodes")
    return out


@dataclass
class Sets:
    grasp_x: F32
    grasp_y: F64
    grasp_obj: np.ndarray
    grasp_ep: np.ndarray
    stab_x: F64
    stab_y: np.ndarray
    stab_obj: np.ndarray
    adapt_w: F32
    adapt_y: F64
    adapt_obj: np.ndarray
    adapt_ep: np.ndarray


def stability_rows_kept(table: Any, negatives: str, slip_mm_s: float, where: Path) -> np.ndarray:
    """Which rows of a stability set train the estimator: every labelled row ("paper"), or the
    stable ones and those whose object slides faster than ``slip_mm_s`` by simulator truth
    ("slipping"). ``where`` names the set in errors."""
    sy = table.column("label.stable").to_numpy()
    keep: np.ndarray = sy >= 0
    if negatives == "slipping":
        if "sim.slip_velocity_mm_s" not in table.column_names:
            raise TrainingDataError(
                f"{where}: stability.negatives=slipping needs the sim.* truth columns "
                "(simulated data)"
            )
        slip = table.column("sim.slip_velocity_mm_s").to_numpy(zero_copy_only=False)
        keep &= (sy == 1) | (np.nan_to_num(slip) > slip_mm_s)
    elif negatives != "paper":
        raise TrainingDataError(f"stability.negatives={negatives!r}: expected paper or slipping")
    return keep


def load_sets(
    data_dir: Path,
    feats: EpisodeFeatures,
    window_steps: int,
    negatives: str = "paper",
    slip_mm_s: float = 1.0,
    grasp: GraspTrainConfig | None = None,
    adapt_target: str = "dforce_n",
) -> Sets:
    from agpt.data.dataset import DatasetError, load_set

    def rows(name: str) -> tuple[Any, np.ndarray, np.ndarray]:
        try:
            log = load_set(data_dir, name)
        except DatasetError as exc:
            raise TrainingDataError(str(exc)) from exc
        t = log.table
        if t.num_rows == 0:
            raise TrainingDataError(f"{data_dir / name}: the set is empty")
        return t, t.column("episode_index").to_numpy(), t.column("frame_index").to_numpy()

    def obj(eps: np.ndarray) -> np.ndarray:
        return np.array([feats.objects.get(int(e), "?") for e in eps])

    def pick(
        table: dict[int, np.ndarray], eps: np.ndarray, frames: np.ndarray, where: str
    ) -> np.ndarray:
        try:
            return np.stack([table[int(e)][int(f)] for e, f in zip(eps, frames, strict=True)])
        except (KeyError, IndexError) as exc:
            raise TrainingDataError(
                f"{where}: a row points at a tick not in episodes/ ({exc})"
            ) from exc

    t, e, f = rows("initial_grasp")
    gy = t.column("label.target_opening").to_numpy().astype(np.float64)
    keep = gy >= 0
    gc = grasp or GraspTrainConfig()
    if gc.contact_window < 0 or gc.contact_ticks < 1:
        raise TrainingDataError(
            f"grasp.contact_window={gc.contact_window}, grasp.contact_ticks={gc.contact_ticks}: "
            "expected contact_window >= 0 and contact_ticks >= 1"
        )
    if gc.inputs == "contact":
        g_rows = contact_rows(
            feats,
            e[keep],
            f[keep],
            gy[keep],
            gc.contact_window,
            gc.contact_counts,
            gc.contact_ticks,
        )
        if not len(g_rows[1]):
            raise TrainingDataError(
                f"{data_dir / 'initial_grasp'}: no episode reaches the controller's contact "
                "condition (both pads above contact_counts): check the tactile calibration"
            )
    elif gc.inputs == "segment":
        gx = pick(feats.grasp, e[keep], f[keep], "initial_grasp")
        g_rows = (gx, gy[keep], obj(e[keep]), e[keep])
    else:
        raise TrainingDataError(f"grasp.inputs={gc.inputs!r}: expected contact or segment")

    t, e, f = rows("stability")
    sy = t.column("label.stable").to_numpy().astype(np.int64)
    keep = stability_rows_kept(t, negatives, slip_mm_s, data_dir / "stability")
    sx = pick(feats.stability, e[keep], f[keep], "stability")
    stab = (sx, sy[keep], obj(e[keep]))
    if len(np.unique(stab[1])) < 2:
        raise TrainingDataError(f"{data_dir / 'stability'}: needs both stable and unstable rows")

    t, e, f = rows("adaptation")
    label = f"label.{adapt_target}"
    if adapt_target not in ADAPT_TARGETS or label not in t.column_names:
        raise TrainingDataError(
            f"{data_dir / 'adaptation'}: adaptation.target={adapt_target!r} needs the column "
            f"{label!r} (targets: {', '.join(ADAPT_TARGETS)}; rebuild the set if it is missing)"
        )
    ay = t.column(label).to_numpy().astype(np.float64)
    keep = np.isfinite(ay) & (f >= window_steps - 1)
    if not keep.any():
        raise TrainingDataError(
            f"{data_dir / 'adaptation'}: no row with a full {window_steps}-tick history"
        )
    windows = np.stack(
        [
            feats.policy[int(ep_)][int(fr) - window_steps + 1 : int(fr) + 1]
            for ep_, fr in zip(e[keep], f[keep], strict=True)
        ]
    )
    return Sets(*g_rows, *stab, windows, ay[keep], obj(e[keep]), e[keep])


def contact_tick(grasp_x: np.ndarray, start: int, counts: float, ticks: int) -> int | None:
    """The tick at which the controller's contact guard fires in an episode (``None``: never).

    The same rule as the controller (agpt.control.guards.contact on the loop's contact run):
    both pads' summed calibrated counts above ``counts`` for ``ticks`` consecutive ticks, here
    searched from ``start`` (the demonstration's first touch) on. ``grasp_x`` [n, 33] holds the
    initial grasp inputs (S, theta) per tick."""
    pads = grasp_x[:, :N_TAXELS].reshape(len(grasp_x), 2, -1).sum(axis=2)
    run = 0
    for k in range(max(0, start), len(grasp_x)):
        run = run + 1 if pads[k].min() > counts else 0
        if run >= ticks:
            return k
    return None


def contact_rows(
    feats: EpisodeFeatures,
    eps: np.ndarray,
    frames: np.ndarray,
    target: np.ndarray,
    window: int,
    contact_counts: float,
    contact_ticks: int,
) -> tuple[F32, F64, np.ndarray, np.ndarray]:
    """Initial grasp rows at the state the controller shows the generator: per episode, the
    ticks within ``window`` of where its contact guard fires, labelled with that episode's
    stable opening. (The dataset's points spread over the whole squeeze, states the controller
    never asks about; trained on them the generator missed stiff objects by a few units.)"""
    first: dict[int, tuple[int, float]] = {}
    for e_, f_, y_ in zip(eps.tolist(), frames.tolist(), target.tolist(), strict=True):
        if e_ not in first or f_ < first[e_][0]:
            first[e_] = (f_, y_)
    xs, ys, objs, groups = [], [], [], []
    for e_, (f0, y_) in sorted(first.items()):
        g = feats.grasp[e_]
        k = contact_tick(g, f0, contact_counts, contact_ticks)
        if k is None:
            continue
        lo, hi = max(f0, k - window), min(len(g) - 1, k + window)
        xs.append(g[lo : hi + 1])
        n = hi - lo + 1
        ys.append(np.full(n, y_))
        objs.append(np.full(n, feats.objects.get(e_, "?"), dtype=object))
        groups.append(np.full(n, e_))
    if not xs:
        d = len(INITIAL_GRASP_FEATURES)
        return (np.zeros((0, d), np.float32), np.zeros(0), np.zeros(0, object), np.zeros(0, int))
    return (
        np.concatenate(xs).astype(np.float32),
        np.concatenate(ys).astype(np.float64),
        np.concatenate(objs).astype(str),
        np.concatenate(groups),
    )

"""The learned grip by DAgger: the student drives the simulated grip, the teacher labels every
state it visits, the aggregated set is retrained (docs/controller.md, "Learned grip")::

    agpt-train dagger --rounds 4 --out models          # models/learned_grip.safetensors
    agpt-train dagger --rounds 1 --objects train --cases pull_ramp_1w --epochs 2 --out /tmp/m

* **The decision**: the grip-force set-point from the lift's probe to the release, over the
  probe's anchor force (agpt.control.shell), what the sensors can predict: the policy reads
  the attention window over the skin's change, the load cue and the probe's result
  (agpt.layout.GRIP_INPUTS), and nothing from simulator truth.
* **The teacher** is the truth bound's grip (agpt.eval.controllers.TRUTH_BOUND) on simulator
  truth as a sensing controller could at best hold it: ``margin`` (1.3) x the peak load over
  the last ``lookback_s`` (0.1 s, the scenario's, and the load now) over 2 mu, up to
  ``ceiling`` of the object's force cap, and the truth bound's slip boost while the object
  slides. No preview: a label from the coming load (a tug before its onset) is one the
  sensors cannot predict. It labels what the grip should be on the state the student is in,
  whatever the student did to get there.
* **The loss** is the pinball loss of ``quantile`` (0.9) on the teacher's grip over the
  anchor: the policy learns the upper part of what the teacher would hold given what it
  senses, so that it errs towards a little extra force rather than a drop.
* **Round 0** (behaviour cloning) is driven by the teacher itself, through the same shell
  (``Rollout.teacher_drives``: the probe, then the teacher's grip as the shell's ask);
  rounds 1.. by the last round's student.
  Each round adds its labelled ticks to the set and refines the network on the whole set.
  The round whose closed-loop figures are best (fewest drops and crushes below 0.9 of the
  limit, then the lowest grip against the truth bound) is exported.

The rollouts run on the project's executor (``--executor process|ray``, agpt/executors.py),
each a picklable :class:`Rollout`; results do not depend on where they ran.
"""

from __future__ import annotations

import argparse
import json
import math
import shutil
import sys
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from agpt.eval.controllers import TRUTH_BOUND, TRUTH_BOUND_CEILING
from agpt.eval.spec import RunSpec
from agpt.layout import GRIP_INPUTS, LAYOUT

F32 = npt.NDArray[np.float32]
F64 = npt.NDArray[np.float64]

#: The cases the rollouts visit: the pour ("pour", the Table I protocol) and every suite case.
DEFAULT_CASES = (
    "pour",
    "pull_ramp_0.5w",
    "pull_ramp_1w",
    "pull_ramp_2w",
    "pull_ramp_4w",
    "press_ramp_1w",
    "pull_impulse_2w",
    "vibration_2hz",
    "vibration_8hz",
    "vibration_25hz",
    "shake_vertical_3hz",
    "shake_lateral_5hz",
)

#: The teacher's margin over the load it sees. A sensing grip sees the present load at best and
#: nothing of what comes: the truth bound that knows the present load exactly and nothing ahead
#: holds the whole suite below the limit from a margin of 1.3, drops the 2 W tug on every test
#: object at 1.1 (tools/reaction_bound.py, 100 ms; docs/evaluation.md).
SENSING_MARGIN = 1.3


@dataclass(frozen=True)
class DaggerConfig:
    """One DAgger run; every field is a number or name (``agpt-train dagger --help``)."""

    rounds: int = 4
    objects: str = "train"
    cases: tuple[str, ...] = DEFAULT_CASES
    seeds: int = 1  # seeds per case and object, per round (round r takes seeds r*seeds..)
    pour_rate_g_s: float = 20.0
    # The teacher: the truth bound's grip as a sensing controller could at best hold it: the
    # peak load over the last lookback_s (what a skin can have seen), nothing ahead
    # (preview_s 0), at SENSING_MARGIN. The evaluation's truth bound sees 0.1 s ahead at 1.1:
    # labels a student cannot predict (a tug's rise before its onset).
    margin: float = SENSING_MARGIN
    preview_s: float = 0.0
    lookback_s: float = 0.1
    ceiling: float = TRUTH_BOUND_CEILING
    # The set and the network.
    every: int = 4  # one labelled tick in this many
    quantile: float = 0.9
    epochs: int = 12  # round 0
    epochs_per_round: int = 10  # later rounds, on the aggregated set, from the last network
    # A small network: one attention block over 16 ticks (0.1 s) reads the slip and the load's
    # course; the training time budget (the whole pipeline in 15 min on 2 cores) rules out the
    # paper's size for every round.
    d_model: int = 32
    n_blocks: int = 1
    d_ff: int = 64
    attn_window: int = 16
    window_steps: int = 16
    lr: float = 1e-3
    batch_size: int = 128
    seed: int = 0
    #: Datasets of people's corrections (agpt-dataset build of agpt-teleop --policy runs):
    #: their takeover ticks join every round's set, the person's ask as the label
    #: (:func:`correction_windows`).
    corrections: tuple[str, ...] = ()


@dataclass(frozen=True)
class Rollout:
    """One labelled rollout: the run, and the models directory its controller loads."""

    spec: RunSpec
    margin: float
    preview_s: float
    ceiling: float
    lookback_s: float = 0.0
    #: The teacher's ask drives the shell (round 0, behaviour cloning), not the policy's.
    teacher_drives: bool = False


@dataclass
class RoundResult:
    round: int
    driver: str
    runs: int
    ticks: int
    set_size: int
    figures: dict[str, Any] = field(default_factory=dict)
    seconds: float = 0.0


# -- the teacher and the recorder ----------------------------------------------------------------
def teacher_force_n(
    mass_g: float,
    external_force_n: tuple[float, float, float],
    ahead_load_n: float,
    friction: float,
    cap_n: float,
    *,
    margin: float,
    ceiling: float,
    slip_mm_s: float = 0.0,
) -> float:
    """The truth bound's grip for this state (N per pad): ``margin`` x the larger of the load
    now (weight and applied force) and the peak load ahead, over 2 mu, and ``slip_boost`` more
    while the object slides faster than ``slip_seen_mm_s`` in the fingers (the truth bound's
    own answer to a slip, agpt.demo.expert); at most ``ceiling`` x the object's force cap, at
    least one force unit's worth (0.02 N)."""
    from agpt.sim.catalog import GRAVITY_M_S2

    fx, fy, fz = external_force_n
    w = mass_g / 1000.0 * GRAVITY_M_S2
    now = math.sqrt(fx * fx + fy * fy + (fz - w) ** 2)
    need = margin * max(now, ahead_load_n) / (2.0 * friction)
    if slip_mm_s > TRUTH_BOUND.slip_seen_mm_s:
        need *= 1.0 + TRUTH_BOUND.slip_boost
    return float(min(max(need, 0.02), ceiling * cap_n))


class _Recorder:
    """A tick hook on a learned-grip run: the policy's input every tick (what the core read),
    the probe's anchor, and the teacher's grip on the labelled ticks (HOLD and ADAPT and the
    lift after the probe, both pads on the object, off the table, not dropped). With
    ``teacher_drives`` the teacher's grip is the shell's next ask."""

    def __init__(self, item: Rollout, max_ticks: int, d_in: int) -> None:
        from agpt.control.states import State
        from agpt.eval.protocol import MAX_FORCE_N

        self.item = item
        self.x = np.zeros((max_ticks, d_in), dtype=np.float32)
        self.y = np.full(max_ticks, np.nan)
        self.segment = np.zeros(max_ticks, dtype=np.int8)  # 0 hold, 1 disturbance, 2 recovery
        self.keep = np.zeros(max_ticks)  # the force reading (N)
        self.anchor = np.zeros(max_ticks)  # the probe's anchor force (N; 0 until it ends)
        self.n = 0
        obj = item.spec.obj
        self.friction = obj.friction
        self.cap_n = obj.force_cap_n(MAX_FORCE_N)
        self._labelled = frozenset({State.LIFT, State.HOLD, State.ADAPT})

    def __call__(self, c: Any) -> None:
        k = self.n
        if k >= len(self.y):
            return
        shell = c.shell
        x = c.features.policy_x
        if x.shape != self.x.shape[1:]:
            raise ValueError(
                f"a DAgger rollout records the learned grip's step ({self.x.shape[1]} inputs: "
                f"{', '.join(GRIP_INPUTS)}); controller {self.item.spec.controller!r} reads "
                f"{x.shape[0]}"
            )
        self.x[k] = x  # the learned grip's step, what the core read
        self.keep[k] = c._grip_force_n  # keeping the grip, the baseline of the decision error
        self.anchor[k] = shell.anchor_n
        self.n = k + 1
        if c.fsm.state not in self._labelled or not shell.active or shell.probing:
            return
        world = c.backend.world
        truth = world.truth()
        label = self._teacher(world, truth)
        if self.item.teacher_drives:
            shell.teacher_n = label  # the shell's next ask
        if not (truth.pad_contact[0] and truth.pad_contact[1]) or truth.on_table or truth.dropped:
            return
        self.y[k] = label
        self.segment[k] = world.segment_at(world.t_s)

    def _teacher(self, world: Any, truth: Any) -> float:
        t = world.t_s
        it = self.item
        ahead = world.peak_grip_load_n(max(0.0, t - it.lookback_s), t + it.preview_s)
        return teacher_force_n(
            truth.mass_g,
            truth.external_force_n,
            ahead,
            self.friction,
            self.cap_n,
            margin=it.margin,
            ceiling=it.ceiling,
            slip_mm_s=truth.slip_velocity_mm_s,
        )


def rollout(item: Rollout) -> dict[str, Any]:
    """One run with the recorder on (module level: the executor's work function). Returns the
    evaluation's result row and the run's policy inputs and teacher labels; a run that raises
    is an error row with no ticks (as in the evaluation)."""
    from agpt.control.config import ControllerConfig
    from agpt.eval.protocol import run_spec
    from agpt.eval.runner import error_row
    from agpt.layout import Layout

    d_in = len(Layout.of(LAYOUT.pad, grip=True).adaptation_features)
    rate_hz = ControllerConfig().rate_hz
    rec = _Recorder(item, int(item.spec.max_duration_s * rate_hz) + 32, d_in)
    try:
        result = run_spec(item.spec, on_tick=[rec])
        n = rec.n
    except Exception as exc:  # one bad run must not take the round down
        result, n = error_row(item.spec, exc), 0
    return {
        "result": result,
        "x": rec.x[:n],
        "y": rec.y[:n],
        "segment": rec.segment[:n],
        "keep": rec.keep[:n],
        "anchor": rec.anchor[:n],
    }


def _tick(bar: Any, row: dict[str, Any]) -> None:
    bar.update(str(row.get("key", "")), str(row.get("outcome", "")), error=row.get("error"))


# -- the set -------------------------------------------------------------------------------------
def windows_of(
    x: F32,
    y: F64,
    window_steps: int,
    every: int,
    offset: int = 0,
    segment: npt.NDArray[np.int8] | None = None,
    keep: F64 | None = None,
    anchor: F64 | None = None,
) -> tuple[F32, F64, npt.NDArray[np.int8], F64, F64]:
    """Training windows [m, window_steps, d] ending at every ``every``-th labelled tick that
    has a full history, their labels, their segments (0 hold, 1 disturbance, 2 recovery), the
    force reading there (``keep``, the keep-the-grip baseline) and the probe's anchor force
    (zeros without them)."""
    idx = np.flatnonzero(np.isfinite(y))
    idx = idx[idx >= window_steps - 1]
    idx = idx[(idx + offset) % every == 0]
    if not idx.size:
        return (
            np.zeros((0, window_steps, x.shape[1]), np.float32),
            np.zeros(0),
            np.zeros(0, np.int8),
            np.zeros(0),
            np.zeros(0),
        )
    w = np.stack([x[k - window_steps + 1 : k + 1] for k in idx.tolist()])
    seg = segment[idx] if segment is not None else np.zeros(idx.size, np.int8)
    kp = keep[idx] if keep is not None else np.zeros(idx.size)
    an = anchor[idx] if anchor is not None else np.zeros(idx.size)
    return w.astype(np.float32), y[idx].astype(np.float64), seg.astype(np.int8), kp, an


def correction_windows(
    data_dir: Path, window_steps: int, every: int
) -> tuple[F32, F64, npt.NDArray[np.int8], F64, F64]:
    """The takeover ticks of a dataset built from corrected runs of the learned grip
    (agpt.demo.takeover): windows of the inputs the policy read (rebuilt from the log's skin,
    load cue and probe columns), the person's ask there (``shell.teacher_n``, N) as the label,
    as the simulated teacher's ask labels a rollout, the grip read (``keep``) and the anchor the
    policy read. Segment kind 1 (a disturbance: a person steps in when the grip is wrong)."""
    from agpt.data.reader import read_log
    from agpt.layout import Layout
    from agpt.learning.sets import load_episode_features

    layout = Layout.of(LAYOUT.pad, grip=True)
    feats = load_episode_features(data_dir, layout=layout)
    log = read_log(data_dir / "episodes")
    t = log.table
    for col in ("label.segment", "shell.teacher_n", "observation.force_n", "shell.anchor_n"):
        if col not in t.column_names:
            raise ValueError(f"{data_dir / 'episodes'}: column {col!r} missing")
    ep = t.column("episode_index").to_numpy()
    order = np.lexsort((t.column("frame_index").to_numpy(), ep))
    ep = ep[order]
    seg = np.asarray(t.column("label.segment").to_pylist(), dtype=object)[order]
    ask = t.column("shell.teacher_n").to_numpy().astype(np.float64)[order]
    keep = t.column("observation.force_n").to_numpy().astype(np.float64)[order]
    anchor = t.column("shell.anchor_n").to_numpy().astype(np.float64)[order]
    parts = []
    for e, x in sorted(feats.policy.items()):
        rows = np.flatnonzero(ep == e)
        taken = (seg[rows] == "takeover") & np.isfinite(ask[rows])
        if not taken.any():
            continue
        y = np.where(taken, ask[rows], np.nan)
        kind = np.ones(len(rows), np.int8)
        parts.append(windows_of(x, y, window_steps, every, 0, kind, keep[rows], anchor[rows]))
    if not parts:
        raise ValueError(
            f"{data_dir}: no takeover segments (a set built from agpt-teleop --policy runs)"
        )
    w, y, sg, kp, an = (np.concatenate(c) for c in zip(*parts, strict=True))
    return w, y, sg, kp, an


def plan(
    cfg: DaggerConfig,
    round_: int,
    controller: str,
    models_dir: str,
    teacher_drives: bool = False,
) -> list[Rollout]:
    """The rollouts of one round (round r: seeds r*seeds .. r*seeds + seeds - 1)."""
    from agpt.eval.protocol import pour_spec
    from agpt.eval.suite import cases_by_name, suite_spec
    from agpt.sim.catalog import resolve_objects

    objects = list(resolve_objects(cfg.objects).values())
    suite_cases = cases_by_name([c for c in cfg.cases if c != "pour"] or None)
    if all(c == "pour" for c in cfg.cases):
        suite_cases = ()
    specs: list[RunSpec] = []
    seeds = range(round_ * cfg.seeds, (round_ + 1) * cfg.seeds)
    for obj in objects:
        for seed in seeds:
            if "pour" in cfg.cases:
                specs.append(
                    pour_spec(
                        obj,
                        controller,
                        seed,
                        rate_g_s=cfg.pour_rate_g_s,
                        protocol="dagger",
                        models_dir=models_dir,
                    )
                )
            for case in suite_cases:
                specs.append(
                    suite_spec(
                        case, obj, controller, seed, models_dir=models_dir, protocol="dagger"
                    )
                )
    return [
        Rollout(s, cfg.margin, cfg.preview_s, cfg.ceiling, cfg.lookback_s, teacher_drives)
        for s in specs
    ]


# -- the closed-loop figures ---------------------------------------------------------------------
def round_figures(runs: list[dict[str, Any]], bound: list[dict[str, Any]]) -> dict[str, Any]:
    """Drops, crushes and near-drops below 0.9 of the limit, the pour against the limit, grip
    against the truth bound on the same runs, ADAPT -> HOLD."""
    from agpt.eval.aggregate import economy, economy_vs_bound

    def within(r: dict[str, Any]) -> bool:
        if r["case"] == "pour":
            return float(r["full_g"]) <= float(r["limit_g"]) + 1e-6
        return r.get("load_class") == "within"

    ctrl = runs[0]["controller"] if runs else ""
    mine = [dict(r, protocol=_protocol(r)) for r in runs]
    ref = [dict(r, protocol=_protocol(r), controller="truth_bound") for r in bound]
    w = [r for r in mine if "error" not in r and within(r)]
    e = economy_vs_bound(mine + ref, ctrl)
    econ = economy(mine, ctrl)
    pours = [r for r in mine if r["case"] == "pour" and "error" not in r and r["limit_g"]]
    return {
        "runs": len(runs),
        "errors": sum(1 for r in runs if "error" in r),
        "within_runs": len(w),
        "drops_within": sum(1 for r in w if r["dropped"]),
        "crushes_within": sum(1 for r in w if r["crushed"]),
        "near_drops_within": sum(1 for r in w if r.get("near_drop")),
        "vs_bound_mean": e["mean"],
        "vs_bound_worst": e["worst"],
        "vs_bound_worst_object": e["worst_object"],
        "pour_fraction_mean": (
            round(
                float(np.mean([min(float(r["held_g"]) / float(r["limit_g"]), 1.0) for r in pours])),
                4,
            )
            if pours
            else None
        ),
        "adapt_entered": econ["adapt_entered"],
        "adapt_recovered": econ["adapt_recovered"],
        # Which runs failed, for the round's reader: "case/object/seed".
        "failed_within": sorted(
            f"{r['case']}/{r['object']}/{r['seed']}"
            + (" crushed" if r["crushed"] else "")
            + (" dropped" if r["dropped"] else "")
            for r in w
            if r["dropped"] or r["crushed"]
        ),
    }


def _protocol(r: dict[str, Any]) -> str:
    """The DAgger rows under the evaluation's protocol names (for the shared aggregates)."""
    return "table1" if r["case"] == "pour" else "suite"


def _score(fig: dict[str, Any]) -> tuple[float, float]:
    """Lower is better: failures below the limit first, then grip against the truth bound."""
    fails = fig["drops_within"] + fig["crushes_within"] + fig["errors"]
    return (float(fails), float(fig["vs_bound_mean"] or math.inf))


# -- the loop ------------------------------------------------------------------------------------
def run_dagger(
    cfg: DaggerConfig,
    out_dir: Path,
    work_dir: Path,
    *,
    executor: Any = None,
    quiet: bool = False,
) -> dict[str, Any]:
    """BC then ``cfg.rounds`` - 1 DAgger rounds; writes ``out_dir/learned_grip.safetensors``
    (the best round's policy) and ``work_dir/dagger.json`` (the rounds' figures)."""
    import torch

    from agpt.control.episode import LEARNED_GRIP_FILE
    from agpt.eval.runner import safe_run
    from agpt.executors import make_executor
    from agpt.layout import Layout
    from agpt.learning.fit import AdaptTrainConfig, fit_adaptation
    from agpt.progress import JobProgress

    if cfg.rounds < 1:
        raise ValueError(f"rounds={cfg.rounds}: at least one round (behaviour cloning)")
    layout = Layout.of(LAYOUT.pad, grip=True)
    work_dir.mkdir(parents=True, exist_ok=True)
    out_dir.mkdir(parents=True, exist_ok=True)
    own = executor is None
    ex = executor or make_executor("process", jobs=2)
    t_start = time.perf_counter()
    xs: list[F32] = []
    ys: list[F64] = []
    gs: list[np.ndarray] = []
    segs: list[np.ndarray] = []
    keeps: list[F64] = []
    anchors: list[F64] = []
    rounds: list[RoundResult] = []
    net: Any = None
    best: tuple[tuple[float, float], int] | None = None
    group = 0
    try:
        # People's corrections, first (a bad set fails before the simulations): in every round's
        # set, each dataset one group.
        for data in cfg.corrections:
            w, y, seg, kp, an = correction_windows(Path(data), cfg.window_steps, cfg.every)
            xs.append(w)
            ys.append(y)
            segs.append(seg)
            keeps.append(kp)
            anchors.append(an)
            gs.append(np.full(len(y), group))
            group += 1
            print(f"corrections: {len(y)} labelled ticks from {data}", file=sys.stderr)
        # The teacher's own runs of the same specs, for the grip against the truth bound.
        bound_specs = [
            replace(r.spec, controller="truth_bound", models_dir="")
            for k in range(cfg.rounds)
            for r in plan(cfg, k, "grip_law", "")
        ]
        with JobProgress(len(bound_specs), "dagger: truth bound", quiet=quiet) as bar:
            bound_rows = []
            for row in ex.map(safe_run, bound_specs):
                _tick(bar, row)
                bound_rows.append(row)
        # Round 0 is the teacher's own driving through the shell (behaviour cloning); the
        # controller loads an untrained policy of the right shape that nothing reads.
        _export_round(_untrained(cfg, layout), work_dir / "round-1", layout, {"dagger_round": -1})
        for k in range(cfg.rounds):
            t0 = time.perf_counter()
            student_dir = work_dir / f"round{k - 1}"
            driver = "teacher" if k == 0 else "learned_grip"
            items = plan(cfg, k, "learned_grip", str(student_dir), teacher_drives=k == 0)
            runs: list[dict[str, Any]] = []
            ticks = 0
            with JobProgress(len(items), f"dagger round {k} ({driver})", quiet=quiet) as bar:
                for got in ex.map(rollout, items):
                    runs.append(got["result"])
                    _tick(bar, got["result"])
                    w, y, seg, kp, an = windows_of(
                        got["x"],
                        got["y"],
                        cfg.window_steps,
                        cfg.every,
                        group,
                        got["segment"],
                        got["keep"],
                        got["anchor"],
                    )
                    segs.append(seg)
                    keeps.append(kp)
                    anchors.append(an)
                    ticks += int(np.isfinite(got["y"]).sum())
                    xs.append(w)
                    ys.append(y)
                    gs.append(np.full(len(y), group))
                    group += 1
            fig = round_figures(runs, bound_rows)
            x_all = np.concatenate(xs)
            y_all = np.concatenate(ys)
            g_all = np.concatenate(gs)
            s_all = np.concatenate(segs)
            k_all = np.concatenate(keeps)
            a_all = np.concatenate(anchors)
            tcfg = AdaptTrainConfig(
                window_steps=cfg.window_steps,
                d_model=cfg.d_model,
                n_blocks=cfg.n_blocks,
                d_ff=cfg.d_ff,
                attn_window=cfg.attn_window,
                epochs=cfg.epochs if k == 0 else cfg.epochs_per_round,
                lr=cfg.lr,
                batch_size=cfg.batch_size,
                seed=cfg.seed + k,
                quantile=cfg.quantile,
                val_fraction=0.2,
            )
            # The policy learns the grip over the probe's anchor (GRIP_OUTPUTS).
            net, curves, va = fit_adaptation(x_all, y_all / a_all, g_all, tcfg, init=net)
            fig["val_loss"] = round(curves.val_loss[-1], 5) if curves.val_loss else None
            fig.update(
                _decision_errors(net, x_all[va], y_all[va], s_all[va], k_all[va], a_all[va], torch)
            )
            _export_round(
                net, work_dir / f"round{k}", layout, {"dagger_round": k, "quantile": cfg.quantile}
            )
            # The figures of round k are the driver's: the law (k = 0) or round k - 1's student.
            res = RoundResult(k, driver, len(runs), ticks, len(y_all), fig)
            res.seconds = round(time.perf_counter() - t0, 1)
            rounds.append(res)
            if k > 0:
                score = _score(fig)
                if best is None or score < best[0]:
                    best = (score, k - 1)
            print(_round_line(res), file=sys.stderr)
        # The last round's student has not driven yet: one more set of rollouts to score it.
        k = cfg.rounds
        items = plan(cfg, k - 1, "learned_grip", str(work_dir / f"round{k - 1}"))
        runs = []
        with JobProgress(len(items), f"dagger: round {k - 1}'s student", quiet=quiet) as bar:
            for got in ex.map(rollout, items):
                runs.append(got["result"])
                _tick(bar, got["result"])
        fig = round_figures(runs, bound_rows[-len(items) :])
        final = RoundResult(k, "learned_grip", len(runs), 0, 0, fig)
        rounds.append(final)
        print(_round_line(final), file=sys.stderr)
        score = _score(fig)
        if best is None or score < best[0]:
            best = (score, k - 1)
    finally:
        if own:
            ex.close()
    chosen = best[1] if best is not None else cfg.rounds - 1
    shutil.copyfile(work_dir / f"round{chosen}" / LEARNED_GRIP_FILE, out_dir / LEARNED_GRIP_FILE)
    summary = {
        "config": asdict(cfg),
        "rounds": [asdict(r) for r in rounds],
        "chosen_round": chosen,
        "seconds": round(time.perf_counter() - t_start, 1),
        "exported": str(out_dir / LEARNED_GRIP_FILE),
    }
    (work_dir / "dagger.json").write_text(json.dumps(summary, indent=1))
    return summary


def _untrained(cfg: DaggerConfig, layout: Any) -> Any:
    """A policy of the DAgger network's shape before any training (round 0 loads it)."""
    import torch

    from agpt.learning.nets import AttentionConfig, AttentionPolicyNet

    torch.manual_seed(cfg.seed)
    d_in = len(layout.adaptation_features)
    net = AttentionPolicyNet(
        AttentionConfig(
            d_in=d_in,
            d_model=cfg.d_model,
            n_blocks=cfg.n_blocks,
            d_ff=cfg.d_ff,
            window=cfg.attn_window,
        )
    )
    net.set_normalisation(np.zeros(d_in), np.ones(d_in), [1.0], [1.0])
    return net


def _export_round(net: Any, rd: Path, layout: Any, metrics: dict[str, Any]) -> None:
    """A round's models directory: its policy beside the shipped stability and grasp models."""
    from agpt.control.episode import LEARNED_GRIP_FILE
    from agpt.core import MODELS_DIR
    from agpt.layout import GRIP_OUTPUTS
    from agpt.learning.nets_file import export_adaptation

    rd.mkdir(parents=True, exist_ok=True)
    for name in ("stability.safetensors", "initial_grasp.safetensors"):
        shutil.copyfile(Path(MODELS_DIR) / name, rd / name)
    export_adaptation(
        net,
        rd / LEARNED_GRIP_FILE,
        features=layout.adaptation_features,
        outputs=GRIP_OUTPUTS,
        metrics=metrics,
    )


SEGMENTS = ("hold", "disturbance", "recovery")


def _decision_errors(
    net: Any,
    x: F32,
    y: F64,
    segment: npt.NDArray[np.int8],
    keep: F64,
    anchor: F64,
    torch: Any,
) -> dict[str, Any]:
    """The policy's error on the held-out episodes' windows against keeping the current grip
    (the force reading) and against predicting the mean: mean absolute error, N, over all
    windows and per segment (``mae_<segment>``: policy, keep, mean). The policy's output is
    the grip over the anchor; its ask in N is that times the anchor."""
    if not len(y):
        return {"mae_policy_n": None, "mae_keep_n": None, "mae_mean_n": None}
    with torch.no_grad():
        pred = net.forward_last(torch.from_numpy(np.ascontiguousarray(x))).numpy()
    pred = pred.reshape(-1).astype(np.float64) * anchor
    mean = float(y.mean())
    out: dict[str, Any] = {
        "mae_policy_n": round(float(np.abs(pred - y).mean()), 4),
        "mae_keep_n": round(float(np.abs(keep - y).mean()), 4),
        "mae_mean_n": round(float(np.abs(mean - y).mean()), 4),
    }
    for code, name in enumerate(SEGMENTS):
        m = segment == code
        out[f"mae_{name}"] = (
            [
                round(float(np.abs(pred[m] - y[m]).mean()), 4),
                round(float(np.abs(keep[m] - y[m]).mean()), 4),
                round(float(np.abs(mean - y[m]).mean()), 4),
                int(m.sum()),
            ]
            if m.any()
            else None
        )
    return out


def _round_line(r: RoundResult) -> str:
    f = r.figures
    return (
        f"round {r.round} ({r.driver} drives): {r.runs} runs, below 0.9 of the limit "
        f"{f['drops_within']} drops / {f['crushes_within']} crushes / "
        f"{f['near_drops_within']} near-drops in {f['within_runs']}; grip vs truth bound "
        f"{f['vs_bound_mean']} (worst {f['vs_bound_worst_object']} {f['vs_bound_worst']}); "
        f"pour {f['pour_fraction_mean']}; ADAPT->HOLD {f['adapt_recovered']}/{f['adapt_entered']}"
        + (
            f"; decision MAE {f.get('mae_policy_n')} N (keep {f.get('mae_keep_n')}, mean "
            f"{f.get('mae_mean_n')}); set {r.set_size}"
            if "mae_policy_n" in f
            else ""
        )
        + f" [{r.seconds:.0f} s]"
    )


def main(argv: Sequence[str] | None = None) -> int:
    from agpt.executors import add_executor_args, make_executor

    d = DaggerConfig()
    p = argparse.ArgumentParser(
        prog="agpt-train dagger",
        description="Train the learned grip by DAgger (docs/controller.md, 'Learned grip')",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("--rounds", type=int, default=d.rounds, help="rounds, behaviour cloning first")
    p.add_argument("--objects", default=d.objects, help="catalog: train, test or a TOML file")
    p.add_argument("--cases", default=",".join(d.cases), help="pour and suite cases")
    p.add_argument("--seeds", type=int, default=d.seeds, help="seeds per case, object and round")
    p.add_argument("--epochs", type=int, default=d.epochs, help="epochs of round 0")
    p.add_argument(
        "--epochs-per-round", type=int, default=d.epochs_per_round, help="epochs of later rounds"
    )
    p.add_argument("--quantile", type=float, default=d.quantile, help="the pinball loss' quantile")
    p.add_argument("--margin", type=float, default=d.margin, help="the teacher's margin")
    p.add_argument("--every", type=int, default=d.every, help="one labelled tick in this many")
    p.add_argument("--out", type=Path, default=Path("models"), help="where the policy file goes")
    p.add_argument(
        "--work", type=Path, default=Path("report/dagger"), help="rounds' models and figures"
    )
    p.add_argument(
        "--corrections",
        action="append",
        type=Path,
        default=[],
        metavar="DATA",
        help="a dataset of people's corrections (agpt-dataset build of agpt-teleop --policy "
        "runs): its takeover ticks join every round's set (repeatable)",
    )
    p.add_argument("--jobs", type=int, default=2, help="worker processes")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    add_executor_args(p)
    args = p.parse_args(argv)
    cfg = replace(
        d,
        rounds=args.rounds,
        objects=args.objects,
        cases=tuple(c for c in args.cases.split(",") if c),
        seeds=args.seeds,
        epochs=args.epochs,
        epochs_per_round=args.epochs_per_round,
        quantile=args.quantile,
        margin=args.margin,
        every=args.every,
        corrections=tuple(str(c) for c in args.corrections),
    )
    try:
        with make_executor(args.executor, jobs=args.jobs, ray_address=args.ray_address) as ex:
            summary = run_dagger(cfg, args.out, args.work, executor=ex, quiet=args.quiet)
    except ValueError as exc:
        print(f"agpt-train dagger: error: {exc}", file=sys.stderr)
        return 2
    print(
        f"wrote {summary['exported']} (round {summary['chosen_round']}) and "
        f"{args.work / 'dagger.json'} in {summary['seconds']:.0f} s"
    )
    return 0

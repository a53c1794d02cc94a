"""Training loops for the three models, on arrays (the dataset plumbing is in agpt.learning.train).

Paper defaults (docs/training/report.md), every one overridable:

* initial grasp: MLP, MSE, SGD, lr 1e-3, batch 64, 50 epochs, 80/20 split. Plain SGD at lr 1e-3
  barely moves in 50 epochs; momentum 0.9 is one addition (``momentum=0`` is the paper's). The
  other: the output carries a skip from the input opening (``skip_opening``), so the network
  learns the squeeze past the contact opening; the absolute form (``skip_opening=false``) left a
  few opening units of error, several times the force a stiff object needs.
* stability: GMM, 2 components, 100 iterations, k-means init; the threshold on the ROC curve.
* adaptation: self-attention + MLP, Adam, lr 1e-3, batch 64, 100 epochs, MSE.

Everything is seeded; on 2 CPU cores the three train in well under five minutes at the paper's
dataset sizes.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

F64 = npt.NDArray[np.float64]
F32 = npt.NDArray[np.float32]


@dataclass
class GraspTrainConfig:
    hidden: tuple[int, ...] = (64, 64)
    activation: str = "relu"
    optimizer: str = "sgd"  # sgd | adam
    lr: float = 1e-3
    momentum: float = 0.9
    batch_size: int = 64
    epochs: int = 50
    val_fraction: float = 0.2
    seed: int = 0
    skip_opening: bool = True  # a = theta + net(S, theta); theta is the last input column
    #: Training inputs: "contact" = the ticks around where the controller's contact guard fires
    #: in each demonstration (what the controller feeds the generator); "segment" = the
    #: dataset's points spread over contact .. stable hold.
    inputs: str = "contact"
    contact_window: int = 2  # ticks either side of the contact tick ("contact" inputs)
    #: The controller's contact guard (ControllerConfig.contact_counts / contact_ticks): change
    #: them here too when the controller's TOML changes them. Recorded in the model file.
    contact_counts: float = 150.0
    contact_ticks: int = 2


@dataclass
class StabilityTrainConfig:
    mode: str = "auto"  # density | ratio | auto
    n_components: int = 2
    max_iter: int = 100
    init_params: str = "kmeans"
    reg_covar: float = 1e-3
    seed: int = 0
    #: Which stability negatives to train on: "paper" = every tick from contact to the drop (the
    #: paper's definition); "slipping" = only those where simulator truth shows the object moving
    #: in the grasp faster than ``slip_mm_s`` (early ticks of a weak grip look stable; needs the
    #: sim.* columns, so simulated data only).
    negatives: str = "paper"
    slip_mm_s: float = 1.0
    #: "log1p": compress the taxel pressures, log1p(max(S, 0) / c), before the mixtures (see
    #: agpt.learning.stability); "none": the paper's raw features.
    compress: str = "log1p"
    compress_factor: float = 0.5
    #: Density mode: use the paper's [a, b] only if its best ROC point reaches this fraction of
    #: the unconstrained best Youden J (see StabilityEstimator.range_min_j).
    range_min_j: float = 0.5
    #: Choose compression, projection, components, reg_covar, covariance type (and, with mode
    #: auto, density vs ratio) by grouped cross-validation over the objects (see
    #: StabilityEstimator.select); off by default, the settings above are then used as given.
    select: bool = False
    #: With select: how the candidates are combined (SelectGrid.combine: auto | stack | best |
    #: average).
    combine: str = "auto"
    #: The stability vector also carries the skin's change (agpt.layout.SKIN_CHANGE: X is 42
    #: features on our pads, not the paper's 40). A slip shakes the skin; one instant's X
    #: cannot show it (docs/training/sim_selection.md).
    skin_change: bool = False


@dataclass
class AdaptTrainConfig:
    window_steps: int = 32  # training windows (>= the receptive field: exact streaming)
    d_model: int = 64
    n_heads: int = 4
    n_blocks: int = 2
    d_ff: int = 128
    attn_window: int = 16
    lr: float = 1e-3
    batch_size: int = 64
    epochs: int = 100
    val_fraction: float = 0.2
    seed: int = 0
    #: What the policy learns: "dforce_n" = the expert's grip decision (its force set-point
    #: 0.25 s ahead minus the measured grip, N), for the force channel; "dtheta" = the paper's
    #: label, the command's offset from the measured opening (on a stiff object a servo
    #: deflection, i.e. a force, not a decision).
    target: str = "dforce_n"
    #: 0: mean squared error. In (0, 1): the pinball loss of that quantile, for a decision
    #: where erring low costs more than erring high (the learned grip's set-point: a drop
    #: against some extra force; 0.9 is wrong low one time in ten).
    quantile: float = 0.0


@dataclass
class Curves:
    train_loss: list[float] = field(default_factory=list)
    val_loss: list[float] = field(default_factory=list)
    seconds: float = 0.0


def _scale(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean and a positive scale per column (constant columns get scale 1)."""
    mean = x.mean(axis=0)
    std = x.std(axis=0)
    return mean, np.where(std > 1e-6, std, 1.0)


def split_by_group(
    groups: np.ndarray, val_fraction: float, seed: int
) -> tuple[np.ndarray, np.ndarray]:
    """Train / validation row indices with whole groups (episodes) on one side."""
    rng = np.random.default_rng(seed)
    uniq = np.unique(groups)
    rng.shuffle(uniq)
    n_val = max(1, round(len(uniq) * val_fraction)) if len(uniq) > 1 and val_fraction > 0 else 0
    val_groups = set(uniq[:n_val].tolist())
    is_val = np.array([g in val_groups for g in groups])
    return np.flatnonzero(~is_val), np.flatnonzero(is_val)


def _epochs(
    model: Any,
    opt: Any,
    x: Any,
    y: Any,
    tr: np.ndarray,
    va: np.ndarray,
    cfg: GraspTrainConfig | AdaptTrainConfig,
    forward: Callable[[Any, Any], Any],
    progress: str,
) -> Curves:
    """``cfg.epochs`` epochs of mini-batch MSE on the rows ``tr`` of (x, y) (tensors), the rows
    ``va`` as the validation loss; one line on stderr when done."""
    import torch
    from tqdm import tqdm

    x_tr, y_tr, x_va, y_va = x[tr], y[tr], x[va], y[va]
    epochs, batch, seed = cfg.epochs, cfg.batch_size, cfg.seed
    q = float(getattr(cfg, "quantile", 0.0))

    def loss_fn(pred: Any, target: Any) -> Any:  # Any: torch stays an optional import
        if q <= 0.0:
            return torch.nn.functional.mse_loss(pred, target)
        err = target - pred  # the pinball loss of quantile q
        return torch.maximum(q * err, (q - 1.0) * err).mean()

    g = torch.Generator().manual_seed(seed)
    curves = Curves()
    t0 = time.perf_counter()
    # A bar on a terminal only (disable=None); one line per trained model either way.
    bar = tqdm(range(epochs), desc=progress, unit="epoch", leave=False, disable=None)
    shown: dict[str, str] = {}
    for _ in bar:
        model.train()
        perm = torch.randperm(len(x_tr), generator=g)
        total = 0.0
        for k in range(0, len(perm), batch):
            idx = perm[k : k + batch]
            opt.zero_grad()
            loss = loss_fn(forward(model, x_tr[idx]), y_tr[idx])
            loss.backward()
            opt.step()
            total += float(loss.detach()) * len(idx)
        model.eval()
        with torch.no_grad():
            val = float(loss_fn(forward(model, x_va), y_va)) if len(x_va) else math.nan
        curves.train_loss.append(total / max(1, len(perm)))
        curves.val_loss.append(val)
        # The final fit has no validation split: no val field then (it would read nan).
        shown = {"train": f"{curves.train_loss[-1]:.4g}"}
        if len(x_va):
            shown["val"] = f"{val:.4g}"  # the held-out objects' loss
        bar.set_postfix(shown)
    curves.seconds = time.perf_counter() - t0
    done = ", ".join(f"{k} loss {v}" for k, v in shown.items()) or "no epochs"
    print(f"{progress}: {epochs} epochs in {curves.seconds:.1f} s; {done}", file=sys.stderr)
    return curves


def fit_initial_grasp(
    x: F32, y: F64, groups: np.ndarray, cfg: GraspTrainConfig
) -> tuple[Any, Curves, np.ndarray]:
    """Behaviour cloning (S, theta) -> opening. Returns (model, curves, validation row indices)."""
    import torch

    from agpt.learning.nets import InitialGraspMlp, MlpConfig

    _check(x, y, "initial grasp")
    torch.manual_seed(cfg.seed)
    tr, va = split_by_group(groups, cfg.val_fraction, cfg.seed)
    skip = x.shape[1] - 1 if cfg.skip_opening else -1
    net = InitialGraspMlp(
        MlpConfig(
            d_in=x.shape[1],
            hidden=tuple(cfg.hidden),
            activation=cfg.activation,
            skip_input=skip,
        )
    )
    # The network's own target: the opening, or with the skip the (negative) squeeze a - theta.
    y = y - x[:, skip].astype(np.float64) if skip >= 0 else y
    m, s = _scale(x[tr].astype(np.float64))
    ym, ys = float(y[tr].mean()), float(max(y[tr].std(), 1.0))
    net.set_normalisation(m, s, [ym], [ys])
    opt: Any
    if cfg.optimizer == "sgd":
        opt = torch.optim.SGD(net.parameters(), lr=cfg.lr, momentum=cfg.momentum)
    elif cfg.optimizer == "adam":
        opt = torch.optim.Adam(net.parameters(), lr=cfg.lr)
    else:
        raise ValueError(f"optimizer {cfg.optimizer!r}: expected sgd or adam")
    xt = torch.from_numpy(np.ascontiguousarray(x, dtype=np.float32))
    # Loss on the standardised target, so the learning rate means the same for any units.
    yt = torch.from_numpy(((y - ym) / ys).astype(np.float32))[:, None]

    def fwd(model: Any, xb: Any) -> Any:  # the standardised network output, before the skip
        return (model(xb) - xb @ model.out_skip.T - model.out_mean) / model.out_scale

    curves = _epochs(net, opt, xt, yt, tr, va, cfg, fwd, "initial grasp")
    return net.eval(), curves, va


def fit_adaptation(
    windows: F32, y: F64, groups: np.ndarray, cfg: AdaptTrainConfig, init: Any = None
) -> tuple[Any, Curves, np.ndarray]:
    """The attention policy on windows [n, T, d] -> the target at the last step; ``init``: a
    network of the same shape to start from (its normalisation is kept: a DAgger round
    refines the last round's policy on the aggregated set)."""
    import torch

    from agpt.learning.nets import AttentionConfig, AttentionPolicyNet

    if windows.ndim != 3 or windows.shape[0] != y.shape[0] or windows.shape[0] == 0:
        raise ValueError(f"adaptation: windows {windows.shape} and targets {y.shape} do not match")
    if not np.isfinite(windows).all() or not np.isfinite(y).all():
        raise ValueError("adaptation: NaN or infinity in the windows or targets")
    torch.manual_seed(cfg.seed)
    tr, va = split_by_group(groups, cfg.val_fraction, cfg.seed)
    acfg = AttentionConfig(
        d_in=windows.shape[2],
        d_model=cfg.d_model,
        n_heads=cfg.n_heads,
        n_blocks=cfg.n_blocks,
        d_ff=cfg.d_ff,
        window=cfg.attn_window,
    )
    if cfg.window_steps < acfg.receptive_field:
        raise ValueError(
            f"window_steps={cfg.window_steps} is shorter than the receptive field "
            f"{acfg.receptive_field}: training would not match the streaming step"
        )
    if init is not None:
        if init.config != acfg:
            raise ValueError(f"adaptation: init network {init.config} is not {acfg}")
        net = init
        ym, ys = float(net.out_mean[0]), float(net.out_scale[0])
    else:
        net = AttentionPolicyNet(acfg)
        flat = windows[tr].reshape(-1, windows.shape[2]).astype(np.float64)
        m, s = _scale(flat)
        ym, ys = float(y[tr].mean()), float(max(y[tr].std(), 1e-3))
        net.set_normalisation(m, s, [ym], [ys])
    opt = torch.optim.Adam(net.parameters(), lr=cfg.lr)
    xt = torch.from_numpy(np.ascontiguousarray(windows, dtype=np.float32))
    yt = torch.from_numpy(((y - ym) / ys).astype(np.float32))

    def fwd(model: Any, xb: Any) -> Any:
        return (model.forward_last(xb) - model.out_mean[0]) / model.out_scale[0]

    curves = _epochs(net, opt, xt, yt, tr, va, cfg, fwd, "adaptation")
    return net.eval(), curves, va


def fit_stability(x: F64, y: np.ndarray, groups: np.ndarray, cfg: StabilityTrainConfig) -> Any:
    from agpt.learning.stability import SelectGrid, StabilityEstimator

    if cfg.compress not in ("log1p", "none"):
        raise ValueError(f"stability.compress={cfg.compress!r}: expected log1p or none")
    if not 0.0 <= cfg.range_min_j <= 1.0:
        raise ValueError(f"stability.range_min_j={cfg.range_min_j}: expected 0..1")
    est = StabilityEstimator(
        mode=cfg.mode,  # type: ignore[arg-type]
        n_components=cfg.n_components,
        max_iter=cfg.max_iter,
        init_params=cfg.init_params,
        reg_covar=cfg.reg_covar,
        random_state=cfg.seed,
        compress_columns=pressure_columns(x.shape[1]) if cfg.compress == "log1p" else (),
        compress_factor=cfg.compress_factor,
        range_min_j=cfg.range_min_j,
        select=cfg.select,
        select_grid=SelectGrid(combine=cfg.combine),
    )
    return est.fit(x, y, groups=groups)


def pressure_columns(d: int) -> tuple[int, ...]:
    """The taxel columns of a stability vector laid out as agpt.layout's (with or without the
    skin's change)."""
    from agpt.layout import stability_layout

    try:
        layout = stability_layout(d)
    except ValueError as exc:
        raise ValueError(
            f"stability.compress=log1p needs the layout to find the taxels ({exc}); pass "
            "StabilityEstimator(compress_columns=...) instead"
        ) from None
    names = set(layout.taxels)
    return tuple(i for i, n in enumerate(layout.stability_features) if n in names)


def random_forest_auc(
    x_tr: F64, y_tr: np.ndarray, x_te: F64, y_te: np.ndarray, seed: int = 0
) -> tuple[float, np.ndarray]:
    """The discriminative baseline on the same split: ROC AUC and its test scores."""
    from sklearn.ensemble import RandomForestClassifier
    from sklearn.metrics import roc_auc_score

    rf = RandomForestClassifier(n_estimators=200, min_samples_leaf=2, n_jobs=1, random_state=seed)
    rf.fit(x_tr, y_tr)
    p = rf.predict_proba(x_te)[:, 1]
    return float(roc_auc_score(y_te, p)), p


def _check(x: np.ndarray, y: np.ndarray, what: str) -> None:
    if x.ndim != 2 or x.shape[0] == 0 or x.shape[0] != y.shape[0]:
        raise ValueError(
            f"{what}: need a non-empty [n, d] matrix and n targets, got {x.shape}, {y.shape}"
        )
    bad = np.flatnonzero(~np.isfinite(x).all(axis=1) | ~np.isfinite(y))
    if bad.size:
        raise ValueError(f"{what}: {bad.size} rows with NaN or infinity (first: row {int(bad[0])})")


def config_dict(cfg: Any) -> dict[str, Any]:
    return asdict(cfg)

"""PyTorch reference modules that the C++ core mirrors, layer for layer and name for name.

* :class:`InitialGraspMlp` -- behaviour cloning (S, theta) -> opening a.
* :class:`AttentionPolicyNet` -- the adaptation policy: input projection, pre-norm self-attention
  blocks, MLP head to one scalar per time step.

Why the attention is causal, sliding-window and without absolute positions: the controller runs
the policy one time step per tick with a key/value cache (``AttentionPolicy.step`` in C++). That
streaming step equals the whole-window computation only if no position attends to the future, the
attention span is the same fixed window everywhere, and nothing depends on where a window starts.
Order information comes from causality and an ALiBi distance bias (``-slope_h * distance``), which
is the same wherever the window starts.

State-dict keys map one to one onto tensor names in the model files (see
``agpt.learning.export``); normalisation statistics live in buffers so they travel with the weights.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from numpy.typing import ArrayLike
from torch import nn

from agpt.layout import ADAPTATION_FEATURES, INITIAL_GRASP_FEATURES

ACTIVATIONS = ("identity", "relu", "tanh", "sigmoid", "gelu", "silu")


def activation(name: str) -> nn.Module:
    """The torch module for an activation name the C++ core knows."""
    table: dict[str, type[nn.Module]] = {
        "identity": nn.Identity,
        "relu": nn.ReLU,
        "tanh": nn.Tanh,
        "sigmoid": nn.Sigmoid,
        "gelu": nn.GELU,  # exact erf form, as the core
        "silu": nn.SiLU,
    }
    if name not in table:
        raise ValueError(f"unknown activation {name!r}; expected one of {ACTIVATIONS}")
    return table[name]()


class _Scaled(nn.Module):
    """Input standardisation and output de-standardisation held as buffers."""

    in_mean: torch.Tensor
    in_scale: torch.Tensor
    out_mean: torch.Tensor
    out_scale: torch.Tensor

    def _init_scaling(self, d_in: int, d_out: int) -> None:
        self.register_buffer("in_mean", torch.zeros(d_in))
        self.register_buffer("in_scale", torch.ones(d_in))
        self.register_buffer("out_mean", torch.zeros(d_out))
        self.register_buffer("out_scale", torch.ones(d_out))

    def set_normalisation(
        self,
        in_mean: ArrayLike,
        in_scale: ArrayLike,
        out_mean: ArrayLike,
        out_scale: ArrayLike,
    ) -> None:
        """Set the statistics (e.g. from the training set); scales must be positive."""
        for name, value in (
            ("in_mean", in_mean),
            ("in_scale", in_scale),
            ("out_mean", out_mean),
            ("out_scale", out_scale),
        ):
            t = torch.as_tensor(np.asarray(value, dtype=np.float32))
            buf = getattr(self, name)
            if t.shape != buf.shape:
                raise ValueError(f"{name}: expected shape {tuple(buf.shape)}, got {tuple(t.shape)}")
            if name.endswith("scale") and not bool((t > 0).all()):
                raise ValueError(f"{name}: every entry must be positive")
            buf.copy_(t)


@dataclass
class MlpConfig:
    d_in: int = len(INITIAL_GRASP_FEATURES)
    hidden: tuple[int, ...] = (64, 64)
    d_out: int = 1
    activation: str = "relu"
    #: Index of an input added to the output (a linear skip, ``y += x[skip_input]``), or -1.
    #: The initial grasp uses the opening theta: the network then predicts the squeeze past the
    #: contact opening, which is small and similar across objects, instead of the opening itself
    #: (whose spread is the spread of object widths). On stiff objects one opening unit is about
    #: 0.5 N, so the absolute form's error of a few units was several times the force needed.
    skip_input: int = -1


class InitialGraspMlp(_Scaled):
    """y = out_mean + out_scale * mlp((x - in_mean) / in_scale) + out_skip @ x.

    ``out_skip`` [d_out, d_in] is zero except for ``config.skip_input`` (the file's
    ``output.skip`` tensor, written only when non-zero)."""

    out_skip: torch.Tensor

    def __init__(self, config: MlpConfig | None = None) -> None:
        super().__init__()
        self.config = config or MlpConfig()
        c = self.config
        widths = [c.d_in, *c.hidden, c.d_out]
        self.layers = nn.ModuleList(nn.Linear(a, b) for a, b in itertools.pairwise(widths))
        self.act = activation(c.activation)
        self._init_scaling(c.d_in, c.d_out)
        if not -1 <= c.skip_input < c.d_in:
            raise ValueError(f"skip_input={c.skip_input}: expected -1 or an input index < {c.d_in}")
        skip = torch.zeros(c.d_out, c.d_in)
        if c.skip_input >= 0:
            skip[:, c.skip_input] = 1.0
        self.register_buffer("out_skip", skip)

    @property
    def activations(self) -> list[str]:
        """Activation after each layer, as the model file lists them."""
        return [self.config.activation] * (len(self.layers) - 1) + ["identity"]

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h = (x - self.in_mean) / self.in_scale
        for i, layer in enumerate(self.layers):
            h = layer(h)
            if i + 1 < len(self.layers):
                h = self.act(h)
        # Always applied (zero without a skip), as the core applies whatever output.skip holds.
        y: torch.Tensor = self.out_mean + self.out_scale * h + x @ self.out_skip.T
        return y


@dataclass
class AttentionConfig:
    d_in: int = len(ADAPTATION_FEATURES)
    d_model: int = 64
    n_heads: int = 4
    n_blocks: int = 2
    d_ff: int = 128
    window: int = 16
    ff_activation: str = "gelu"
    head_hidden: tuple[int, ...] = (64,)
    head_activation: str = "relu"
    alibi: bool = True
    ln_eps: float = 1e-5

    @property
    def receptive_field(self) -> int:
        """Time steps the output at t depends on: n_blocks * (window - 1) + 1."""
        return self.n_blocks * (self.window - 1) + 1


def alibi_slopes(n_heads: int) -> torch.Tensor:
    """Per-head distance penalties 2^(-8 (h+1) / H), as the C++ core computes them."""
    return torch.tensor([2.0 ** (-8.0 * (h + 1) / n_heads) for h in range(n_heads)])


class CausalSelfAttention(nn.Module):
    def __init__(self, c: AttentionConfig) -> None:
        super().__init__()
        if c.d_model % c.n_heads:
            raise ValueError(f"d_model={c.d_model} is not a multiple of n_heads={c.n_heads}")
        self.c = c
        self.qkv = nn.Linear(c.d_model, 3 * c.d_model)
        self.out = nn.Linear(c.d_model, c.d_model)
        slopes = alibi_slopes(c.n_heads) if c.alibi else torch.zeros(c.n_heads)
        self.register_buffer("slopes", slopes, persistent=False)
        self._bias_cache: dict[tuple[int, int, torch.device], torch.Tensor] = {}

    def bias(self, t: int, device: torch.device, n_q: int | None = None) -> torch.Tensor:
        """(H, n_q, T) additive bias: -slope * (i - j) inside the causal window, -inf outside;
        the queries are the last ``n_q`` of the T positions (all by default)."""
        n_q = t if n_q is None else n_q
        i = torch.arange(t - n_q, t, device=device)[:, None]
        j = torch.arange(t, device=device)[None, :]
        dist = (i - j).float()
        allowed = (dist >= 0) & (dist < self.c.window)
        slopes = self.get_buffer("slopes")
        b = -slopes[:, None, None] * dist[None]
        return b.masked_fill(~allowed[None], float("-inf"))

    def forward(self, x: torch.Tensor, n_q: int | None = None) -> torch.Tensor:
        """(B, T, d) -> (B, n_q, d): outputs for the last ``n_q`` positions (all by default),
        each attending over its causal window of the T inputs."""
        bsz, t, dm = x.shape
        n_q = t if n_q is None else n_q
        h = self.c.n_heads
        dh = dm // h
        if n_q == t:
            q, k, v = self.qkv(x).split(dm, dim=-1)
        else:  # queries only where outputs are wanted; keys and values everywhere
            w, b = self.qkv.weight, self.qkv.bias
            q = nn.functional.linear(x[:, t - n_q :], w[:dm], b[:dm])
            kv = nn.functional.linear(x, w[dm:], b[dm:])
            k, v = kv[..., :dm], kv[..., dm:]
        q = q.reshape(bsz, n_q, h, dh).transpose(1, 2)
        k = k.reshape(bsz, t, h, dh).transpose(1, 2)
        v = v.reshape(bsz, t, h, dh).transpose(1, 2)
        key = (t, n_q, x.device)
        bias = self._bias_cache.get(key)
        if bias is None:  # built once per shape: the mask is the same for every batch
            bias = self._bias_cache[key] = self.bias(t, x.device, n_q)
        scores = q @ k.transpose(-1, -2) / math.sqrt(dh) + bias
        o = torch.softmax(scores, dim=-1) @ v
        out: torch.Tensor = self.out(o.transpose(1, 2).reshape(bsz, n_q, dm))
        return out


class AttentionBlock(nn.Module):
    """Pre-norm block: h += attn(LN1(h)); h += ff2(act(ff1(LN2(h))))."""

    def __init__(self, c: AttentionConfig) -> None:
        super().__init__()
        self.ln1 = nn.LayerNorm(c.d_model, eps=c.ln_eps)
        self.attn = CausalSelfAttention(c)
        self.ln2 = nn.LayerNorm(c.d_model, eps=c.ln_eps)
        self.ff1 = nn.Linear(c.d_model, c.d_ff)
        self.ff2 = nn.Linear(c.d_ff, c.d_model)
        self.act = activation(c.ff_activation)

    def forward(self, h: torch.Tensor, n_q: int | None = None) -> torch.Tensor:
        """(B, T, d) -> (B, n_q, d), the last ``n_q`` positions (all by default)."""
        n_q = h.shape[1] if n_q is None else n_q
        h = h[:, h.shape[1] - n_q :] + self.attn(self.ln1(h), n_q)
        out: torch.Tensor = h + self.ff2(self.act(self.ff1(self.ln2(h))))
        return out


class AttentionPolicyNet(_Scaled):
    """Per-step output y_t (the opening correction) for inputs x: (batch, T, d_in) -> (batch, T)."""

    def __init__(self, config: AttentionConfig | None = None) -> None:
        super().__init__()
        self.config = config or AttentionConfig()
        c = self.config
        self.in_proj = nn.Linear(c.d_in, c.d_model)
        self.blocks = nn.ModuleList(AttentionBlock(c) for _ in range(c.n_blocks))
        self.ln_f = nn.LayerNorm(c.d_model, eps=c.ln_eps)
        widths = [c.d_model, *c.head_hidden, 1]
        self.head = nn.ModuleList(nn.Linear(a, b) for a, b in itertools.pairwise(widths))
        self.head_act = activation(c.head_activation)
        self._init_scaling(c.d_in, 1)

    @property
    def head_activations(self) -> list[str]:
        return [self.config.head_activation] * (len(self.head) - 1) + ["identity"]

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self._run(x, [None] * len(self.blocks))

    def forward_last(self, x: torch.Tensor) -> torch.Tensor:
        """Output at the last time step of each window: (batch, T, d_in) -> (batch,).

        Equal to ``forward(x)[:, -1]`` but computes only the receptive field, as the C++ core
        does: the input is cut to its last ``receptive_field`` steps and block b evaluates only
        the (n_blocks - 1 - b) * (window - 1) + 1 positions the blocks above it read, which is
        what makes the paper's 100 epochs fit the training time budget."""
        c = self.config
        t = x.shape[1]
        rf = min(t, c.receptive_field)
        n_q: list[int | None] = [
            min(t, (c.n_blocks - 1 - b) * (c.window - 1) + 1) for b in range(c.n_blocks)
        ]
        return self._run(x[:, t - rf :], n_q)[:, -1]

    def _run(self, x: torch.Tensor, n_q: list[int | None]) -> torch.Tensor:
        h = self.in_proj((x - self.in_mean) / self.in_scale)
        for block, n in zip(self.blocks, n_q, strict=True):
            h = block(h, n)
        h = self.ln_f(h)
        for i, layer in enumerate(self.head):
            h = layer(h)
            if i + 1 < len(self.head):
                h = self.head_act(h)
        y: torch.Tensor = self.out_mean + self.out_scale * h[..., 0]
        return y


@dataclass
class Checkpoint:
    """What training saves for export: the module kind, its config and its state dict."""

    kind: str  # "initial_grasp" | "adaptation"
    config: dict[str, Any]
    state_dict: dict[str, torch.Tensor]
    extra: dict[str, Any] = field(default_factory=dict)


def save_checkpoint(
    module: InitialGraspMlp | AttentionPolicyNet, path: str | Path, **extra: Any
) -> None:
    kind = "initial_grasp" if isinstance(module, InitialGraspMlp) else "adaptation"
    torch.save(
        {
            "kind": kind,
            "config": asdict(module.config),
            "state_dict": module.state_dict(),
            "extra": extra,
        },
        Path(path),
    )


def load_checkpoint(path: str | Path) -> InitialGraspMlp | AttentionPolicyNet:
    """Rebuild a module from :func:`save_checkpoint` output; clear errors on anything else."""
    path = Path(path)
    try:
        blob = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many types for a bad file
        raise ValueError(f"{path}: not a readable agpt checkpoint ({exc})") from exc
    if not isinstance(blob, dict) or not {"kind", "config", "state_dict"} <= set(blob):
        raise ValueError(f"{path}: checkpoint needs the fields kind, config, state_dict")
    kind, cfg = blob["kind"], dict(blob["config"])
    module: InitialGraspMlp | AttentionPolicyNet
    if kind == "initial_grasp":
        cfg["hidden"] = tuple(cfg.get("hidden", ()))
        module = InitialGraspMlp(MlpConfig(**cfg))
    elif kind == "adaptation":
        cfg["head_hidden"] = tuple(cfg.get("head_hidden", ()))
        module = AttentionPolicyNet(AttentionConfig(**cfg))
    else:
        raise ValueError(f"{path}: checkpoint kind {kind!r}, expected initial_grasp or adaptation")
    state = dict(blob["state_dict"])
    if isinstance(module, InitialGraspMlp):
        state.setdefault("out_skip", module.out_skip)  # checkpoints from before the skip
    module.load_state_dict(state)
    return module.eval()

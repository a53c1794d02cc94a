"""Feature layouts of the three models: names in order, shared by training, export and runtime.

A :class:`Layout` is derived from a pad profile (:class:`agpt.profiles.PadProfile`): with n
taxels, the stability vector X = (S, theta, P) has n + 8 features, the initial grasp input
(S, theta) n + 1, the adaptation step input (dS, S, theta, dtheta) 2n + 2. Taxel order: finger 0
row-major, then finger 1 (docs/architecture.md#units; the model files: docs/model_files.md).

The module's names (``TAXELS``, ``STABILITY_FEATURES``, ...) are the layout of our pad
(:data:`agpt.profiles.PAD_4X4`, 32 taxels: 40 / 33 / 66), the one the shipped models were trained
on.
"""

from __future__ import annotations

from dataclasses import dataclass

from agpt.profiles import PAD_4X4, PadProfile

#: The arm pose P: position (m), then the unit quaternion (w, x, y, z).
POSE: tuple[str, ...] = ("P.x", "P.y", "P.z", "P.qw", "P.qx", "P.qy", "P.qz")
#: The skin's frame-to-frame change, appended to the stability vector when a model is trained
#: with ``stability.skin_change`` (agpt.features: this tick's, and the most over the last
#: SKIN_WINDOW ticks). A slipping object shakes the pad skin; the paper's X = (S, theta, P) is
#: one instant and cannot show it (docs/training/sim_selection.md).
SKIN_WINDOW = 4  # ticks of the running maximum: the state machine's debounce, unstable_ticks
SKIN_CHANGE: tuple[str, ...] = ("skin_change", f"skin_change_max{SKIN_WINDOW}")
INITIAL_GRASP_OUTPUTS: tuple[str, ...] = ("opening",)
ADAPTATION_OUTPUTS: tuple[str, ...] = ("dtheta",)
#: The learned grip (docs/controller.md, "Learned grip"): its step is the skin's change
#: (agpt.features: ``skin_change``), the load cue (the pads' pressure centroid against its place
#: before the lift, agpt.control.load) and the lift's probe: the force at which the skin showed
#: the object go and the load cue then (agpt.control.shell; zero until the probe ends). Not the
#: taxels nor the opening: their level follows the grip's own force and their change its own
#: steps, and a policy that reads them copies its last set-point (a student that read dS asked
#: more while its grip rose, and rose). The policy outputs the grip-force set-point over that
#: anchor force.
GRIP_INPUTS: tuple[str, ...] = ("skin_change", "load_shift_mm", "anchor_shift_mm", "anchor_n")
GRIP_OUTPUTS: tuple[str, ...] = ("grip_per_anchor",)


@dataclass(frozen=True, slots=True)
class Layout:
    """The feature names of the three models' inputs for one pad."""

    pad: PadProfile
    taxels: tuple[str, ...]
    delta_taxels: tuple[str, ...]
    stability_features: tuple[str, ...]
    initial_grasp_features: tuple[str, ...]
    adaptation_features: tuple[str, ...]

    @classmethod
    def of(cls, pad: PadProfile, *, skin_change: bool = False, grip: bool = False) -> Layout:
        """The layout of ``pad``; ``skin_change``: the stability vector ends with SKIN_CHANGE;
        ``grip``: the adaptation step is the learned grip's, GRIP_INPUTS."""
        per_pad = pad.taxels_per_pad
        width = len(str(per_pad - 1))
        # Two digits at least: the 4 x 4 pad's names (S0_00 .. S1_15) are in the shipped models.
        width = max(width, 2)
        s = tuple(f"S{f}_{i:0{width}d}" for f in range(pad.pads) for i in range(per_pad))
        ds = tuple(f"d{name}" for name in s)
        return cls(
            pad=pad,
            taxels=s,
            delta_taxels=ds,
            stability_features=(*s, "theta", *POSE, *(SKIN_CHANGE if skin_change else ())),
            initial_grasp_features=(*s, "theta"),
            adaptation_features=GRIP_INPUTS if grip else (*ds, *s, "theta", "dtheta"),
        )

    @property
    def n_taxels(self) -> int:
        return len(self.taxels)

    @property
    def skin_change(self) -> bool:
        """The stability vector carries the skin's change (SKIN_CHANGE) after P."""
        return self.stability_features[-len(SKIN_CHANGE) :] == SKIN_CHANGE

    @property
    def grip(self) -> bool:
        """The adaptation step is the learned grip's, GRIP_INPUTS."""
        return self.adaptation_features == GRIP_INPUTS


#: Our pad's layout: what the shipped models read.
LAYOUT = Layout.of(PAD_4X4)

N_TAXELS = LAYOUT.n_taxels
TAXELS = LAYOUT.taxels
DELTA_TAXELS = LAYOUT.delta_taxels
STABILITY_FEATURES = LAYOUT.stability_features
INITIAL_GRASP_FEATURES = LAYOUT.initial_grasp_features
ADAPTATION_FEATURES = LAYOUT.adaptation_features

#: The same pad with the skin's change in the stability vector (42 features on ours).
LAYOUT_SKIN = Layout.of(PAD_4X4, skin_change=True)


def engine_layout(stability_dim: int, policy_dim: int, pad: PadProfile = PAD_4X4) -> Layout:
    """The layout the three models of an engine read: the stability vector of
    :func:`stability_layout`, and the adaptation step of ``policy_dim`` inputs (the paper's
    2n + 2, or the learned grip's len(GRIP_INPUTS)). ValueError for any other width."""
    base = stability_layout(stability_dim, pad)
    for grip in (False, True):
        layout = Layout.of(pad, skin_change=base.skin_change, grip=grip)
        if len(layout.adaptation_features) == policy_dim:
            return layout
    plain = len(base.adaptation_features)
    raise ValueError(
        f"an adaptation policy of {policy_dim} inputs fits no layout of this pad (expected "
        f"{plain}, or {len(GRIP_INPUTS)}: {', '.join(GRIP_INPUTS)})"
    )


def stability_layout(stability_dim: int, pad: PadProfile = PAD_4X4) -> Layout:
    """The layout whose stability vector a model of ``stability_dim`` inputs reads: the paper's
    X = (S, theta, P), or X with the skin's change. ValueError for any other width."""
    layouts = (Layout.of(pad), Layout.of(pad, skin_change=True))
    for layout in layouts:
        if len(layout.stability_features) == stability_dim:
            return layout
    plain, skin = (len(lay.stability_features) for lay in layouts)
    raise ValueError(
        f"a stability model of {stability_dim} inputs fits no layout of this pad (expected "
        f"{plain}, or {skin} with the skin's change)"
    )

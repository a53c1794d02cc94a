"""Controller configuration: one dataclass, loadable from a TOML ``[controller]`` table.

Every field has units in its name and an allowed range; a TOML file with an unknown field, a wrong
type or a value out of range is refused with a message naming the file, the field and the range.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from agpt.profiles import EG2_SIM, PAD_4X4
from agpt.suggest import did_you_mean

FaultAction = Literal["hold", "open"]
GripMode = Literal["force", "opening", "policy"]


class ConfigError(ValueError):
    """A controller configuration problem; the message names the file and field."""


#: Millimetre settings are bounded by the stroke of the simulated gripper.
_STROKE_MM = EG2_SIM.stroke_mm


def _f(default: Any, lo: float | None = None, hi: float | None = None, doc: str = "") -> Any:
    return field(default=default, metadata={"lo": lo, "hi": hi, "doc": doc})


@dataclass(frozen=True)
class ControllerConfig:
    # Loop.
    rate_hz: float = _f(160.0, 10.0, 1000.0, "control rate")
    # Approach and closing.
    pregrasp_margin_mm: float = _f(15.0, 0.0, _STROKE_MM, "open this much wider than the object")
    approach_speed_mm_s: float = _f(150.0, 1.0, 1000.0, "arm speed towards the grasp pose")
    close_speed: int = _f(250, 1, 1000, "finger speed while closing to contact (device units)")
    close_force: int = _f(40, 1, 1000, "force limit while closing, low so contact is gentle")
    # A fast touch of a thin wall overshoots: the fingers' momentum and the debounce ticks load
    # the pads before contact is confirmed, and the jump to force_cap at INITIAL_GRASP adds a
    # squeeze transient on top (tea can, 1.15 N crush force: 20 of 20 seeds crushed at
    # close_speed 1000). So when the object's width is known,
    # the last contact_zone_mm before its width and everything after the first touch move at no
    # more than contact_speed. Not slower by default: the shipped initial grasp generator asks for
    # about the contact opening, so the grip of light objects comes from the touch itself; a
    # gentler touch (80) left the pill box and the mouthwash too loose to lift (14-30 g held of
    # 62 / 53 g). See docs/controller.md.
    contact_speed: int = _f(250, 1, 1000, "finger speed for the final approach (device units)")
    contact_zone_mm: float = _f(
        2.0, 0.0, _STROKE_MM, "slow down this far before the object's width"
    )
    contact_counts: float = _f(150.0, 1.0, 1e6, "calibrated counts summed on a pad = contact")
    contact_ticks: int = _f(2, 1, 1000, "both pads above contact_counts this many ticks")
    # Initial grasp.
    grasp_speed: int = _f(300, 1, 1000, "finger speed to the generator's opening")
    grasp_settle_s: float = _f(0.25, 0.0, 10.0, "time to settle before lifting")
    lift_mm: float = _f(50.0, 0.0, 500.0, "lift height")
    lift_speed_mm_s: float = _f(100.0, 1.0, 1000.0, "arm speed while lifting and placing")
    # Stability and adaptation.
    adapt: bool = _f(True, doc="False: hold only (the no-adaptation baseline)")
    unstable_ticks: int = _f(4, 1, 1000, "score below threshold this many ticks = unstable")
    stable_settle_s: float = _f(0.6, 0.0, 60.0, "stable this long ends adaptation")
    quiet_s: float = _f(1.0, 0.0, 60.0, "no tactile change this long = disturbance over")
    quiet_ds_counts: float = _f(8.0, 0.0, 1e6, "max |dS| per tick that counts as quiet")
    max_dtheta_per_tick: float = _f(1.0, 0.01, 100.0, "rate limit on opening corrections")
    # The policy's dtheta is mostly the servo's steady deflection (command - measured), so on a
    # rigid object it sets a force, and in grips firmer than any demonstration it asked for
    # more: the perfume went from 1.2 to 10.7 N within 0.3 s of adapting (docs/controller.md).
    # Loosening stays free.
    adapt_force_ratio_max: float = _f(
        3.0, 1.0, 1000.0, "ADAPT closes no further once the grip force is this x its value at entry"
    )
    # Grip on the force channel (agpt.control.grip, docs/controller.md "Grip"). "opening": the
    # paper's law, theta' = theta + dtheta in HOLD and ADAPT with the force limit at force_cap.
    # "policy": the learned grip, the adaptation policy's grip-force set-point from the lift to
    # the release inside the safety shell (agpt.control.shell).
    grip_mode: GripMode = _f(  # noqa: RUF009
        "force", doc="force: grip-force law in HOLD/ADAPT; opening: paper; policy: learned grip"
    )
    # The learned grip's shell (agpt.control.shell): its rise, and past what a giving wall has
    # carried a slower one, so that the limit-load fit sees the curve bend. Faster rises serve
    # a teacher that never asks too much, but pass a student's outliers on to thin walls
    # (docs/controller.md, "Learned grip").
    policy_rise_n_s: float = _f(40.0, 0.01, 1000.0, "policy: the set-point rises this fast")
    policy_wall_rise_n_s: float = _f(0.5, 0.01, 1000.0, "... and past a giving wall's, this")
    # The learned grip's probe (agpt.control.shell): the lift eases the grip by this fraction
    # per second from the initial grasp's force until the skin shows the object go (3 comes
    # down from the touch's force, up to ~5x what a light object needs, within the 0.5 s
    # lift). 0 = no probe: the anchor is the initial grasp's force.
    policy_probe_rate: float = _f(3.0, 0.0, 100.0, "policy: the lift eases the grip this /s")
    grip_min_n: float = _f(0.2, 0.0, 100.0, "the hold never presses less than this")
    grip_max_n: float = _f(EG2_SIM.max_force_n, 0.0, 1000.0, "... nor more than this")
    load_shift_min_mm: float = _f(0.1, 1e-4, 10.0, "load shift below this is noise (ratio)")
    slip_boost: float = _f(0.35, 0.0, 10.0, "grip/load ratio and floor rise per slip")
    lift_boost: float = _f(0.25, 0.0, 10.0, "the lift adds this fraction to the initial grasp")
    # The lift's probe for the least force (agpt.control.grip.GripLaw.start): the grip eases
    # from the initial grasp's force while the load comes on, and settles a margin above the
    # force at which the skin shows the first slip. 0 = no probe (the lift_boost lift). Off by
    # default: it brings the initial grasp to 1.2-1.5x the minimum, but from that margin the
    # slip reflex does not catch a 0.15 s tug of 2 W (docs/controller.md, "Lift").
    lift_probe_rate: float = _f(0.0, 0.0, 100.0, "the lift eases the grip this fraction/s ...")
    probe_margin: float = _f(0.25, 0.0, 10.0, "... and holds this fraction over the slip's force")
    # The dforce_n policy trained on the shipped demonstrations predicts no better than zero
    # (docs/training/report.md) and, followed upwards, ratcheted the grip into a crush; the law's
    # own rise (adapt_gain) drives ADAPT unless this is set.
    policy_in_adapt: bool = _f(False, doc="ADAPT follows a dforce_n policy's grip upwards")
    adapt_gain: float = _f(1.0, 0.0, 100.0, "ADAPT, still unstable: level rises this x per s")
    trend_window_s: float = _f(4.0, 0.1, 60.0, "two slips this close give the load's trend")
    trend_min_s: float = _f(0.5, 0.0, 60.0, "... and at least this far apart (one slip's ticks)")
    # Gross slip shakes the skin: frame-to-frame taxel changes far above what a still grasp
    # shows. The statistic is the mean over taxels of the squared change over its still
    # variance: the readout noise (measured on the calibration frames) plus slip_rel_noise of
    # the taxel's reading. About 1 while still (docs/controller.md, "Grip").
    slip_stat: float = _f(6.0, 1.0, 1e6, "force mode: slip statistic above this = a slip")
    slip_rel_noise: float = _f(0.02, 0.0, 1.0, "... a still loaded taxel varies this much")
    # A violent slip (an impulse, a tug) shakes the skin far harder than a creeping one: the
    # step grows with the square root of the statistic over slip_stat_severe (about the slip
    # speed), up to slip_severity_max times, as a transient that fades once still.
    slip_stat_severe: float = _f(200.0, 1.0, 1e9, "... above this the step grows (sqrt)")
    slip_severity_max: float = _f(4.0, 1.0, 100.0, "... up to this x the ordinary step")
    transient_tau_s: float = _f(0.5, 0.01, 60.0, "... and fades with this time constant")
    slip_blank_s: float = _f(0.1, 0.0, 10.0, "... not within this of the grip's own step")
    # A firmer press scales each pad's pattern; a slip moves it. Inside the blank, the change
    # left once each pad's own scaling is projected out still counts as a slip above this (on
    # a rigid object only: docs/controller.md, "Grip"). 0 = off (only the plain statistic above
    # the step's bar counts).
    slip_shear_stat: float = _f(
        60.0, 0.0, 1e9, "... unless the change, each pad's scaling taken out, is above this"
    )
    unload_shift_mm: float = _f(
        0.2, 0.0, 10.0, "a slip with the load shift at least this before it ... (0: off)"
    )
    unload_fraction: float = _f(0.5, 0.0, 1.0, "... and below this x it once still: an unload")
    adapt_rise_max: float = _f(
        1.5, 1.0, 100.0, "... and the estimator alone to this x what the sensors have shown"
    )
    margin_deadband: float = _f(
        0.5, 0.0, 1e6, "force mode: unstable only below -this (the estimator's margin)"
    )
    # While the grip comes down because the sensors show less load than it holds for (a pull
    # has ended), the estimator's call is not counted (docs/controller.md, "Grip").
    easing_is_stable: bool = _f(
        True,
        doc="force mode: while the grip eases towards a lower load, only a skin slip is unstable",
    )
    relax_rate: float = _f(0.02, 0.0, 10.0, "stable: the hold level eases by this fraction/s")
    relax_after_s: float = _f(1.0, 0.0, 60.0, "... after being stable this long")
    relax_floor: float = _f(0.75, 0.0, 1.0, "... to no less than this x the first hold's force")
    grip_rise_n_s: float = _f(2.0, 0.01, 1000.0, "the grip force rises no faster than this")
    grip_fall_n_s: float = _f(1.0, 0.01, 1000.0, "... and falls no faster than this")
    # Past the highest force a compliant wall has carried, while the skin is still, the grip
    # rises slower: the limit-load fit needs points on the way up (a slip's 35 % step at the
    # full rate can pass a paperboard can's limit before the fit has its points). While the
    # object slides the full rate holds: dropping it is certain, crushing it is not.
    wall_rise_n_s: float = _f(0.5, 0.01, 1000.0, "... and past what a thin wall has carried, this")
    knee_start_n: float = _f(0.3, 0.0, 100.0, "the force-squeeze curve is taken from this up")
    knee_step_n: float = _f(0.04, 0.001, 10.0, "... a point each time the force rises this much")
    knee_min_points: int = _f(6, 3, 1000, "the limit-load fit needs this many points ...")
    knee_min_span_n: float = _f(0.25, 0.0, 100.0, "... over this force span")
    knee_min_units: float = _f(6.0, 0.0, 1000.0, "... and this much squeeze (opening units)")
    knee_min_t: float = _f(4.0, 0.0, 100.0, "... its bend this many standard errors out")
    knee_reach: float = _f(1.6, 1.0, 100.0, "... and its vertex within this x the force")
    # With the points from the force channel only and the skins' squeeze taken off, the fit
    # reads 1.00-1.17x the limit load once the grip passes 90 % of it on the mouthwash and
    # milk bottle pours (python tools/knee_fit_check.py); with the initial grasp's points in,
    # it ran high enough that the margin had to be 0.87.
    knee_margin: float = _f(0.95, 0.1, 1.0, "the force stays below this x the fitted limit load")
    press_lead_units: float = _f(15.0, 1.0, 1000.0, "force mode: opening target this far inside")
    press_hysteresis_units: float = _f(
        2.0, 0.0, 100.0, "... set again once the fingers have moved this far"
    )
    open_tolerance_units: float = _f(
        20.0, 0.0, 1000.0, "release: open within this of the pre-grasp opening = let go"
    )
    # Safety.
    force_cap: int = _f(1000, 1, 1000, "grip force limit sent with every command (device units)")
    max_squeeze_mm: float = _f(6.0, 0.0, _STROKE_MM, "opening floor: object width minus this")
    watchdog_ms: float = _f(50.0, 1.0, 10000.0, "no new tactile frame this long = fault")
    on_fault: FaultAction = _f("hold", doc="hold: keep the opening, stop adapting; open: let go")  # noqa: RUF009
    lost_counts: float = _f(40.0, 0.0, 1e6, "both pads below this = object lost")
    lost_ticks: int = _f(16, 1, 10000, "lost this many ticks = object lost")
    # Carried or not (tactile shear): the object's weight drags the pad skin down, so the pads'
    # pressure centroids move down the rows at the lift. When they sit *above* where they were
    # before the lift, the pads push the object down instead of carrying it: it slid onto a
    # support (the table) while the pads still touch it, which the "lost" guard cannot see.
    # Off by default: a 0.6 N pull or press on a well-held bottle moves the centroid by about
    # 0.1 mm too, and in a 10-minute hold (tools/bench_controller.py) it ended the hold as
    # "grounded" with the bottle still carried. A false exit stops adaptation on a held object;
    # a miss leaves HOLD on an object that rests on the table, which is the safer error.
    grounded_cue: bool = _f(False, doc="end the hold when the pads stop carrying the object")
    taxel_pitch_mm: float = _f(
        PAD_4X4.pitch_mm, 0.1, 50.0, "pad taxel spacing (4x4 at 5 mm: a 20 mm pad)"
    )
    load_filter_s: float = _f(0.1, 0.001, 10.0, "time constant of the centroid filter")
    unloaded_shift_mm: float = _f(0.05, 0.001, 10.0, "centroid this far above its pre-lift place")
    unloaded_s: float = _f(0.5, 0.0, 60.0, "... this long while held still = not carried")
    # Deadlines (a state that outlives its deadline faults).
    approach_timeout_s: float = _f(6.0, 0.1, 600.0)
    close_timeout_s: float = _f(4.0, 0.1, 600.0)
    grasp_timeout_s: float = _f(3.0, 0.1, 600.0)
    lift_timeout_s: float = _f(6.0, 0.1, 600.0)
    release_timeout_s: float = _f(6.0, 0.1, 600.0)

    @property
    def period_s(self) -> float:
        return 1.0 / self.rate_hz

    def ticks(self, seconds: float) -> int:
        """A duration in whole ticks (at least one)."""
        return max(1, math.ceil(seconds * self.rate_hz - 1e-9))

    def replace(self, **changes: Any) -> ControllerConfig:
        return dataclasses.replace(self, **changes)


def config_fields() -> dict[str, dataclasses.Field[Any]]:
    return {f.name: f for f in dataclasses.fields(ControllerConfig)}


def parse_config(raw: dict[str, Any], source: str = "<dict>") -> ControllerConfig:
    """Validate a mapping of field -> value against :class:`ControllerConfig`."""
    fields = config_fields()
    values: dict[str, Any] = {}
    for key, value in raw.items():
        if key not in fields:
            raise ConfigError(
                f"{source}: unknown field 'controller.{key}'; {did_you_mean(key, fields)}"
            )
        f = fields[key]
        default = f.default
        lo, hi = f.metadata.get("lo"), f.metadata.get("hi")
        where = f"{source}: field 'controller.{key}'"
        if isinstance(default, bool):
            if not isinstance(value, bool):
                raise ConfigError(f"{where}: expected true or false, got {value!r}")
        elif isinstance(default, int):
            if isinstance(value, bool) or not isinstance(value, int):
                raise ConfigError(f"{where}: expected an integer, got {value!r}")
        elif isinstance(default, float):
            if (
                isinstance(value, bool)
                or not isinstance(value, int | float)
                or not math.isfinite(value)
            ):
                raise ConfigError(f"{where}: expected a number, got {value!r}")
            value = float(value)
        elif key == "on_fault" and value not in ("hold", "open"):
            raise ConfigError(f"{where}: expected 'hold' or 'open', got {value!r}")
        elif key == "grip_mode" and value not in ("force", "opening", "policy"):
            raise ConfigError(f"{where}: expected 'force', 'opening' or 'policy', got {value!r}")
        if lo is not None and hi is not None and not lo <= value <= hi:
            raise ConfigError(f"{where}: {value} outside the allowed range {lo}..{hi}")
        values[key] = value
    return ControllerConfig(**values)


def load_config(path: str | Path) -> ControllerConfig:
    """Read the ``[controller]`` table of a TOML file (missing fields take their defaults)."""
    p = Path(path)
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read the config file: {exc}") from exc
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{p}: not valid TOML: {exc}") from exc
    table = data.get("controller", {})
    if not isinstance(table, dict):
        raise ConfigError(f"{p}: 'controller' must be a table")
    return parse_config(table, str(p))

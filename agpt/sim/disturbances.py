"""Disturbances: data (frozen dataclasses) plus one runtime object that evaluates them all.

Kinds, freely combined in one scenario:

* :class:`Pour` -- water into the object at ``rate_g_s`` for ``duration_s`` (seeded flow jitter);
  mass and inertia grow, capped at the object's capacity.
* :class:`Push` -- ``kind="pull"`` or ``"press"``: a force of ``force_n`` along ``direction``
  (world frame) at ``point_mm`` (object frame), with a ``step``, ``ramp`` or ``impulse``
  (half-sine) profile. Pull defaults to downward at the bottom, press to downward on the top.
* :class:`Vibration` -- a sinusoidal or band-limited noise force (``waveform``) of
  ``amplitude_n`` at ``frequency_hz``.
* :class:`Twist` -- a torque of ``torque_n_m`` about ``axis`` (world), any profile.
* :class:`Shake` -- the arm oscillates (``amplitude_mm`` at ``frequency_hz`` along ``direction``)
  as during transport; this moves the arm target, the object feels it through the grasp.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from agpt.sim.catalog import GRAVITY_M_S2

F64 = npt.NDArray[np.float64]
PROFILES = ("step", "ramp", "impulse")


@dataclass(frozen=True, slots=True)
class Pour:
    start_s: float
    duration_s: float
    rate_g_s: float
    jitter: float = 0.0  # relative flow fluctuation (1 sigma), seeded


@dataclass(frozen=True, slots=True)
class Push:
    kind: str  # "pull" | "press" (names for the log; the physics is the same)
    start_s: float
    duration_s: float
    force_n: float
    direction: tuple[float, float, float] = (0.0, 0.0, -1.0)
    profile: str = "step"
    rise_s: float = 0.5  # ramp only
    point_mm: tuple[float, float, float] | None = None  # None: bottom (pull) / top (press) centre


@dataclass(frozen=True, slots=True)
class Vibration:
    start_s: float
    duration_s: float
    frequency_hz: float
    amplitude_n: float
    direction: tuple[float, float, float] = (0.0, 0.0, 1.0)
    waveform: str = "sine"  # "sine" | "noise"


@dataclass(frozen=True, slots=True)
class Twist:
    start_s: float
    duration_s: float
    torque_n_m: float
    axis: tuple[float, float, float] = (0.0, 0.0, 1.0)
    profile: str = "step"
    rise_s: float = 0.5


@dataclass(frozen=True, slots=True)
class Shake:
    start_s: float
    duration_s: float
    frequency_hz: float
    amplitude_mm: float
    direction: tuple[float, float, float] = (1.0, 0.0, 0.0)


Disturbance = Pour | Push | Vibration | Twist | Shake


def _unit(v: Sequence[float]) -> F64:
    a = np.asarray(v, dtype=np.float64)
    n = float(np.linalg.norm(a))
    if n == 0.0:
        raise ValueError(f"direction {list(v)} has zero length")
    return a / n


def _in_windows(windows: list[tuple[float, float]], t_s: float) -> bool:
    """``t_s`` in one of the [start, end) windows (asked every physics step: a plain loop)."""
    for a, b in windows:  # noqa: SIM110 -- any(<generator>) costs more than the loop
        if a <= t_s < b:
            return True
    return False


def _cross3(a: F64, b: F64) -> F64:
    """``np.cross`` of two 3-vectors, the same products and differences, without its overhead."""
    a0, a1, a2 = a.tolist()
    b0, b1, b2 = b.tolist()
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


def envelope(profile: str, t_s: float, start_s: float, duration_s: float, rise_s: float) -> float:
    """0..1 shape of a step / ramp / impulse (half-sine) profile at time ``t_s``."""
    tau = t_s - start_s
    if tau < 0.0 or tau >= duration_s:
        return 0.0
    if profile == "step":
        return 1.0
    if profile == "ramp":
        return min(1.0, tau / rise_s) if rise_s > 0.0 else 1.0
    if profile == "impulse":
        return math.sin(math.pi * tau / duration_s)
    raise ValueError(f"unknown profile {profile!r} (allowed: {' | '.join(PROFILES)})")


class DisturbanceSet:
    """Evaluates a list of disturbances over time; all randomness from one seeded generator."""

    def __init__(
        self, items: Sequence[Disturbance], seed: int, object_half_height_m: float
    ) -> None:
        self.items = tuple(items)
        self._rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0xD157]))
        self._half_h = object_half_height_m
        self._pour_noise = [0.0] * len(self.items)
        self._vib_noise = [0.0] * len(self.items)
        self._dirs = [
            _unit(d.axis if isinstance(d, Twist) else getattr(d, "direction", (0.0, 0.0, 1.0)))
            for d in self.items
        ]
        # Activity windows [start, end), looked up every physics step.
        win = [(d.start_s, d.start_s + d.duration_s) for d in self.items]
        self._fine = [
            w
            for d, w in zip(self.items, win, strict=True)
            if isinstance(d, Vibration | Shake)
            or (isinstance(d, Push | Twist) and d.profile != "step")
        ]
        self._wrench_win = [
            w
            for d, w in zip(self.items, win, strict=True)
            if isinstance(d, Push | Twist | Vibration)
        ]
        self._shake_win = [w for d, w in zip(self.items, win, strict=True) if isinstance(d, Shake)]
        self._pours = [(i, d) for i, d in enumerate(self.items) if isinstance(d, Pour)]
        # Push points of application (object frame, m): bottom (pull) / top (press) by default.
        self._points = [
            (
                np.asarray(d.point_mm) / 1000.0
                if d.point_mm is not None
                else np.array([0.0, 0.0, self._half_h if d.kind == "press" else -self._half_h])
            )
            if isinstance(d, Push)
            else np.zeros(3)
            for d in self.items
        ]

    def _active(self, d: Disturbance, t_s: float) -> bool:
        return d.start_s <= t_s < d.start_s + d.duration_s

    def segment_at(self, t_s: float, recovery_s: float = 1.0) -> int:
        """What part of the scenario ``t_s`` is in, for labels and figures: 1 while a
        disturbance is on, 2 within ``recovery_s`` after one ended, 0 otherwise (the hold)."""
        ended = -math.inf
        for d in self.items:
            if self._active(d, t_s):
                return 1
            end = d.start_s + d.duration_s
            if end <= t_s:
                ended = max(ended, end)
        return 2 if t_s - ended < recovery_s else 0

    def needs_fine_steps(self, t_s: float) -> bool:
        """True while something varies faster than the 160 Hz frame (update every physics step)."""
        return _in_windows(self._fine, t_s)

    def wrench_active(self, t_s: float) -> bool:
        """True while a force or torque disturbance is on (else :meth:`wrench` gives zeros)."""
        return _in_windows(self._wrench_win, t_s)

    def shake_active(self, t_s: float) -> bool:
        """True while an arm shake is on (else :meth:`arm_offset_m` gives zeros)."""
        return _in_windows(self._shake_win, t_s)

    def pour_rate_g_s(self, t_s: float, dt_s: float) -> float:
        """Total flow now; advances the seeded flow jitter by ``dt_s``."""
        total = 0.0
        for i, d in self._pours:
            if self._active(d, t_s):
                if d.jitter > 0.0:
                    # OU noise with 0.2 s correlation: a hand-held jug does not flicker at 160 Hz.
                    a = min(1.0, dt_s / 0.2)
                    self._pour_noise[i] += a * (-self._pour_noise[i]) + math.sqrt(2.0 * a) * float(
                        self._rng.standard_normal()
                    )
                total += max(0.0, d.rate_g_s * (1.0 + d.jitter * self._pour_noise[i]))
        return total

    def wrench(self, t_s: float, dt_s: float, object_xmat: F64, force: F64, torque: F64) -> None:
        """Sum of applied force and torque on the object (world frame, about its COM), in place."""
        force[:] = 0.0
        torque[:] = 0.0
        for i, d in enumerate(self.items):
            if not self._active(d, t_s):
                continue
            if isinstance(d, Push):
                e = envelope(d.profile, t_s, d.start_s, d.duration_s, d.rise_s)
                f = d.force_n * e * self._dirs[i]
                force += f
                torque += _cross3(object_xmat.reshape(3, 3) @ self._points[i], f)
            elif isinstance(d, Twist):
                e = envelope(d.profile, t_s, d.start_s, d.duration_s, d.rise_s)
                torque += d.torque_n_m * e * self._dirs[i]
            elif isinstance(d, Vibration):
                tau = t_s - d.start_s
                if d.waveform == "sine":
                    s = math.sin(2.0 * math.pi * d.frequency_hz * tau)
                else:
                    # First-order band-limited noise, unit variance, corner at frequency_hz.
                    a = min(1.0, 2.0 * math.pi * d.frequency_hz * dt_s)
                    self._vib_noise[i] += a * (-self._vib_noise[i]) + math.sqrt(
                        a * (2.0 - a)
                    ) * float(self._rng.standard_normal())
                    s = self._vib_noise[i]
                force += d.amplitude_n * s * self._dirs[i]

    def peak_grip_load_n(
        self, t0_s: float, t1_s: float, mass_kg: float, step_s: float = 0.002
    ) -> float:
        """The largest load the grasp must carry over ``[t0_s, t1_s]``: the peak of
        ``|m (a_arm + g z) - F|`` (N) from the disturbances' definitions, sampled every ``step_s``.

        A preview for the teachers (the truth bound), never for a controller: it reads the
        scenario. Pushes and sine vibrations are exact; a noise vibration counts at 3x its
        amplitude (its 3-sigma peak); an arm shake adds the inertial load of its acceleration
        ``-A (2 pi f)^2 sin(2 pi f tau)``; pours and twists add nothing here (the mass is the one
        given; a twist loads the pads with a torque, not a force).
        """
        n = max(1, math.ceil((t1_s - t0_s) / step_s - 1e-9)) + 1
        peak = 0.0
        for k in range(n):
            t = min(t0_s + k * step_s, t1_s)
            fx, fy, fz = 0.0, 0.0, mass_kg * GRAVITY_M_S2  # what the pads must hold up
            for i, d in enumerate(self.items):
                if not self._active(d, t):
                    continue
                u = self._dirs[i]
                if isinstance(d, Push):
                    f = d.force_n * envelope(d.profile, t, d.start_s, d.duration_s, d.rise_s)
                elif isinstance(d, Vibration):
                    w = 2.0 * math.pi * d.frequency_hz * (t - d.start_s)
                    f = d.amplitude_n * (math.sin(w) if d.waveform == "sine" else 3.0)
                elif isinstance(d, Shake):
                    w = 2.0 * math.pi * d.frequency_hz
                    # The inertial load m a points along the acceleration; the pads supply it.
                    f = -mass_kg * d.amplitude_mm / 1000.0 * w * w * math.sin(w * (t - d.start_s))
                    fx, fy, fz = fx + f * u[0], fy + f * u[1], fz + f * u[2]
                    continue
                else:
                    continue
                # An applied force F: the pads carry -F beside the weight.
                fx, fy, fz = fx - f * u[0], fy - f * u[1], fz - f * u[2]
            peak = max(peak, math.sqrt(fx * fx + fy * fy + fz * fz))
        return peak

    def arm_offset_m(self, t_s: float) -> F64:
        """Sum of arm shake offsets (world frame, metres)."""
        out = np.zeros(3)
        for i, d in enumerate(self.items):
            if isinstance(d, Shake) and self._active(d, t_s):
                tau = t_s - d.start_s
                out += (
                    d.amplitude_mm
                    / 1000.0
                    * math.sin(2 * math.pi * d.frequency_hz * tau)
                    * (self._dirs[i])
                )
        return out

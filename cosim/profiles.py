"""Scripted speed profiles for lead (and cut-in) vehicles, sampled once on the step grid.

Pure numpy.  Both worlds read the same samples, so the SUMO co-simulation and the
SUMO-free harness drive the lead identically.

* `Piecewise`: from time `at`, the speed moves towards `speed` at `accel` (a ramp at a
  stated acceleration, m/s^2); `accel = inf` is a step.  Stop-and-go is a piecewise
  profile with speed 0 phases.
* `Sine`: v(t) = mean + amplitude sin(2 pi f t), for string-stability tests.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Phase:
    at: float  # s, when the vehicle starts moving towards `speed`
    speed: float  # m/s, target speed
    accel: float = 1.0  # m/s^2, magnitude of the ramp (both directions); inf for a step


@dataclass(frozen=True)
class Piecewise:
    v0: float  # m/s, speed at t = 0
    phases: tuple[Phase, ...] = ()

    def __post_init__(self) -> None:
        ats = [p.at for p in self.phases]
        if ats != sorted(ats):
            raise ValueError("profile phases must be in time order")
        if self.v0 < 0 or any(p.speed < 0 or p.accel <= 0 for p in self.phases):
            raise ValueError("profile speeds must be >= 0 and ramps > 0")

    def sample(self, dt: float, n_steps: int) -> np.ndarray:
        """Speeds at t = 0, dt, ..., n_steps*dt (n_steps + 1 values)."""
        v = np.empty(n_steps + 1)
        cur = float(self.v0)
        target, rate = cur, np.inf
        phases = list(self.phases)
        for k in range(n_steps + 1):
            t = k * dt
            while phases and phases[0].at <= t + 1e-9:
                ph = phases.pop(0)
                target, rate = ph.speed, ph.accel
            if k > 0:
                step = rate * dt
                cur = target if abs(target - cur) <= step else cur + np.sign(target - cur) * step
            v[k] = cur
        return v


@dataclass(frozen=True)
class Sine:
    mean: float  # m/s
    amplitude: float  # m/s
    frequency: float  # Hz

    def sample(self, dt: float, n_steps: int) -> np.ndarray:
        t = np.arange(n_steps + 1) * dt
        return self.mean + self.amplitude * np.sin(2.0 * np.pi * self.frequency * t)


Profile = Piecewise | Sine


# ==================================================================================================
# Lead inputs for string-stability studies (issue 7).  Every one is a frozen dataclass with
# `sample(dt, n_steps)`: the speeds at t = 0, dt, ..., n_steps*dt (n_steps + 1 values, m/s), never
# negative.  Times are simulation times (s), speeds m/s, accelerations m/s^2.  Bad parameters raise
# ValueError naming the class and the field.
# ==================================================================================================

import math  # noqa: E402  (kept beside the additions that use it)
from collections.abc import Sequence  # noqa: E402
from pathlib import Path  # noqa: E402


def _grid(dt: float, n_steps: int) -> np.ndarray:
    if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
        raise ValueError(f"sample: dt = {dt!r} must be a positive finite number of seconds")
    if int(n_steps) != n_steps or n_steps < 0:
        raise ValueError(f"sample: n_steps = {n_steps!r} must be an integer >= 0")
    return np.arange(int(n_steps) + 1) * float(dt)


def _need(cls: str, field: str, value, ok: bool, what: str) -> None:
    if not ok:
        raise ValueError(f"{cls}: {field} = {value!r} {what}")


def _finite(cls: str, **fields) -> None:
    for name, val in fields.items():
        try:
            fin = math.isfinite(float(val))
        except (TypeError, ValueError):
            fin = False
        _need(cls, name, val, fin, "must be a finite number")


_EPS_T = 1e-9  # s: an event at `at` takes effect at the grid time within this of it


@dataclass(frozen=True)
class Sinusoid:
    """v(t) = mean for t < start, mean + amplitude sin(2 pi frequency (t - start)) from start on.

    Smooth start: the speed is continuous at `start` (the sine starts at its zero crossing,
    going up); the acceleration jumps there from 0 to 2 pi f amplitude.  amplitude <= mean,
    so the speed is never negative."""

    mean: float  # m/s
    amplitude: float  # m/s
    frequency: float  # Hz
    start: float = 0.0  # s

    def __post_init__(self) -> None:
        c = "Sinusoid"
        _finite(c, mean=self.mean, amplitude=self.amplitude, frequency=self.frequency, start=self.start)
        _need(c, "mean", self.mean, self.mean > 0, "must be > 0 m/s")
        _need(c, "amplitude", self.amplitude, 0 <= self.amplitude <= self.mean,
              f"must be in [0, mean = {self.mean!r}] m/s (the speed would go negative)")
        _need(c, "frequency", self.frequency, self.frequency > 0, "must be > 0 Hz")
        _need(c, "start", self.start, self.start >= 0, "must be >= 0 s")

    def sample(self, dt: float, n_steps: int) -> np.ndarray:
        t = _grid(dt, n_steps) - self.start
        s = np.where(t > 0, np.sin(2.0 * np.pi * self.frequency * np.maximum(t, 0.0)), 0.0)
        return self.mean + self.amplitude * s


CHIRP_SWEEPS = ("linear", "log")


@dataclass(frozen=True)
class Chirp:
    """A swept sine for estimating |Gamma(jw)| in one run.

    With u = t - start in [0, duration], the instantaneous frequency (Hz) is
        linear: f(u) = f0 + (f1 - f0) u / duration,
        log:    f(u) = f0 (f1 / f0) ** (u / duration),
    and v = mean + amplitude sin(phi(u)) with phi(u) = 2 pi int_0^u f.  Before `start` the speed
    is `mean`.  After `duration` the sweep goes on at f1 until phi reaches the next multiple of
    pi (at most half a period, 1 / (2 f1)), where the speed is back at `mean`, and then holds
    `mean`: the speed is continuous throughout and the disturbance has finite energy, so the
    ratio of the spectra of two vehicles' speeds is their transfer function."""

    mean: float  # m/s
    amplitude: float  # m/s
    f0: float  # Hz, frequency at start
    f1: float  # Hz, frequency at start + duration
    start: float = 0.0  # s
    duration: float = 600.0  # s
    sweep: str = "linear"  # "linear" | "log"

    def __post_init__(self) -> None:
        c = "Chirp"
        _finite(c, mean=self.mean, amplitude=self.amplitude, f0=self.f0, f1=self.f1, start=self.start,
                duration=self.duration)
        _need(c, "mean", self.mean, self.mean > 0, "must be > 0 m/s")
        _need(c, "amplitude", self.amplitude, 0 <= self.amplitude <= self.mean,
              f"must be in [0, mean = {self.mean!r}] m/s (the speed would go negative)")
        _need(c, "f0", self.f0, self.f0 > 0, "must be > 0 Hz")
        _need(c, "f1", self.f1, self.f1 > 0, "must be > 0 Hz")
        _need(c, "start", self.start, self.start >= 0, "must be >= 0 s")
        _need(c, "duration", self.duration, self.duration > 0, "must be > 0 s")
        _need(c, "sweep", self.sweep, self.sweep in CHIRP_SWEEPS, f"must be one of {CHIRP_SWEEPS}")

    def frequency_at(self, t) -> np.ndarray:
        """Instantaneous frequency (Hz) at simulation times t (f0 before start, f1 after the sweep)."""
        u = np.clip(np.asarray(t, float) - self.start, 0.0, self.duration) / self.duration
        if self.sweep == "linear":
            return self.f0 + (self.f1 - self.f0) * u
        return self.f0 * (self.f1 / self.f0) ** u

    def _phase(self, u: np.ndarray) -> np.ndarray:
        d, f0, f1 = self.duration, self.f0, self.f1
        uc = np.clip(u, 0.0, d)
        if self.sweep == "linear" or f0 == f1:
            ph = f0 * uc + (f1 - f0) * uc * uc / (2.0 * d)
        else:
            k = math.log(f1 / f0)
            ph = f0 * d / k * ((f1 / f0) ** (uc / d) - 1.0)
        return 2.0 * np.pi * (ph + f1 * np.maximum(u - d, 0.0))

    @property
    def end(self) -> float:
        """s: when the speed is back at `mean` (the next multiple of pi of the phase after the sweep)."""
        ph_end = float(self._phase(np.array([self.duration]))[0])
        extra = (math.ceil(ph_end / math.pi - 1e-12) * math.pi - ph_end) / (2.0 * math.pi * self.f1)
        return self.start + self.duration + extra

    def sample(self, dt: float, n_steps: int) -> np.ndarray:
        t = _grid(dt, n_steps)
        u = t - self.start
        on = (u > 0) & (t < self.end)
        return self.mean + self.amplitude * np.where(on, np.sin(self._phase(np.maximum(u, 0.0))), 0.0)


@dataclass(frozen=True)
class BrakePulse:
    """Constant `speed`, then from `at` a deceleration `decel` for `duration` seconds.

    The speed stops falling at 0 (a pulse longer than speed / decel ends in a stop).  After the
    pulse the lead holds the lower speed, or, with recover_accel > 0, accelerates back to `speed`
    at recover_accel.  The speed is piecewise linear in time and sampled exactly (continuous)."""

    speed: float  # m/s, before the pulse
    decel: float  # m/s^2, > 0: magnitude of the deceleration during the pulse
    duration: float  # s
    at: float = 0.0  # s, start of the pulse
    recover_accel: float = 0.0  # m/s^2, 0: stay at the lower speed

    def __post_init__(self) -> None:
        c = "BrakePulse"
        _finite(c, speed=self.speed, decel=self.decel, duration=self.duration, at=self.at,
                recover_accel=self.recover_accel)
        _need(c, "speed", self.speed, self.speed >= 0, "must be >= 0 m/s")
        _need(c, "decel", self.decel, self.decel > 0, "must be > 0 m/s^2 (a magnitude)")
        _need(c, "duration", self.duration, self.duration > 0, "must be > 0 s")
        _need(c, "at", self.at, self.at >= 0, "must be >= 0 s")
        _need(c, "recover_accel", self.recover_accel, self.recover_accel >= 0, "must be >= 0 m/s^2")

    @property
    def low_speed(self) -> float:
        """m/s, the speed at the end of the pulse."""
        return max(self.speed - self.decel * self.duration, 0.0)

    def sample(self, dt: float, n_steps: int) -> np.ndarray:
        t = _grid(dt, n_steps)
        u = np.clip(t - self.at, 0.0, self.duration)
        v = np.maximum(self.speed - self.decel * u, 0.0)
        if self.recover_accel > 0:
            r = np.maximum(t - self.at - self.duration, 0.0)
            v = np.minimum(v + self.recover_accel * r, self.speed)
        return v


@dataclass(frozen=True)
class Step:
    """speed0 before `at`, speed1 from `at` on.

    accel = inf (default) is an EXACT step: the first grid time t_k >= at already has speed1, so
    the speed jumps by speed1 - speed0 within one step (the logged acceleration of the step before
    is (speed1 - speed0) / dt).  A finite accel (m/s^2) ramps from speed0 at `at` to speed1 at that
    rate, sampled exactly."""

    speed0: float  # m/s
    speed1: float  # m/s
    at: float  # s
    accel: float = math.inf  # m/s^2, magnitude of the ramp; inf: exact step

    def __post_init__(self) -> None:
        c = "Step"
        _finite(c, speed0=self.speed0, speed1=self.speed1, at=self.at)
        _need(c, "speed0", self.speed0, self.speed0 >= 0, "must be >= 0 m/s")
        _need(c, "speed1", self.speed1, self.speed1 >= 0, "must be >= 0 m/s")
        _need(c, "at", self.at, self.at >= 0, "must be >= 0 s")
        _need(c, "accel", self.accel, (not math.isnan(self.accel)) and self.accel > 0, "must be > 0 m/s^2 or inf")

    def sample(self, dt: float, n_steps: int) -> np.ndarray:
        t = _grid(dt, n_steps)
        if math.isinf(self.accel):
            return np.where(t >= self.at - _EPS_T, self.speed1, self.speed0).astype(float)
        dv = self.speed1 - self.speed0
        ramp = np.minimum(self.accel * np.maximum(t - self.at, 0.0), abs(dv))
        return self.speed0 + math.copysign(1.0, dv) * ramp


TRACE_KINDS = ("speed", "accel")


@dataclass(frozen=True)
class Trace:
    """A recorded lead trajectory, resampled to the step.

    `times` (s, strictly increasing, trace clock) and `values` (m/s for kind="speed", m/s^2 for
    kind="accel").  Trace time `t0` (default: the first time) is simulation time 0.
    * speed: linear interpolation of the speed at every grid time; before the first and after
      the last sample the end values are held.
    * accel: the acceleration is interpolated linearly and integrated EXACTLY (the integral of
      the piecewise-linear interpolant) from v0 at simulation time 0; the acceleration is 0
      outside the trace.  The speed stops at 0 instead of going negative (v_k = max(v_{k-1} +
      dv_k, 0), computed as the Lindley recursion S_k - min(0, min_{j<=k} S_j)).
    Values are stored as tuples so the dataclass stays hashable and immutable."""

    times: tuple[float, ...]  # s
    values: tuple[float, ...]  # m/s or m/s^2
    kind: str = "speed"
    v0: float | None = None  # m/s, initial speed for kind="accel" (required there)
    t0: float | None = None  # s, trace time at simulation time 0 (default: times[0])

    def __post_init__(self) -> None:
        c = "Trace"
        object.__setattr__(self, "times", tuple(float(x) for x in self.times))
        object.__setattr__(self, "values", tuple(float(x) for x in self.values))
        t, v = np.asarray(self.times), np.asarray(self.values)
        _need(c, "kind", self.kind, self.kind in TRACE_KINDS, f"must be one of {TRACE_KINDS}")
        _need(c, "times", f"<{t.size} values>", t.size >= 2, "must hold at least 2 samples")
        _need(c, "values", f"<{v.size} values>", v.size == t.size, f"must have as many samples as times ({t.size})")
        bad = np.flatnonzero(~np.isfinite(t))
        _need(c, "times", f"[{bad[0] if bad.size else ''}]", bad.size == 0, "must be finite")
        bad = np.flatnonzero(~np.isfinite(v))
        _need(c, "values", f"[{bad[0] if bad.size else ''}]", bad.size == 0, "must be finite")
        bad = np.flatnonzero(np.diff(t) <= 0)
        _need(c, "times", f"[{bad[0] + 1 if bad.size else ''}]", bad.size == 0, "must be strictly increasing")
        if self.kind == "speed":
            bad = np.flatnonzero(v < 0)
            _need(c, "values", f"[{bad[0] if bad.size else ''}] = {v[bad[0]] if bad.size else ''}", bad.size == 0,
                  "is a negative speed")
            _need(c, "v0", self.v0, self.v0 is None, "is only for kind='accel' (a speed trace starts at its own value)")
        else:
            _need(c, "v0", self.v0, self.v0 is not None, "is required for kind='accel' (m/s)")
            _finite(c, v0=self.v0)
            _need(c, "v0", self.v0, self.v0 >= 0, "must be >= 0 m/s")
        if self.t0 is not None:
            _finite(c, t0=self.t0)

    @property
    def origin(self) -> float:
        """s, the trace time at simulation time 0."""
        return self.times[0] if self.t0 is None else float(self.t0)

    def sample(self, dt: float, n_steps: int) -> np.ndarray:
        tt = _grid(dt, n_steps) + self.origin
        t, y = np.asarray(self.times), np.asarray(self.values)
        if self.kind == "speed":
            return np.interp(tt, t, y)
        # exact integral of the piecewise-linear acceleration, zero outside [t[0], t[-1]]
        cum = np.concatenate([[0.0], np.cumsum(0.5 * (y[1:] + y[:-1]) * np.diff(t))])

        def integral(x: np.ndarray) -> np.ndarray:
            xc = np.clip(x, t[0], t[-1])
            i = np.clip(np.searchsorted(t, xc, side="right") - 1, 0, t.size - 2)
            u = xc - t[i]
            slope = (y[i + 1] - y[i]) / (t[i + 1] - t[i])
            return cum[i] + y[i] * u + 0.5 * slope * u * u

        s = float(self.v0) + integral(tt) - integral(np.array([tt[0]]))[0]
        return np.maximum(s - np.minimum(np.minimum.accumulate(s), 0.0), 0.0)


TIME_UNITS = {"s": 1.0, "ms": 1e-3}  # to s
SPEED_UNITS = {"m/s": 1.0, "km/h": 1.0 / 3.6}  # to m/s
ACCEL_UNITS = {"m/s^2": 1.0}  # to m/s^2


def _cell(x) -> str:
    """A CSV cell as a reader wrote it: 'abc' for text, nan or 1e+400 for a number (never np.float64(nan))."""
    if isinstance(x, str):
        return repr(x[:40] + ("..." if len(x) > 40 else ""))
    try:
        return f"{float(x):g}"
    except (TypeError, ValueError, OverflowError):
        return repr(x)[:40]


def load_trace(path, time_col: str, value_col: str, kind: str = "speed",
               units: Sequence[str] = ("s", "m/s"), *, v0: float | None = None, t0: float | None = None) -> Trace:
    """A `Trace` from a CSV (.csv, .csv.gz) or parquet (.parquet, .pq) file.

    `units` = (time unit, value unit): time in "s" or "ms"; a speed in "m/s" or "km/h"; an
    acceleration in "m/s^2".  The columns are converted to SI once, here.  Errors are ValueError
    "PATH: COLUMN: PROBLEM".  pandas is imported here only (the profiles are pure numpy)."""
    path = Path(path)
    if kind not in TRACE_KINDS:
        raise ValueError(f"{path}: kind: {kind!r} must be one of {TRACE_KINDS}")
    try:
        t_unit, v_unit = units
    except (TypeError, ValueError):
        raise ValueError(f"{path}: units: {units!r} must be (time unit, value unit)") from None
    if t_unit not in TIME_UNITS:
        raise ValueError(f"{path}: units: time unit {t_unit!r} must be one of {tuple(TIME_UNITS)}")
    table = SPEED_UNITS if kind == "speed" else ACCEL_UNITS
    if v_unit not in table:
        raise ValueError(f"{path}: units: {kind} unit {v_unit!r} must be one of {tuple(table)}")
    import pandas as pd  # noqa: PLC0415  (lazy: only the loader needs it)

    name = path.name.lower()
    try:
        if name.endswith((".parquet", ".pq")):
            df = pd.read_parquet(path)
        elif name.endswith((".csv", ".csv.gz")):
            df = pd.read_csv(path, comment="#")
        else:
            raise ValueError(f"{path}: file: unknown format (use .csv, .csv.gz, .parquet or .pq)")
    except (OSError, pd.errors.ParserError, pd.errors.EmptyDataError) as exc:
        raise ValueError(f"{path}: file: cannot read: {exc}") from None
    cols = {}
    for col in (time_col, value_col):
        if col not in df.columns:
            raise ValueError(f"{path}: {col}: no such column (columns: {', '.join(map(str, df.columns))})")
        x = pd.to_numeric(df[col], errors="coerce").to_numpy(dtype=float)
        bad = np.flatnonzero(~np.isfinite(x))
        if bad.size:
            raise ValueError(f"{path}: {col}: row {int(bad[0])} is not a finite number ({_cell(df[col].iloc[bad[0]])})")
        cols[col] = x
    t = cols[time_col] * TIME_UNITS[t_unit]
    y = cols[value_col] * table[v_unit]
    bad = np.flatnonzero(np.diff(t) <= 0)
    if bad.size:
        raise ValueError(f"{path}: {time_col}: times must be strictly increasing (row {int(bad[0]) + 1})")
    if kind == "speed" and (y < 0).any():
        raise ValueError(f"{path}: {value_col}: row {int(np.flatnonzero(y < 0)[0])} is a negative speed")
    try:
        return Trace(tuple(t), tuple(y), kind=kind, v0=v0, t0=t0)
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None


LeadProfile = Piecewise | Sine | Sinusoid | Chirp | BrakePulse | Step | Trace
"""Every lead input; `Profile` above is the older union of the first two (the harness and the
scenario typing still name it)."""


def initial_speed(profile: LeadProfile) -> float:
    """m/s, the profile's speed at simulation time 0."""
    return float(profile.sample(1.0, 0)[0])


def onset(profile: LeadProfile, dt: float, n_steps: int, tol: float = 1e-9) -> float | None:
    """s, the first grid time at which the sampled speed differs from its initial value by more
    than `tol` (m/s); None when it never does within n_steps steps of dt."""
    v = profile.sample(dt, n_steps)
    moved = np.flatnonzero(np.abs(v - v[0]) > tol)
    return None if moved.size == 0 else float(moved[0] * dt)

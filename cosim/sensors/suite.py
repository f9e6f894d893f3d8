"""`SensorSuite`: the sensor models of a string, between the world's Snapshot and the controllers.

Every step, `read(snap)` returns the Snapshot the controllers see: the same object fields,
with the radar's gap and leader speed and the GPS limit replaced by what the sensors report,
and `new_target` set (the radar's track is a new object this step).  The world's own Snapshot
(the truth) is what the log records.  Order within a step (host i, step k):

1. the scene: the true gap and range rate v_leader - v of the in-path target, and its ID;
   a `ghost` fault puts its false target there where it is closer than the real one;
2. latency: the scene of step k - L_i, L_i = the nominal latency plus any `latency` fault;
3. the nominal radar's own noise, `dropout` faults remove the target, `noise` faults add
   Gaussian noise (range >= 0);
4. the tracking filter (the nominal radar's alpha-beta; a new object ID starts a new track);
5. `stuck` faults freeze the output (gap, leader speed) at its value when they began;
6. `gps_limit` faults replace the map's limit.

Random draws come from one Generator seeded from the scenario seed with its own spawn key,
drawn every step for the nominal radar's noise and at the steps where a noise or dropout fault
is active: the same seed gives the same run.  (The compiled path draws the noise floor for many
steps at once when it is the only draw, i.e. without dropout and noise faults: the same numbers,
since a Generator fills an array in order; a step without faults then builds no fault lists.)

Two paths give the same readings (tests/test_sensor_kernel.py): the numpy code here (the
reference, and the fallback without numba) and the numba kernel of steps 1-5
(cosim/sensors/kernel.py), chosen by `compiled` as in cosim.vehicle.jit.  The compiled path
draws the same numbers from the same Generator in the same order and passes them in, and carries
the target IDs as integer codes of one vocabulary (`SensorSuite.codes`; "" is 0) instead of
strings: equal codes are equal IDs, so the new-object flag is the same.
"""

from __future__ import annotations

import dataclasses
from typing import Sequence

import numpy as np

from ..sensing import Labels, Vocabulary
from ..vehicle.jit import use_compiled
from .faults import FaultSpec
from .radar import AlphaBeta, DelayLine, RadarParams, steps_of

SENSOR_STREAM = 0x53454E53  # spawn key of the sensors' random stream ("SENS")
_BLOCK_VALUES = 4096  # the compiled path draws the noise floor this many values at a time (when it is the only draw)


class SensorSuite:
    """The radar and GPS of n hosts (string order) with the faults `faults`, stepped every dt seconds."""

    def __init__(self, n: int, dt: float, radar: RadarParams = RadarParams(), faults: Sequence[FaultSpec] = (),
                 rng: np.random.Generator | None = None, *, compiled: bool | None = None):
        self.n, self.dt = int(n), float(dt)
        self.radar = radar
        self.faults = tuple(faults)
        for f in self.faults:
            if f.host is not None and not 0 <= f.host < self.n:
                raise ValueError(f"sensor fault {f.kind} at t={f.at:g}: host {f.host} does not exist")
        self.rng = rng if rng is not None else np.random.default_rng(np.random.SeedSequence(0, spawn_key=(SENSOR_STREAM,)))
        self.lag = radar.latency_steps(dt)
        extra = max([steps_of(f.latency, dt) for f in self.faults if f.kind == "latency"], default=0)
        self.line = DelayLine(self.n, self.lag + extra + 1)
        self.filter = AlphaBeta(self.n, radar.alpha, radar.beta) if radar.filtered else None
        self._masks = [self._mask(f.host) for f in self.faults]
        self._prev_id = np.full(self.n, "", dtype=object)
        self._frozen = np.zeros(self.n, bool)
        self._frozen_gap = np.full(self.n, np.inf)
        self._frozen_vl = np.full(self.n, np.nan)
        self.k = 0
        self.compiled = use_compiled(compiled)
        if self.compiled:
            self._setup_compiled()

    @classmethod
    def from_seed(cls, n: int, dt: float, seed: int, radar: RadarParams = RadarParams(),
                  faults: Sequence[FaultSpec] = (), *, compiled: bool | None = None) -> "SensorSuite":
        """A suite whose draws come from the scenario seed's own sensor stream."""
        rng = np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=(SENSOR_STREAM,)))
        return cls(n, dt, radar, faults, rng, compiled=compiled)

    # ------------------------------------------------------------------ the compiled path
    def _setup_compiled(self) -> None:
        """The kernel's state (delay line, IDs as codes) and the constant arguments, made once."""
        from . import kernel

        n = self.n
        self._kernel = kernel.radar_step
        self.codes = Vocabulary(("",))  # target ID -> code; "" (no target) is 0
        self._tables: dict[int, tuple] = {}  # id(words) -> (words, their codes): the Labels seen
        self._by_kind = {kind: [(f, m) for f, m in zip(self.faults, self._masks) if f.kind == kind]
                         for kind in ("ghost", "latency", "dropout", "noise", "stuck", "gps_limit")}
        self._ghost_code = {id(f): self.codes[f"ghost@{f.at:g}"] for f, _ in self._by_kind["ghost"]}
        depth = self.line.depth
        self._h = (np.zeros((depth, n)), np.zeros((depth, n)), np.zeros((depth, n), np.int64))
        self._prev_code = np.zeros(n, np.int64)
        self._lag = np.full(n, self.lag, np.int64)
        self._none = (np.zeros((0, n), bool), np.zeros(0), np.zeros(0), np.zeros(0, np.int64),
                      np.zeros((0, n)), np.zeros((0, 2, n)))
        self._e_none = np.zeros((2, n))
        self._no_stuck = np.zeros(n, bool)
        f = self.filter
        self._track = (f.r, f.rd) if f is not None else (np.full(n, np.inf), np.full(n, np.nan))
        radar = self.radar
        self._radar_args = (radar.noisy, float(radar.sigma_gap), float(radar.sigma_rate))
        self._filter_args = (f is not None, float(radar.alpha), float(radar.beta), self.dt)
        # Without dropout or noise faults the noise floor is the stream's only draw: it is drawn for
        # _BLOCK steps at once, which gives the same numbers (a Generator fills an array in order)
        self._one_draw = radar.noisy and not self._by_kind["dropout"] and not self._by_kind["noise"]
        self._block = max(1, _BLOCK_VALUES // max(2 * n, 1))
        self._e_block, self._e_next = self._e_none[None], self._block  # (steps, 2, n) drawn, next row

    def _noise_floor(self) -> np.ndarray:
        """The noise floor's standard normal draws (2, n) of this step (see _setup_compiled)."""
        if not self._one_draw:
            return self.rng.standard_normal((2, self.n))
        i = self._e_next
        if i >= self._block:
            self._e_block, i = self.rng.standard_normal((self._block, 2, self.n)), 0
        self._e_next = i + 1
        return self._e_block[i]

    def id_codes(self, ids) -> np.ndarray:
        """int64 codes of the target IDs `ids` (Labels, or a sequence of strings) in `self.codes`."""
        if type(ids) is Labels:
            words = ids.words
            entry = self._tables.get(id(words))
            if entry is None or entry[0] is not words or entry[1].size < len(words):  # new words (append-only)
                entry = self._tables[id(words)] = (words, np.fromiter(map(self.codes.__getitem__, words), np.int64,
                                                                      count=len(words)))
            return entry[1][ids.codes]
        return np.fromiter(map(self.codes.__getitem__, ids), np.int64, count=len(ids))

    def _active(self, t: float, kind: str):
        for f, m in zip(self.faults, self._masks):
            if f.kind == kind and f.active(t):
                yield f, m

    def _active_compiled(self, t: float, kind: str) -> list:
        return [(f, m) for f, m in self._by_kind[kind] if f.active(t)]

    def _read_compiled(self, snap, k: int, t: float, v):
        n, rng, none = self.n, self.rng, self._none
        codes = self.id_codes(snap.leader)
        if not self.faults:  # the nominal radar alone: no fault lists to build
            gap, vl, new = np.empty(n), np.empty(n), np.empty(n, bool)
            r, rd = self._track
            h_gap, h_rate, h_id = self._h
            e_nom = self._noise_floor() if self.radar.noisy else self._e_none
            self._kernel(k, v, snap.gap, snap.v_leader, codes, *none[:4], h_gap, h_rate, h_id, self._lag,
                         none[0], none[1], none[4], *self._radar_args, e_nom, none[0], none[1], none[2], none[5],
                         self._prev_code, *self._filter_args, r, rd, self._no_stuck, self._frozen,
                         self._frozen_gap, self._frozen_vl, gap, vl, new)
            return _replaced(snap, gap=gap, v_leader=vl, new_target=new)
        ghosts = self._active_compiled(t, "ghost")
        if ghosts:
            g = (np.array([m for _, m in ghosts]), np.array([f.distance for f, _ in ghosts], float),
                 np.array([f.speed for f, _ in ghosts], float), np.array([self._ghost_code[id(f)] for f, _ in ghosts],
                                                                         np.int64))
        else:
            g = none[:4]
        lat = self._active_compiled(t, "latency")
        lag = self._lag
        for f, m in lat:
            lag = lag + np.where(m, steps_of(f.latency, self.dt), 0)
        drops = self._active_compiled(t, "dropout")
        if drops:  # the draws in the numpy path's order: each dropout, the noise floor, each noise fault
            d = (np.array([m for _, m in drops]), np.array([f.probability for f, _ in drops], float),
                 np.array([rng.random(n) for _ in drops]))
        else:
            d = (none[0], none[1], none[4])
        noisy = self.radar.noisy
        e_nom = self._noise_floor() if noisy else self._e_none
        noise = self._active_compiled(t, "noise")
        if noise:
            q = (np.array([m for _, m in noise]), np.array([f.sigma_gap for f, _ in noise], float),
                 np.array([f.sigma_rate for f, _ in noise], float), np.array([rng.standard_normal((2, n)) for _ in noise]))
        else:
            q = (none[0], none[1], none[2], none[5])
        stuck_f = self._active_compiled(t, "stuck")
        if stuck_f:
            stuck = np.zeros(n, bool)
            for _, m in stuck_f:
                stuck |= m
        else:
            stuck = self._no_stuck
        gap, vl, new = np.empty(n), np.empty(n), np.empty(n, bool)
        r, rd = self._track
        h_gap, h_rate, h_id = self._h
        self._kernel(k, v, snap.gap, snap.v_leader, codes, *g, h_gap, h_rate, h_id, lag, *d, noisy,
                     float(self.radar.sigma_gap), float(self.radar.sigma_rate), e_nom, *q, self._prev_code,
                     self.filter is not None, float(self.radar.alpha), float(self.radar.beta), self.dt, r, rd,
                     stuck, self._frozen, self._frozen_gap, self._frozen_vl, gap, vl, new)
        v_limit = snap.v_limit
        for f, m in self._active_compiled(t, "gps_limit"):
            v_limit = np.where(m, f.limit, v_limit)
        return _replaced(snap, gap=gap, v_leader=vl, v_limit=v_limit, new_target=new)

    @property
    def passthrough(self) -> bool:
        """The ideal radar and no fault: the controllers read the truth."""
        return self.filter is None and self.lag == 0 and not self.faults

    def _mask(self, host: int | None) -> np.ndarray:
        m = np.zeros(self.n, bool)
        if host is None:
            m[:] = True
        else:
            m[host] = True
        return m

    def read(self, snap):
        """The Snapshot the controllers see at this step (cosim.sensing.Snapshot; see the module doc)."""
        k, t, v = self.k, snap.t, snap.v
        self.k += 1
        if self.compiled:
            if self.passthrough:
                codes = self.id_codes(snap.leader)
                new = codes != self._prev_code
                self._prev_code = codes
                return _replaced(snap, new_target=new)
            return self._read_compiled(snap, k, t, v)
        if self.passthrough:
            ids = np.asarray(snap.leader, dtype=object)  # the bridge passes a cosim.sensing.Labels
            new = ids != self._prev_id
            self._prev_id = ids
            return dataclasses.replace(snap, new_target=np.asarray(new, bool))
        gap = np.asarray(snap.gap, float)
        with np.errstate(invalid="ignore"):
            rate = np.where(np.isfinite(gap), snap.v_leader - v, np.nan)
        ids = snap.leader
        # 1. a ghost target in the scene
        for f, m in self._active(t, "ghost"):
            closer = m & (f.distance < gap)
            if closer.any():
                gap = np.where(closer, f.distance, gap)
                rate = np.where(closer, f.speed - v, rate)
                ids = np.where(closer, f"ghost@{f.at:g}", ids)
        # 2. latency
        self.line.push(k, (gap, rate, ids))
        lag = np.full(self.n, self.lag, np.int64)
        for f, m in self._active(t, "latency"):
            lag = lag + np.where(m, steps_of(f.latency, self.dt), 0)
        gap, rate, ids = self.line.read(k, lag)
        # 3. dropouts and noise on the raw measurement
        for f, m in self._active(t, "dropout"):
            lost = m & (self.rng.random(self.n) < f.probability)
            gap = np.where(lost, np.inf, gap)
            rate = np.where(lost, np.nan, rate)
            ids = np.where(lost, "", ids)
        if self.radar.noisy:
            e_gap, e_rate = self.rng.standard_normal((2, self.n))
            gap = np.maximum(gap + self.radar.sigma_gap * e_gap, 0.0)  # inf stays inf
            rate = rate + self.radar.sigma_rate * e_rate
        for f, m in self._active(t, "noise"):
            e_gap, e_rate = self.rng.standard_normal((2, self.n))
            gap = np.where(m, np.maximum(gap + f.sigma_gap * e_gap, 0.0), gap)  # inf stays inf
            rate = np.where(m, rate + f.sigma_rate * e_rate, rate)
        new = np.asarray(ids != self._prev_id, bool)
        self._prev_id = ids
        # 4. tracking
        if self.filter is not None:
            gap, rate = self.filter.step(gap, rate, new, self.dt)
        with np.errstate(invalid="ignore"):
            v_leader = np.where(np.isfinite(gap), v + rate, np.nan)
        # 5. stuck output
        stuck = np.zeros(self.n, bool)
        for _, m in self._active(t, "stuck"):
            stuck |= m
        start = stuck & ~self._frozen
        self._frozen_gap = np.where(start, gap, self._frozen_gap)
        self._frozen_vl = np.where(start, v_leader, self._frozen_vl)
        self._frozen = stuck
        if stuck.any():
            gap = np.where(stuck, self._frozen_gap, gap)
            v_leader = np.where(stuck, self._frozen_vl, v_leader)
            new = new & ~stuck
        # 6. the map's speed limit
        v_limit = snap.v_limit
        for f, m in self._active(t, "gps_limit"):
            v_limit = np.where(m, f.limit, v_limit)
        return dataclasses.replace(snap, gap=gap, v_leader=v_leader, v_limit=v_limit, new_target=new)


def _replaced(snap, **changes):
    """dataclasses.replace(snap, **changes) for a Snapshot, without its per-field introspection (a
    Snapshot has no __post_init__): a shallow copy with `changes` set."""
    out = object.__new__(type(snap))
    out.__dict__.update(snap.__dict__)
    out.__dict__.update(changes)
    return out

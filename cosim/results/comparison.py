"""The per-variant comparison table of a real-traffic run (issue 10), streamed from the log, and its plot.

`TrafficMetrics` takes the same log chunks as the writer (host rows only; numpy, one pass per
column per chunk) and, with the variant's event summary (cosim.results.events), gives one row of
the table, ``summary.json`` ``comparison.VARIANT`` (keys :data:`METRICS`).  `plot_comparison`
draws ``comparison.png``: one panel per metric, one bar per variant.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from .rowgroups import by_value

SPEEDING_MARGIN = 2.0 / 3.6  # m/s: "above the limit + 2 km/h" (issue 10)
ZONE_GRACE = 1.0  # s: "once it is 1 s into a lower-limit zone" (issue 10), from its first row there

# (key, unit, meaning)
METRICS: tuple[tuple[str, str, str], ...] = (
    ("collisions", "-", "collisions with a host involved (SUMO's getCollisions)"),
    ("cut_ins", "-", "cut_in events of the hosts"),
    ("cut_in_min_gap", "m", "smallest gap at a cut-in (null: none)"),
    ("cut_in_min_ttc", "s", "smallest time to collision at a closing cut-in (null: none)"),
    ("brake_time", "s", "host time in Brake, summed over the hosts"),
    ("speeding_time", "s", "host time above the legal limit + 2 km/h, summed over the hosts"),
    ("zone_speeding_time", "s", "the same, counting only the rows 1 s or more into a lower-limit zone (after the "
     "limit at the host dropped, until it rises again)"),
    ("zone_excess_max", "m/s", "the largest v - limit on those rows (null: no host entered a lower-limit zone)"),
    ("rms_accel", "m/s^2", "RMS acceleration over every host row"),
    ("rms_jerk", "m/s^3", "RMS jerk over every host row"),
    ("completed", "-", "hosts that reached their route's end (an `arrived` event), of `hosts`"),
    ("hosts", "-", "hosts of the variant"),
    ("travel_time", "s", "mean over the hosts that completed their route of the time from the start of the run to "
     "their arrival (null: none completed)"),
    ("travel_time_max", "s", "the longest of those travel times: the last host's arrival (null: none completed)"),
    ("travel_time_per_km", "s/km", "mean over the hosts of time logged / distance driven, per km"),
    ("mean_speed", "m/s", "mean over the hosts of distance driven / time logged"),
    ("speed_std", "m/s", "standard deviation of the speed over every logged row (t >= 0) of every vehicle in the "
     "network, hosts and traffic (null unless scenario.log_traffic = \"all\")"),
    ("speed_std_route", "m/s", "the same over the rows on the main route's edges"),
    ("host_teleports", "-", "teleports of hosts"),
    ("background_teleports", "-", "teleports of the other vehicles, counted apart"),
    ("per_host", "-", "per host ID: `completed` (bool), `travel_time` (s, null unless completed), `distance` (m "
     "driven until its last logged row), `speeding_time` (s above the legal limit + 2 km/h)"),
)
_NOT_PLOTTED = ("host_teleports", "background_teleports", "per_host", "hosts")


class SpeedSpread:
    """The pooled standard deviation of speeds fed in chunks: one pass, sums shifted by the first
    speed seen (so that sum of squares minus square of sum does not cancel), population std (ddof 0)."""

    def __init__(self):
        self.n = 0
        self.shift: float | None = None
        self.s1 = self.s2 = 0.0

    def add(self, v: np.ndarray) -> None:
        v = np.asarray(v, dtype=float)
        v = v[np.isfinite(v)]
        if not v.size:
            return
        if self.shift is None:
            self.shift = float(v[0])
        d = v - self.shift
        self.n += int(v.size)
        self.s1 += float(d.sum())
        self.s2 += float(np.dot(d, d))

    def std(self) -> float | None:
        if not self.n:
            return None
        mean = self.s1 / self.n
        return math.sqrt(max(self.s2 / self.n - mean * mean, 0.0))


class TrafficMetrics:
    """One variant's row of the comparison table, from its log chunks (see the module doc).

    `all_traffic` (scenario.log_traffic = "all": every vehicle has rows) adds the speed spread of
    the whole traffic, hosts and background: over every row with t >= 0, and over those on
    `route_edges` (the main route)."""

    def __init__(self, dt_log: float, *, all_traffic: bool = False, route_edges=()):
        self.dt_log = float(dt_log)
        self.all_traffic = bool(all_traffic)
        self.route_edges = frozenset(route_edges)
        self.spread, self.spread_route = SpeedSpread(), SpeedSpread()
        self.brake_rows = 0
        self.speeding_rows = 0
        self.speeding_by: dict[str, int] = {}  # host -> rows above the limit + 2 km/h
        self.zone_rows = 0
        self.zone_excess: float | None = None
        self._zone: dict[str, tuple[float, float]] = {}  # host -> (its last limit, time its lower zone began)
        self.sum_a2 = self.n_a = 0.0
        self.sum_j2 = self.n_j = 0.0
        self.first: dict[str, tuple[float, float]] = {}  # host -> (t, x) of its first row
        self.last: dict[str, tuple[float, float]] = {}

    def add(self, columns: Mapping[str, np.ndarray]) -> None:
        if self.all_traffic:
            self._add_spread(columns)
        idx = np.flatnonzero(np.asarray(columns["string_pos"]) >= 0)
        if not idx.size:
            return
        state = np.asarray(columns["state"], dtype=object)[idx]
        v = np.asarray(columns["v"], dtype=float)[idx]
        lim = np.asarray(columns["v_limit"], dtype=float)[idx]
        a = np.asarray(columns["a"], dtype=float)[idx]
        j = np.asarray(columns["jerk"], dtype=float)[idx]
        self.brake_rows += int(np.count_nonzero(state == "Brake"))
        with np.errstate(invalid="ignore"):
            fast = v > lim + SPEEDING_MARGIN
        self.speeding_rows += int(np.count_nonzero(fast))
        fa, fj = np.isfinite(a), np.isfinite(j)
        self.sum_a2 += float(np.dot(a[fa], a[fa]))
        self.n_a += int(fa.sum())
        self.sum_j2 += float(np.dot(j[fj], j[fj]))
        self.n_j += int(fj.sum())
        t = np.asarray(columns["t"], dtype=float)[idx]
        x = np.asarray(columns["x"], dtype=float)[idx]
        for h, rows in by_value(columns["vehicle"], idx):  # a loop over the hosts, their rows found in one pass
            self.first.setdefault(h, (float(t[rows[0]]), float(x[rows[0]])))
            self.last[h] = (float(t[rows[-1]]), float(x[rows[-1]]))
            self.speeding_by[h] = self.speeding_by.get(h, 0) + int(np.count_nonzero(fast[rows]))
            self._zones(h, t[rows], v[rows], lim[rows])

    def _zones(self, h: str, t: np.ndarray, v: np.ndarray, lim: np.ndarray) -> None:
        """One host's rows of a chunk: the time each row has spent in a lower-limit zone (entered
        where the limit drops, left where it rises), and the speeding there."""
        last, begun = self._zone.get(h, (math.nan, math.nan))
        before = np.r_[last, lim[:-1]]
        with np.errstate(invalid="ignore"):
            drop, rise = lim < before - 1e-9, lim > before + 1e-9
        change = drop | rise
        at = np.maximum.accumulate(np.where(change, np.arange(t.size), -1))
        begin = np.where(at >= 0, np.where(drop[np.maximum(at, 0)], t[np.maximum(at, 0)], math.nan), begun)
        with np.errstate(invalid="ignore"):
            inside = t - begin >= ZONE_GRACE - 1e-9
            excess = v - lim
            self.zone_rows += int(np.count_nonzero(inside & (excess > SPEEDING_MARGIN)))
        if inside.any():
            worst = float(np.max(excess[inside]))
            self.zone_excess = worst if self.zone_excess is None else max(self.zone_excess, worst)
        self._zone[h] = (float(lim[-1]), float(begin[-1]))

    def _add_spread(self, columns: Mapping[str, np.ndarray]) -> None:
        role = np.asarray(columns["role"], dtype=object)
        keep = ((role == "host") | (role == "traffic")) & (np.asarray(columns["t"], dtype=float) >= 0.0)
        v = np.asarray(columns["v"], dtype=float)[keep]
        self.spread.add(v)
        if self.route_edges:
            edge = np.asarray(columns["edge"], dtype=object)[keep]
            on = np.fromiter((e in self.route_edges for e in edge.tolist()), dtype=bool, count=edge.size)
            self.spread_route.add(v[on])

    def finish(self, events: Mapping | None = None, *, arrivals=(), hosts=()) -> dict:
        """The table row; `events` is cosim.results.events.EventDetector.summary(), `arrivals` the
        bridge's record of the hosts that completed their route (t, vehicle, travel_time, distance),
        `hosts` the variant's host IDs (default: those with rows)."""
        ev = dict(events or {})
        arrived = {a["vehicle"]: a for a in arrivals}
        hosts = list(hosts) or list(self.first)
        per_host = {}
        for h in hosts:
            a = arrived.get(h)
            x0 = self.first.get(h, (0.0, 0.0))[1]
            x1 = self.last.get(h, (0.0, x0))[1]
            per_host[h] = {"completed": a is not None,
                           "travel_time": None if a is None else a.get("travel_time"),
                           "distance": round(x1 - x0, 3) if h in self.first else None,
                           "speeding_time": round(self.speeding_by.get(h, 0) * self.dt_log, 6)}
        times = [p["travel_time"] for p in per_host.values() if p["travel_time"] is not None]
        counts = ev.get("counts", {})
        pace, speed = [], []
        for h, (t0, x0) in self.first.items():
            t1, x1 = self.last[h]
            if x1 > x0 and t1 > t0:
                pace.append((t1 - t0) / (x1 - x0) * 1000.0)
                speed.append((x1 - x0) / (t1 - t0))
        return {
            "collisions": int(ev.get("host_collisions", 0)),
            "cut_ins": int(counts.get("cut_in", 0)),
            "cut_in_min_gap": ev.get("cut_in_min_gap"),
            "cut_in_min_ttc": ev.get("cut_in_min_ttc"),
            "brake_time": round(self.brake_rows * self.dt_log, 6),
            "speeding_time": round(self.speeding_rows * self.dt_log, 6),
            "zone_speeding_time": round(self.zone_rows * self.dt_log, 6),
            "zone_excess_max": None if self.zone_excess is None else round(self.zone_excess, 4),
            "rms_accel": round(math.sqrt(self.sum_a2 / self.n_a), 4) if self.n_a else None,
            "rms_jerk": round(math.sqrt(self.sum_j2 / self.n_j), 4) if self.n_j else None,
            "completed": sum(p["completed"] for p in per_host.values()),
            "hosts": len(per_host),
            "travel_time": round(float(np.mean(times)), 3) if times else None,
            "travel_time_max": round(float(max(times)), 3) if times else None,
            "travel_time_per_km": round(float(np.mean(pace)), 3) if pace else None,
            "mean_speed": round(float(np.mean(speed)), 3) if speed else None,
            "speed_std": _round(self.spread.std()) if self.all_traffic else None,
            "speed_std_route": _round(self.spread_route.std()) if self.all_traffic and self.route_edges else None,
            "host_teleports": int(ev.get("host_teleports", 0)),
            "background_teleports": int(ev.get("background_teleports", 0)),
            "per_host": per_host,
        }


def _round(x: float | None) -> float | None:
    return None if x is None else round(x, 4)


def comparison_table(per_variant: Mapping[str, Mapping]) -> dict[str, dict]:
    """``summary.json`` ``comparison``: {variant: row} of the variants that have a row."""
    return {v: dict(e["traffic"]) for v, e in per_variant.items() if isinstance(e.get("traffic"), Mapping)}


def markdown_table() -> str:
    lines = ["| key | unit | meaning |", "|---|---|---|"]
    lines += [f"| `{k}` | {u} | {d} |" for k, u, d in METRICS]
    return "\n".join(lines)


def plot_comparison(table: Mapping[str, Mapping], path: Path, title: str = "") -> Path | None:
    """comparison.png: one panel per metric, one bar per variant (None when there is nothing to plot)."""
    if not table:
        return None
    from matplotlib.backends.backend_agg import FigureCanvasAgg  # Agg canvas, no pyplot (as string_plots)
    from matplotlib.figure import Figure

    from .writer import write_bytes_atomic

    names = list(table)
    keys = [k for k, _, _ in METRICS if k not in _NOT_PLOTTED
            and not (k.startswith("speed_std") and all(table[n].get(k) is None for n in names))]
    cols = math.ceil(len(keys) / 2)
    fig = Figure(figsize=(3.0 * cols, 6.0))
    FigureCanvasAgg(fig)
    axes = fig.subplots(2, cols)
    units = {k: u for k, u, _ in METRICS}
    for ax, k in zip(axes.flat, keys):
        vals = [table[n].get(k) for n in names]
        ax.bar(range(len(names)), [np.nan if x is None else x for x in vals], color=[f"C{i}" for i in range(len(names))])
        ax.set_xticks(range(len(names)), names, rotation=30, ha="right", fontsize=8)
        ax.set_title(f"{k} [{units[k]}]", fontsize=9)
        finite = [x for x in vals if x is not None]
        top = max(finite, default=0.0)
        ax.set_ylim(min(0.0, *finite) if finite else 0.0, top * 1.15 if top > 0 else 1.0)
        for i, x in enumerate(vals):
            ax.text(i, 0 if x is None else x, "n/a" if x is None else f"{x:.3g}", ha="center", va="bottom",
                    fontsize=7)
    for ax in list(axes.flat)[len(keys):]:
        ax.axis("off")
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    write_bytes_atomic(Path(path), buf.getvalue())
    return Path(path)

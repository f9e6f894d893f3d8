"""The ring entry of a variant's summary (summary.json: variants.NAME.ring), and ring positions.

    entry = variant_ring(sc, part / "log.parquet", variant, start)

Computed in the variant's worker after its run, from four columns of the part log (t, vehicle,
role, v, x; 22 cars at 2 Hz for 900 s are 40,000 rows), like the string entry
(cosim.results.string_summary).

**The metric** (Stern et al. 2018 report the same for their ring experiment): the standard
deviation of the speeds of the *human* cars (role ``traffic``), pooled over every car and every
logged time of a window (population std, ddof 0), in m/s.  Two windows
(cosim.scenario.model.Ring.windows): ``before`` = the ``ring.window`` seconds before
``ring.engage_at``, ``after`` = the last ``ring.window`` seconds of the run, both ends
included.  ``reduction`` = 1 - after / before.  A variant with ``human_hosts = true`` has the
same windows, so the all-human run is the reference for the same times.  Each window also holds
the mean, minimum and maximum speed, the share of samples below :data:`STOPPED` (cars standing in
the jam), the hosts' speed std, and the ground-frame speed of the jam (:func:`jam_speed`).

**Ring positions**: the log's ``x`` is the distance driven since insertion; a vehicle's position
on the ring is (its start distance from the start of edge e0 + x) modulo the circumference,
with the start distances of cosim.road.ring_traffic.placements (`start`: recomputed from the
scenario by the runner, cosim.road.ring_traffic.start_distances; they are a pure function of the
ring, the seed and the counts), under ``start`` in the entry.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np

COLUMNS = ("variant", "t", "vehicle", "role", "v", "x")
STOPPED = 0.5  # m/s: below this a car counts as standing in the jam
MIN_JAM_STD = 0.5  # m/s: below this speed std there is no jam to track (jam_speed is None)


def _read(path: Path):
    import pyarrow.parquet as pq

    pf = pq.ParquetFile(path)
    have = set(pf.schema_arrow.names)
    return pf.read(columns=[c for c in COLUMNS if c in have]).to_pandas()


def positions(df, start: Mapping[str, float], circumference: float) -> np.ndarray:
    """m, each row's position on the ring: (start[vehicle] + x) mod circumference."""
    s0 = df["vehicle"].map(start).to_numpy(dtype=float)
    return np.mod(s0 + df["x"].to_numpy(dtype=float), circumference)


def jam_speed(t: np.ndarray, vehicle: np.ndarray, v: np.ndarray, s: np.ndarray, circumference: float) -> float | None:
    """m/s, the ground-frame speed of the jam: the least-squares slope of the unwrapped ring position
    of the slowest car at each logged time (negative: it travels backwards, against the traffic).
    None with fewer than 10 times or no jam (speed std below :data:`MIN_JAM_STD`)."""
    if t.size == 0 or float(np.std(v)) < MIN_JAM_STD:
        return None
    order = np.lexsort((v, t))  # by time, slowest first within a time
    t_s, s_s = t[order], s[order]
    first = np.concatenate([[True], t_s[1:] != t_s[:-1]])
    times, pos = t_s[first], s_s[first]
    if times.size < 10:
        return None
    step = np.diff(pos)
    step = (step + circumference / 2) % circumference - circumference / 2  # shortest way round
    unwrapped = np.concatenate([[pos[0]], pos[0] + np.cumsum(step)])
    slope = np.polyfit(times - times[0], unwrapped, 1)[0]
    return float(slope)


def window_stats(df, t0: float, t1: float, *, start: Mapping[str, float] | None = None,
                 circumference: float | None = None) -> dict:
    """The statistics of one window [t0, t1] (s) of one variant's log (see the module doc)."""
    t = df["t"].to_numpy(dtype=float)
    inside = (t >= t0 - 1e-9) & (t <= t1 + 1e-9)
    role = df["role"].to_numpy()
    hum = inside & (role == "traffic")
    host = inside & (role == "host")
    v = df["v"].to_numpy(dtype=float)
    vh = v[hum]
    out: dict = {"t": [t0, t1], "cars": len(set(df["vehicle"].to_numpy()[hum].tolist())), "samples": int(vh.size)}
    if vh.size == 0:
        return {**out, "speed_std": None, "speed_mean": None, "speed_min": None, "speed_max": None,
                "stopped_share": None, "host_speed_std": None, "jam_speed": None}
    out.update({"speed_std": float(np.std(vh)), "speed_mean": float(np.mean(vh)), "speed_min": float(np.min(vh)),
                "speed_max": float(np.max(vh)), "stopped_share": float(np.mean(vh < STOPPED)),
                "host_speed_std": float(np.std(v[host])) if host.any() else None})
    jam = None
    if start is not None and circumference is not None:
        sub = df[hum]
        jam = jam_speed(t[hum], sub["vehicle"].to_numpy(), vh, positions(sub, start, circumference), circumference)
    out["jam_speed"] = jam
    return out


def ring_metrics(df, windows: Mapping[str, tuple[float, float]], *, start: Mapping[str, float] | None = None,
                 circumference: float | None = None) -> dict:
    """{window name: window_stats} for one variant's log, plus ``reduction`` = 1 - after / before
    of the human cars' speed std (None unless both windows have a std and before's is > 0)."""
    out = {name: window_stats(df, t0, t1, start=start, circumference=circumference)
           for name, (t0, t1) in windows.items()}
    b, a = out.get("before", {}).get("speed_std"), out.get("after", {}).get("speed_std")
    out["reduction"] = (1.0 - a / b) if (a is not None and b) else None
    return out


def variant_ring(sc, part: Path, variant, start: Mapping[str, float]) -> dict | None:
    """variants.NAME.ring of the summary, from the part log at `part`; None off the ring or without a log.
    `start`: m, every vehicle's start distance from the start of e0, by ID (cosim.road.ring_traffic.start_distances)."""
    if sc.ring is None:
        return None
    part = Path(part)
    if not part.is_file():
        return None
    df = _read(part)
    if df.empty:
        return None
    r = sc.ring
    start = dict(start)
    out = {"metric": "population std of the human cars' speeds, pooled over cars and logged times of the window",
           "circumference": r.circumference, "vehicles": r.vehicles, "model": r.model, "params": dict(r.params),
           "engage_at": None if variant.human_hosts else r.engage_at, "human_hosts": bool(variant.human_hosts)}
    out.update(ring_metrics(df, r.windows(sc.duration), start=start, circumference=r.circumference))
    out["start"] = start
    return out


def ring_plots(out_dir: Path, df, summary: dict) -> list[Path]:
    """space_time_ring_<variant>.png for every variant with a ring entry (cosim.results.ring_plots)."""
    from .ring_plots import plot_ring_space_time

    out = []
    for name, v in summary.get("variants", {}).items():
        r = v.get("ring")
        if not r or "start" not in r:
            continue
        sub = df[df["variant"] == name]
        title = f"{summary.get('scenario', '')} / {name}: {r['vehicles']} cars on a {r['circumference']:g} m ring"
        out.append(plot_ring_space_time(sub, Path(out_dir) / f"space_time_ring_{name}.png", start=r["start"],
                                        circumference=r["circumference"], engage_at=r.get("engage_at"),
                                        title=title))
    return out


__all__ = ["COLUMNS", "STOPPED", "jam_speed", "positions", "ring_metrics", "ring_plots",
           "variant_ring", "window_stats"]

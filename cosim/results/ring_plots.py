"""The space-time diagram of a ring run: position on the ring against time, coloured by speed.

Every vehicle of the log (human cars and hosts) is one line of (t, position on the ring), the
position being (start + x) mod circumference (cosim.results.ring_summary.positions); a line
breaks where it wraps round.  Hosts are drawn thicker and outlined in black, so that the wave
can be seen passing through them; a dashed line marks the hosts' engagement.  Rendered like
cosim.results.string_plots (Agg canvas, no pyplot, atomic write; format from the suffix).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from .string_plots import KMH, SPEED_CMAP, _figure, _save

MAX_POINTS_PER_LINE = 4000  # decimation of long runs


def plot_ring_space_time(df, path, *, start: Mapping[str, float], circumference: float,
                         engage_at: float | None = None, title: str = "",
                         speed_range: tuple[float, float] | None = None) -> Path:
    """Space-time diagram of one variant's log `df` on a ring (see the module doc)."""
    from matplotlib.collections import LineCollection  # noqa: PLC0415

    from .ring_summary import positions  # noqa: PLC0415

    if not (math.isfinite(circumference) and circumference > 0):
        raise ValueError(f"circumference = {circumference!r} must be > 0 m")
    df = df[df["vehicle"].isin(list(start))].sort_values(["vehicle", "t"])
    s_all = positions(df, start, circumference)
    v_all = df["v"].to_numpy(dtype=float)
    lo, hi = speed_range if speed_range else (float(np.nanmin(v_all)), float(np.nanmax(v_all)))
    if not hi > lo:
        hi = lo + 1.0
    fig = _figure(10.0, 6.0)
    ax = fig.subplots()
    coll = None
    veh = df["vehicle"].to_numpy()
    t_all = df["t"].to_numpy(dtype=float)
    roles = df["role"].to_numpy() if "role" in df else np.full(len(df), "traffic", dtype=object)
    bounds = np.flatnonzero(np.concatenate([[True], veh[1:] != veh[:-1], [True]]))
    for a, b in zip(bounds[:-1], bounds[1:]):
        t, p, v = t_all[a:b], s_all[a:b], v_all[a:b]
        stride = max(1, int(math.ceil(t.size / MAX_POINTS_PER_LINE)))
        t, p, v = t[::stride], p[::stride], v[::stride]
        if t.size < 2:
            continue
        seg = np.stack([np.column_stack([t[:-1], p[:-1]]), np.column_stack([t[1:], p[1:]])], axis=1)
        keep = np.isfinite(seg).all(axis=(1, 2)) & (np.abs(np.diff(p)) < 0.5 * circumference)
        host = roles[a] == "host"
        if host:  # a black outline under the host's line
            ax.add_collection(LineCollection(seg[keep], colors="k", linewidths=3.2, zorder=2))
        coll = LineCollection(seg[keep], array=KMH * 0.5 * (v[:-1] + v[1:])[keep], cmap=SPEED_CMAP,
                              linewidths=2.0 if host else 0.9, zorder=3 if host else 1)
        coll.set_clim(KMH * lo, KMH * hi)
        ax.add_collection(coll)
    if engage_at is not None:
        ax.axvline(engage_at, color="k", linestyle="--", linewidth=1.0, zorder=4)
        ax.text(engage_at, circumference * 0.985, " host engages ", va="top", ha="left", fontsize=9, zorder=5,
                bbox=dict(facecolor="white", edgecolor="none", alpha=0.8, pad=1.5))
    ax.set_xlim(float(t_all.min()), float(t_all.max()))
    ax.set_ylim(0.0, circumference)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("position on the ring [m]")
    if coll is not None:
        cb = fig.colorbar(coll, ax=ax)
        cb.set_label("speed [km/h]")
    ax.set_title(title or "space-time diagram on the ring")
    return _save(fig, path)


__all__ = ["plot_ring_space_time"]

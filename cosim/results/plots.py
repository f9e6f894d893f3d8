"""Paper-ready plots of a tidy log (see :mod:`cosim.layout`).

matplotlib is imported inside the functions only, and figures are rendered
with the Agg canvas explicitly (``matplotlib.figure.Figure`` +
``FigureCanvasAgg``): no pyplot, no global backend switch, no display needed,
nothing happens at import time.  Files are written atomically (rendered, then
written to a tmp file with the same suffix in the same directory and
``os.replace``-d).

Layout: one row of axes per variant (shared time axis), figure size
10 x (3 per variant) inches, 120 dpi, legends to the right of the axes.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import pandas as pd

from cosim.results.summary import STATES
from cosim.results.writer import write_bytes_atomic

MS_TO_KMH = 3.6
DPI = 120
WIDTH_IN = 10.0
HEIGHT_PER_VARIANT_IN = 3.0
BAND_ALPHA = 0.18

# Fixed background colour per controller state (immutable: tuple of pairs).
STATE_COLOURS: tuple[tuple[str, str], ...] = (
    ("OFF", "#8c8c8c"),
    ("Standby", "#b0bec5"),
    ("Cruise", "#43a047"),
    ("Trail", "#1e88e5"),
    ("Brake", "#e53935"),
    ("Speed_Limit", "#fb8c00"),
    ("Flat", "#8e24aa"),
)
UNKNOWN_STATE_COLOUR = "#6d4c41"
# Line colours of the hosts by string position (cycled).
HOST_COLOURS: tuple[str, ...] = (
    "#08306b", "#c2185b", "#00796b", "#5d4037", "#512da8", "#f57f17", "#455a64", "#689f38",
)


def state_colour(state: str) -> str:
    for name, colour in STATE_COLOURS:
        if name == state:
            return colour
    return UNKNOWN_STATE_COLOUR


def _host_colour(pos: int) -> str:
    return HOST_COLOURS[max(int(pos), 0) % len(HOST_COLOURS)]


# --------------------------------------------------------------------------- #
# data helpers
# --------------------------------------------------------------------------- #


def _variants(df: pd.DataFrame) -> list[str]:
    if df.empty or "variant" not in df.columns:
        return []
    return [str(v) for v in pd.unique(df["variant"].fillna("").astype(str))]


def _hosts(dv: pd.DataFrame) -> list[tuple[str, int, pd.DataFrame]]:
    """(vehicle, string_pos, rows sorted by t) of the hosts of one variant, by string_pos."""
    out = []
    for vid, g in dv[dv["role"] == "host"].groupby("vehicle", sort=False):
        pos = pd.to_numeric(g["string_pos"], errors="coerce").dropna()
        out.append((str(vid), int(pos.iloc[0]) if len(pos) else -1, g.sort_values("t", kind="stable")))
    out.sort(key=lambda h: (h[1] < 0, h[1]))
    return out


def _first_host(hosts):
    for h in hosts:
        if h[1] == 0:
            return h
    return hosts[0] if hosts else None


def _f(g: pd.DataFrame, name: str) -> np.ndarray:
    return g[name].to_numpy(dtype=np.float64, na_value=np.nan)


def _s(g: pd.DataFrame, name: str) -> np.ndarray:
    return g[name].fillna("").astype(str).to_numpy(dtype=object)


def _state_runs(t: np.ndarray, states: np.ndarray) -> list[tuple[str, float, float]]:
    """Runs of equal state as (state, t_start, t_end); a run ends where the next begins."""
    n = len(t)
    if n == 0:
        return []
    step = float(np.median(np.diff(t))) if n > 1 else 0.0
    change = np.flatnonzero(states[1:] != states[:-1]) + 1
    starts = np.concatenate(([0], change))
    ends = np.concatenate((change, [n]))
    runs = []
    for s, e in zip(starts, ends):
        t1 = t[e] if e < n else t[-1] + step
        if states[s]:
            runs.append((str(states[s]), float(t[s]), float(t1)))
    return runs


# --------------------------------------------------------------------------- #
# figure helpers
# --------------------------------------------------------------------------- #


def _new_figure(n_axes: int, title: str):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(WIDTH_IN, HEIGHT_PER_VARIANT_IN * max(n_axes, 1)), dpi=DPI)
    FigureCanvasAgg(fig)
    axes = fig.subplots(max(n_axes, 1), 1, sharex=True, squeeze=False)[:, 0]
    if title:
        fig.suptitle(title, fontsize=12)
    for ax in axes:
        ax.grid(True, which="major", linewidth=0.5, alpha=0.5)
        ax.tick_params(labelsize=9)
    return fig, list(axes)


def _no_data(ax, what: str) -> None:
    ax.text(0.5, 0.5, f"no {what}", transform=ax.transAxes, ha="center", va="center", color="0.4")


def _draw_state_bands(ax, runs) -> list[str]:
    """Background bands, one PolyCollection per state (x in data, y spanning the axes)."""
    from matplotlib.collections import PolyCollection

    by_state: dict[str, list] = {}
    for state, t0, t1 in runs:
        by_state.setdefault(state, []).append(((t0, 0.0), (t0, 1.0), (t1, 1.0), (t1, 0.0)))
    for state, verts in by_state.items():
        coll = PolyCollection(verts, facecolors=state_colour(state), edgecolors="none", alpha=BAND_ALPHA,
                              transform=ax.get_xaxis_transform(), zorder=0)
        ax.add_collection(coll, autolim=False)
    return list(by_state)


def _state_legend(ax, states: list[str]):
    from matplotlib.patches import Patch

    known = [s for s in STATES if s in states]
    order = known + sorted(s for s in states if s not in STATES)
    handles = [Patch(facecolor=state_colour(s), alpha=min(1.0, BAND_ALPHA * 3), edgecolor="none", label=s)
               for s in order]
    return ax.legend(handles=handles, title="state (host 0)", loc="lower left", bbox_to_anchor=(1.01, 0.0),
                     fontsize=8, title_fontsize=8, frameon=False, borderaxespad=0.0)


def _line_legend(ax) -> None:
    handles, labels = ax.get_legend_handles_labels()
    if handles:
        ax.legend(handles, labels, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False,
                  borderaxespad=0.0)


def _save(fig, path: Path) -> Path:
    path = Path(path)
    fmt = path.suffix.lstrip(".").lower() or "png"
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format=fmt, dpi=DPI)
    write_bytes_atomic(path, buf.getvalue(), tmp_suffix=path.suffix or ".png")
    return path


def _set_xlim(axes, df: pd.DataFrame) -> None:
    if df.empty:
        return
    t = _f(df, "t")
    t = t[np.isfinite(t)]
    if t.size and t.max() > t.min():
        axes[0].set_xlim(float(t.min()), float(t.max()))


# --------------------------------------------------------------------------- #
# public plots
# --------------------------------------------------------------------------- #


def plot_speed(df: pd.DataFrame, path: Path, title: str) -> Path:
    """Speed over time, one subplot per variant.

    Hosts' speed (solid, one colour per string position), the lead's speed
    (black, dotted), the speed of a cut-in vehicle while it is host 0's leader
    (dash-dot), the first host's legal limit ``v_limit`` (thin dashed grey),
    all in km/h; the first host's controller ``state`` as coloured background
    bands with their legend."""
    variants = _variants(df)
    fig, axes = _new_figure(len(variants), title)
    if not variants:
        _no_data(axes[0], "data")
    states_seen: list[str] = []
    for ax, variant in zip(axes, variants):
        dv = df[df["variant"].astype(str) == variant]
        hosts = _hosts(dv)
        first = _first_host(hosts)

        if first is not None:
            g0 = first[2]
            for s in _draw_state_bands(ax, _state_runs(_f(g0, "t"), _s(g0, "state"))):
                if s not in states_seen:
                    states_seen.append(s)
            ax.plot(_f(g0, "t"), _f(g0, "v_limit") * MS_TO_KMH, color="0.45", linestyle="--", linewidth=0.8,
                    label="speed limit", zorder=1)

        leads = dv[dv["role"] == "lead"]
        for vid, g in leads.groupby("vehicle", sort=False):
            g = g.sort_values("t", kind="stable")
            label = "lead" if leads["vehicle"].nunique() == 1 else f"lead {vid}"
            ax.plot(_f(g, "t"), _f(g, "v") * MS_TO_KMH, color="black", linestyle=":", linewidth=1.4,
                    label=label, zorder=2)

        if first is not None:
            cut_ids = set(dv.loc[dv["role"] == "cut_in", "vehicle"].astype(str))
            if cut_ids:
                g0 = first[2]
                mask = np.isin(_s(g0, "leader"), list(cut_ids))
                if mask.any():
                    v_cut = np.where(mask, _f(g0, "v_leader"), np.nan) * MS_TO_KMH
                    ax.plot(_f(g0, "t"), v_cut, color="#6d4c41", linestyle="-.", linewidth=1.2,
                            label="cut-in (as leader)", zorder=2)

        for vid, pos, g in hosts:
            ax.plot(_f(g, "t"), _f(g, "v") * MS_TO_KMH, color=_host_colour(pos), linewidth=1.3,
                    label=f"host {pos} ({vid})", zorder=3)

        if not hosts and leads.empty:
            _no_data(ax, "host or lead rows")
        ax.set_title(variant, loc="left", fontsize=10)
        ax.set_ylabel("speed [km/h]")
        _line_legend(ax)
    if states_seen and variants:
        axes[0].add_artist(_state_legend(axes[0], states_seen))
        # keep the line legend of the first axes (add_artist + re-create)
        _line_legend(axes[0])
    axes[-1].set_xlabel("time t [s]")
    _set_xlim(axes, df)
    try:
        return _save(fig, path)
    finally:
        fig.clear()


def plot_gap(df: pd.DataFrame, path: Path, title: str) -> Path:
    """Gap to the leader over time, one subplot per variant: each host's gap
    (m), and host 0's desired gap ``d_des`` and minimum gap ``d_min`` as thin
    lines."""
    variants = _variants(df)
    fig, axes = _new_figure(len(variants), title)
    if not variants:
        _no_data(axes[0], "data")
    for ax, variant in zip(axes, variants):
        dv = df[df["variant"].astype(str) == variant]
        hosts = _hosts(dv)
        first = _first_host(hosts)
        if first is None:
            _no_data(ax, "host rows")
        else:
            g0 = first[2]
            t0 = _f(g0, "t")
            ax.plot(t0, _f(g0, "d_des"), color="#2e7d32", linestyle="--", linewidth=0.9,
                    label=f"d_des (host {first[1]})", zorder=2)
            ax.plot(t0, _f(g0, "d_min"), color="#c62828", linestyle=":", linewidth=1.1,
                    label=f"d_min (host {first[1]})", zorder=2)
        for vid, pos, g in hosts:
            ax.plot(_f(g, "t"), _f(g, "gap"), color=_host_colour(pos), linewidth=1.3,
                    label=f"host {pos} ({vid})", zorder=3)
        ax.set_title(variant, loc="left", fontsize=10)
        ax.set_ylabel("gap [m]")
        _line_legend(ax)
    axes[-1].set_xlabel("time t [s]")
    _set_xlim(axes, df)
    try:
        return _save(fig, path)
    finally:
        fig.clear()


def plot_all(out_dir: Path, df: pd.DataFrame, title: str) -> list[Path]:
    """``out_dir/speed.png`` and ``out_dir/gap.png`` (each written atomically)."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    return [plot_speed(df, out_dir / "speed.png", title), plot_gap(df, out_dir / "gap.png", title)]

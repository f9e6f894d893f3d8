"""Shared look and drawing primitives of cosim's figures.

matplotlib is imported inside the functions only, and figures are rendered with the Agg
canvas explicitly (``matplotlib.figure.Figure`` + ``FigureCanvasAgg``): no pyplot, no
process-wide backend switch, no display needed, nothing happens at import time.  Files are
written atomically (rendered into memory, then :func:`cosim.results.writer.write_bytes_atomic`).

Every PNG carries the run's completeness in its text chunks (see
:meth:`cosim.results.figdata.RunView.metadata`), and an incomplete run is stamped visibly
too (:func:`stamp_incomplete`).
"""

from __future__ import annotations

import io
import math
from collections.abc import Mapping, Sequence
from pathlib import Path

from cosim.results.figdata import COLLISION, CUT_IN, CUT_OUT, Event, RunView, VariantView
from cosim.results.writer import write_bytes_atomic

MS_TO_KMH = 3.6  # km/h per m/s, for the speed axes only
DPI = 120

BAND_ALPHA = 0.18  # state bands behind the speed lines
# Fixed colour per controller state (immutable: tuple of pairs).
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

# Hosts by string position; no black (lead), no orange (cut-in), no grey (limits).
# Ten clearly distinct colours (matplotlib's tab10 without its orange and grey, and a navy and a dark
# teal): the panels show up to 10 hosts (plots.PANEL_MAX_HOSTS), and no two may look alike (the
# earlier set had two magentas, host1 and host7 of 8).  tests/test_plots.py checks their distances.
HOST_COLOURS: tuple[str, ...] = (
    "#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#8c564b", "#e377c2", "#17becf", "#bcbd22", "#0b2e6b", "#00695c",
)
HOST_COLORMAP = "viridis"  # longer strings: position along the string as a sequential colour
LEAD_STYLE = dict(color="black", linestyle=(0, (1, 1.5)), linewidth=1.5)
CUT_IN_STYLE = dict(color="#ff6f00", linestyle=(0, (4, 2)), linewidth=2.0)  # drawn above the hosts
TRAFFIC_STYLE = dict(color="0.35", linestyle=(0, (3, 1, 1, 1)), linewidth=1.0)
LIMIT_STYLE = dict(color="0.45", linestyle="--", linewidth=0.9)
D_DES_STYLE = dict(color="#2e7d32", linestyle="--", linewidth=1.0)
D_MIN_STYLE = dict(color="#c62828", linestyle=":", linewidth=1.2)
A_DES_STYLE = dict(linestyle=(0, (2, 1.5)), linewidth=0.9, alpha=0.9)
HOST_WIDTH = 1.4
NO_LEADER_HATCH = "////"
NO_LEADER_COLOUR = "0.55"
STAMP_COLOUR = "#b71c1c"
EVENT_COLOURS: tuple[tuple[str, str], ...] = ((CUT_IN, "#e65100"), (CUT_OUT, "#e65100"), (COLLISION, "#b71c1c"))

# z-order: bands < hatch < limits/desired gaps < hosts < lead < cut-in < events < stamp
Z_BAND, Z_HATCH, Z_REF, Z_HOST, Z_LEAD, Z_CUT, Z_EVENT, Z_STAMP = 0.2, 0.5, 1.5, 3.0, 3.5, 4.0, 4.5, 6.0


def state_colour(state: str) -> str:
    for name, colour in STATE_COLOURS:
        if name == state:
            return colour
    return UNKNOWN_STATE_COLOUR


def event_colour(kind: str) -> str:
    for name, colour in EVENT_COLOURS:
        if name == kind:
            return colour
    return "0.3"


def host_colour(pos: int, n_hosts: int) -> str:
    """Colour of the host at string position ``pos`` in a string of ``n_hosts``: distinct
    colours for short strings, a sequential colormap (dark = front) for long ones."""
    pos = max(int(pos), 0)
    if n_hosts <= len(HOST_COLOURS):
        return HOST_COLOURS[pos % len(HOST_COLOURS)]
    from matplotlib import colormaps
    from matplotlib.colors import to_hex

    return to_hex(colormaps[HOST_COLORMAP](0.9 * pos / max(n_hosts - 1, 1)))


def fit_title(text: str, width_in: float, fontsize: float) -> str:
    """`text` wrapped onto lines that fit a figure `width_in` inches wide at `fontsize` points (a
    character of DejaVu Sans is about 0.6 em wide on average; 90 % of the width): a long
    "name: description" title was cut off at both edges of a narrow figure."""
    import textwrap

    chars = max(int(0.9 * width_in * 72.0 / (0.6 * fontsize)), 20)
    return "\n".join(textwrap.wrap(text, chars)) if len(text) > chars else text


def string_length(view: RunView) -> int:
    return max((len(v.hosts) for v in view.variants), default=0)


# --------------------------------------------------------------------------- #
# figure, saving
# --------------------------------------------------------------------------- #


def new_figure(width_in: float, height_in: float, dpi: int = DPI):
    """A Figure on its own Agg canvas, with constrained layout (legends outside the axes fit)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width_in, height_in), dpi=dpi, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def style_axes(ax) -> None:
    ax.grid(True, which="major", linewidth=0.5, alpha=0.5)
    ax.tick_params(labelsize=9)


def save(fig, path: Path, metadata: Mapping[str, str], title: str = "") -> Path:
    """Render ``fig`` and write it atomically; PNGs get ``metadata`` (plus ``Title``) as
    text chunks.  Clears the figure afterwards."""
    path = Path(path)
    fmt = path.suffix.lstrip(".").lower() or "png"
    meta = {"Title": title, **metadata} if fmt == "png" else None
    buf = io.BytesIO()
    try:
        fig.savefig(buf, format=fmt, dpi=fig.dpi, metadata=meta)
    finally:
        fig.clear()
    write_bytes_atomic(path, buf.getvalue(), tmp_suffix=path.suffix or ".png")
    return path


def no_data(ax, what: str) -> None:
    ax.text(0.5, 0.5, f"no {what}", transform=ax.transAxes, ha="center", va="center", color="0.4")


def set_time_limits(ax, view: RunView) -> None:
    starts = [v.t_start for v in view.variants if math.isfinite(v.t_start)]
    stops = [v.t_stop for v in view.variants if math.isfinite(v.t_stop)]
    if not starts:
        return
    t0, t1 = min(starts), max(stops)
    if not view.complete and view.duration is not None:
        t1 = max(t1, t0 + view.duration)
    if t1 > t0:
        ax.set_xlim(t0, t1)


def fit_y(axes, *, floor: float | None = None, clip: float | None = None, pad: float = 0.05) -> None:
    """Set the (shared) y-limits of ``axes`` from every data line drawn on them, with
    ``pad`` of the range as margin.  ``floor``: the axis reaches down to it at least (0 for
    gaps); ``clip``: the margin does not go below it when no data do (0 for speeds)."""
    import numpy as np

    lo, hi = math.inf, -math.inf
    for ax in axes:
        for line in ax.get_lines():
            if line.get_transform() != ax.transData:  # axvline / axhline: axes-fraction in y
                continue
            y = np.asarray(line.get_ydata(), dtype=float)
            y = y[np.isfinite(y)]
            if y.size:
                lo, hi = min(lo, float(y.min())), max(hi, float(y.max()))
    if not math.isfinite(lo):
        return
    span = (hi - lo) or max(abs(hi), 1.0)
    bottom = lo - pad * span
    if floor is not None and lo >= floor:
        bottom = floor
    if clip is not None and lo >= clip:
        bottom = max(bottom, clip)
    axes[0].set_ylim(bottom, hi + pad * span)


# --------------------------------------------------------------------------- #
# artists
# --------------------------------------------------------------------------- #


def draw_spans(ax, spans: Sequence[tuple[float, float]], *, y0: float = 0.0, y1: float = 1.0, zorder=Z_BAND,
               **style):
    """One PolyCollection of vertical spans (x in data, y in axes fraction); None if empty."""
    from matplotlib.collections import PolyCollection

    if not spans:
        return None
    verts = [((a, y0), (a, y1), (b, y1), (b, y0)) for a, b in spans]
    coll = PolyCollection(verts, transform=ax.get_xaxis_transform(), zorder=zorder, **style)
    ax.add_collection(coll, autolim=False)
    return coll


def draw_state_bands(ax, state_runs, *, y0: float = 0.0, y1: float = 1.0, alpha: float = BAND_ALPHA) -> list[str]:
    """Background bands, one collection per state; returns the states drawn."""
    by_state: dict[str, list] = {}
    for state, t0, t1 in state_runs:
        by_state.setdefault(state, []).append((t0, t1))
    for state, spans in by_state.items():
        draw_spans(ax, spans, y0=y0, y1=y1, facecolors=state_colour(state), edgecolors="none", alpha=alpha)
    return list(by_state)


def no_leader_style() -> dict:
    return dict(facecolor=(0.5, 0.5, 0.5, 0.10), edgecolor=NO_LEADER_COLOUR, hatch=NO_LEADER_HATCH, linewidth=0.0)


def draw_no_leader(ax, spans, *, y0: float = 0.0, y1: float = 1.0):
    """Hatched spans where a host's radar saw no leader (its gap is NaN)."""
    return draw_spans(ax, spans, y0=y0, y1=y1, zorder=Z_HATCH, facecolors=[(0.5, 0.5, 0.5, 0.10)],
                      edgecolors=NO_LEADER_COLOUR, hatch=NO_LEADER_HATCH, linewidths=0.0)


def no_leader_handle(label: str):
    from matplotlib.patches import Patch

    return Patch(label=label, **no_leader_style())


def state_handles(states: Sequence[str], alpha: float = min(1.0, 3 * BAND_ALPHA)):
    from matplotlib.patches import Patch

    from cosim.results.figdata import state_order

    return [Patch(facecolor=state_colour(s), alpha=alpha, edgecolor="none", label=s) for s in state_order(states)]


def event_label(e: Event, first_host: str) -> str:
    if e.kind == COLLISION:
        return f"collision {e.vehicle}/{e.other}" if e.vehicle else "collision"
    return e.kind if e.vehicle in ("", first_host) else f"{e.kind} ({e.vehicle})"


def unique_events(events: Sequence[Event], first_host: str) -> list[tuple[float, str, str]]:
    """(t, label, kind) of the events, one per label and time (several hosts, same moment)."""
    seen, out = set(), []
    for e in events:
        key = (round(e.t, 3), event_label(e, first_host))
        if key not in seen:
            seen.add(key)
            out.append((e.t, key[1], e.kind))
    return out


def _cluster_collisions(evs: list[tuple[float, str, str]], within: float) -> list[tuple[float, str, str]]:
    """Collisions less than `within` s after the first of their run share one label ("5 collisions
    from host3/host2"): one label each overlapped into unreadable text along a string.  Each
    collision keeps its own line (the caller draws a line per item; merged items are drawn at
    their own times without a label)."""
    out = [e for e in evs if e[2] != COLLISION]
    group: list[tuple[float, str, str]] = []

    def flush():
        if group:
            t0, label0, kind = group[0]
            who = label0.removeprefix("collision ").strip()
            out.append((t0, label0 if len(group) == 1 else f"{len(group)} collisions from {who}", kind))
            out.extend((t, "", kind) for t, _, _ in group[1:])
            group.clear()

    for e in sorted((e for e in evs if e[2] == COLLISION), key=lambda e: e[0]):
        if group and e[0] - group[0][0] >= within:
            flush()
        group.append(e)
    flush()
    return sorted(out, key=lambda e: e[0])


def draw_events(ax, variant: VariantView, *, labels: bool = True, fontsize: float = 7.5) -> None:
    """Vertical lines at the variant's events, labelled at the top of the axes (staggered
    when close together).  No legend entries: the label sits on the line."""
    first = variant.first.vehicle if variant.first else ""
    evs = unique_events(variant.events, first)
    if not evs:
        return
    span = max(variant.t_stop - variant.t_start, 1e-9) if math.isfinite(variant.t_stop) else 1.0
    evs = _cluster_collisions(evs, 0.06 * span)
    last_t, level = -math.inf, 0
    for t, label, kind in evs:
        colour = event_colour(kind)
        ax.axvline(t, color=colour, linewidth=0.9, linestyle=(0, (2, 2)), alpha=0.9, zorder=Z_EVENT)
        if not labels or not label:
            continue
        level = level + 1 if (t - last_t) < 0.06 * span else 0
        last_t = t
        ax.text(t, 0.97 - 0.09 * (level % 3), f" {label}", transform=ax.get_xaxis_transform(), ha="left", va="top",
                fontsize=fontsize, color=colour, zorder=Z_EVENT,
                bbox=dict(boxstyle="square,pad=0.1", facecolor="white", edgecolor="none", alpha=0.7))


def stamp_text(variant: VariantView) -> str:
    return f"incomplete at t = {variant.t_stop:.1f} s"


def stamp_incomplete(ax, variant: VariantView, view: RunView, *, text: bool = True) -> None:
    """Mark where an incomplete variant stopped: a red line, the stamp text as the axes'
    right-hand title (outside the data, so it hides nothing), and,
    when the planned duration is known, the part that never ran, greyed."""
    if variant.complete or not math.isfinite(variant.t_stop):
        return
    t = variant.t_stop
    ax.axvline(t, color=STAMP_COLOUR, linewidth=1.4, zorder=Z_STAMP)
    if view.duration is not None and variant.t_start + view.duration > t:
        draw_spans(ax, [(t, variant.t_start + view.duration)], zorder=Z_STAMP - 0.5, facecolors=["0.85"],
                   edgecolors="none", alpha=0.8)
    if text:
        ax.set_title(stamp_text(variant), loc="right", fontsize=10, fontweight="bold", color=STAMP_COLOUR)

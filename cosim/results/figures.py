"""The quantity panels: speed, gap and acceleration of one variant on one axes, and the
files ``speed.png``, ``gap.png``, ``accel.png`` (one row of axes per variant).

Rules every panel keeps:

* the variants' axes share both axes (same time range, same y-limits), so they compare
  at a glance;
* one legend entry per drawn line, labelled by vehicle ID; the desired/minimum gaps and
  ``a_des`` only for the first shown host that has them (finite values);
* the cut-in vehicle, drawn over the rows in which it is a host's radar leader, sits
  above the host lines (z-order) in its own colour and dash;
* stretches in which the first host's radar sees no leader (gap NaN) are hatched on the
  gap panel (other hosts': a bar in their colour at the bottom);
* events (cut-in, cut-in leaving, collisions) are vertical lines labelled in place;
* an incomplete variant carries "incomplete at t = ... s" (see :mod:`figstyle`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from cosim.results import figstyle as fs
from cosim.results.figdata import (
    COLLISION,
    RunView,
    Trace,
    VariantView,
    broken,
    collision_time,
    joined,
    leader_segments,
    nan_spans,
    runs,
)

WIDTH_IN = 10.0
HEIGHT_PER_VARIANT_IN = 3.0


def _line(ax, t, y, **style):
    """``ax.plot`` of one polyline, broken where rows are missing (:func:`figdata.broken`)."""
    return ax.plot(*broken(t, y), **style)


def _first_with(hosts, name: str) -> Trace | None:
    return next((h for h in hosts if h.has(name)), None)


AFTER_COLLISION_LABEL = "after a collision (not physical)"


def _host_lines(ax, variant: VariantView, n_string: int, field: str, scale: float = 1.0) -> None:
    """Each shown host's line; after the host's first collision dotted and faded (SUMO lets
    collided cars drive through each other: those rows are not physical), with one legend entry."""
    marked = False
    for h in variant.shown:
        y = getattr(h, field) * scale
        colour = fs.host_colour(h.pos, n_string)
        ct = collision_time(variant, h.vehicle)
        _line(ax, h.t, np.where(h.t <= ct, y, np.nan), color=colour, linewidth=fs.HOST_WIDTH, label=h.label,
              zorder=fs.Z_HOST)
        if np.isfinite(ct) and (h.t >= ct).any():
            _line(ax, h.t, np.where(h.t >= ct, y, np.nan), color=colour, linewidth=fs.HOST_WIDTH * 0.8,
                  linestyle=":", alpha=0.45, zorder=fs.Z_HOST)
            marked = True
    if marked:  # one legend entry, after the hosts
        ax.plot([], [], color="0.35", linewidth=fs.HOST_WIDTH * 0.8, linestyle=":", label=AFTER_COLLISION_LABEL)


def _others(ax, variant: VariantView, field: str, scale: float = 1.0) -> None:
    """The scripted lead; cut-ins while they lead a shown host; logged traffic while it leads
    the first shown host."""
    t, y = joined(variant.leads, field)
    if t.size:
        _line(ax, t, y * scale, label="lead", zorder=fs.Z_LEAD, **fs.LEAD_STYLE)
    t, y = leader_segments(variant.cut_ins, variant.shown, field)
    if t.size:
        _line(ax, t, y * scale, label="cut-in (as leader)", zorder=fs.Z_CUT, **fs.CUT_IN_STYLE)
    if variant.first is not None:
        t, y = leader_segments(variant.traffic, variant.shown[:1], field)
        if t.size:
            _line(ax, t, y * scale, label=f"traffic leader of {variant.first.vehicle}", zorder=fs.Z_LEAD,
                    **fs.TRAFFIC_STYLE)


def _collision_marks(ax, variant: VariantView) -> None:
    """A cross on the speed line of each shown host at its collisions."""
    for h in variant.shown:
        for e in variant.events:
            if e.kind != COLLISION or h.vehicle not in (e.vehicle, e.other) or not len(h.t):
                continue
            i = int(np.clip(np.searchsorted(h.t, e.t), 0, len(h.t) - 1))
            ax.plot([e.t], [h.v[i] * fs.MS_TO_KMH], marker="X", markersize=9, color=fs.STAMP_COLOUR,
                    markeredgecolor="white", linestyle="none", zorder=fs.Z_STAMP)


def draw_speed(ax, variant: VariantView, n_string: int, *, bands: bool = True) -> list[str]:
    """Speeds in km/h, a cross at collisions; with ``bands`` the first host's states as
    background bands (returns the states drawn)."""
    first = variant.first
    states: list[str] = []
    if first is not None:
        if bands:
            states = fs.draw_state_bands(ax, runs(first.t, first.state))
        if first.has("v_limit"):
            _line(ax, first.t, first.v_limit * fs.MS_TO_KMH, label="speed limit", zorder=fs.Z_REF, **fs.LIMIT_STYLE)
    _others(ax, variant, "v", fs.MS_TO_KMH)
    _host_lines(ax, variant, n_string, "v", fs.MS_TO_KMH)
    _collision_marks(ax, variant)
    if first is None and not variant.leads:
        fs.no_data(ax, "host or lead rows")
    return states


def draw_gap(ax, variant: VariantView, n_string: int, *, bands: bool = False) -> None:
    """Gaps to the radar leader (m), each up to the host's first collision; d_des / d_min of
    the first host having them; hatched where the first host has no leader in range.
    (``bands``: accepted for the Panel interface; this panel has no state bands.)"""
    if not variant.shown:
        fs.no_data(ax, "host rows")
        return
    first = variant.first
    spans = nan_spans(first.t, first.gap)
    fs.draw_no_leader(ax, spans)  # its legend handle: no_leader_handles
    for h in variant.shown[1:]:
        s = nan_spans(h.t, h.gap)
        if s:
            fs.draw_spans(ax, s, y0=0.0, y1=0.025, zorder=fs.Z_HATCH, facecolors=[fs.host_colour(h.pos, n_string)],
                          edgecolors="none")
    for name, style in (("d_des", fs.D_DES_STYLE), ("d_min", fs.D_MIN_STYLE)):
        h = _first_with(variant.shown, name)
        if h is not None:
            _line(ax, h.t, getattr(h, name), label=f"{name} ({h.vehicle})", zorder=fs.Z_REF, **style)
    for h in variant.shown:  # a gap after the host's collision is no gap (it may pass through)
        gap = np.where(h.t <= collision_time(variant, h.vehicle), h.gap, np.nan)
        _line(ax, h.t, gap, color=fs.host_colour(h.pos, n_string), linewidth=fs.HOST_WIDTH, label=h.label,
                zorder=fs.Z_HOST)


def no_leader_handles(variant: VariantView, n_string: int) -> list:
    """Legend handles of the no-leader marks drawn by :func:`draw_gap`."""
    from matplotlib.patches import Patch

    out = []
    if variant.first is not None and nan_spans(variant.first.t, variant.first.gap):
        out.append(fs.no_leader_handle(f"no leader in radar range ({variant.first.vehicle})"))
    for h in variant.shown[1:]:
        if nan_spans(h.t, h.gap):
            out.append(Patch(facecolor=fs.host_colour(h.pos, n_string), label=f"no leader ({h.vehicle})"))
    return out


def draw_accel(ax, variant: VariantView, n_string: int, *, bands: bool = False) -> None:
    """Accelerations (m/s^2): each host's ``a``; ``a_des`` of the first host having it.
    (``bands``: accepted for the Panel interface; this panel has no state bands.)"""
    if not variant.shown and not variant.leads:
        fs.no_data(ax, "host or lead rows")
        return
    ax.axhline(0.0, color="0.5", linewidth=0.6, zorder=fs.Z_REF)
    h = _first_with(variant.shown, "a_des")
    if h is not None:
        _line(ax, h.t, h.a_des, color=fs.host_colour(h.pos, n_string), label=f"a_des ({h.vehicle})",
                zorder=fs.Z_HOST + 0.1, **fs.A_DES_STYLE)
    _others(ax, variant, "a")
    _host_lines(ax, variant, n_string, "a")


# --------------------------------------------------------------------------- #
# one file per quantity
# --------------------------------------------------------------------------- #


@dataclass(frozen=True)
class Panel:
    name: str  # file stem: speed -> speed.png
    ylabel: str
    draw: Callable  # (ax, variant, n_string, *, bands) -> the states drawn as bands, or None
    what: str  # one line for docs and docstrings
    floor: float | None  # the y-axis reaches down at least to this (None: fit the data)
    clip: float | None  # ... and its margin not below this when the data do not go there


PANELS: tuple[Panel, ...] = (
    Panel("speed", "speed [km/h]", draw_speed,
          "hosts, lead and cut-in (while a host's leader) speeds, speed limit, first host's state bands",
          None, 0.0),
    Panel("gap", "gap [m]", draw_gap,
          "gaps to the radar leader, d_des and d_min, hatched where no leader is in radar range", 0.0, None),
    Panel("accel", "acceleration [m/s²]", draw_accel,
          "accelerations a of hosts, lead and cut-in, the first host's a_des", None, None),
)


def panel(name: str) -> Panel:
    for p in PANELS:
        if p.name == name:
            return p
    raise ValueError(f"unknown panel {name!r}; expected one of {[p.name for p in PANELS]}")


def _legend(ax, extra=()) -> None:
    handles, labels = ax.get_legend_handles_labels()
    seen, hs, ls = set(), [], []
    for h, lab in list(zip(handles, labels)) + [(e, e.get_label()) for e in extra]:
        if lab not in seen:
            seen.add(lab)
            hs.append(h)
            ls.append(lab)
    if hs:
        ax.legend(hs, ls, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False,
                  borderaxespad=0.0)


def panel_figure(view: RunView, p: Panel, title: str):
    """The figure of one panel, one row per variant (axes shared in x and y)."""
    n = max(len(view.variants), 1)
    fig = fs.new_figure(WIDTH_IN, HEIGHT_PER_VARIANT_IN * n + (0.4 if title else 0.0))
    axes = fig.subplots(n, 1, sharex=True, sharey=True, squeeze=False)[:, 0]
    if title:
        fig.suptitle(fs.fit_title(title, WIDTH_IN, 12), fontsize=12)
    n_string = fs.string_length(view)
    states_seen: list[str] = []
    for ax in axes:
        fs.style_axes(ax)
    if not view.variants:
        fs.no_data(axes[0], "data")
    for ax, variant in zip(axes, view.variants):
        drawn = p.draw(ax, variant, n_string)
        for s in drawn or []:
            if s not in states_seen:
                states_seen.append(s)
        fs.draw_events(ax, variant)
        ax.set_title(variant.title, loc="left", fontsize=10)
        if variant.n_hidden:
            ax.set_title(f"{len(variant.shown)} of {len(variant.hosts)} hosts shown", loc="center", fontsize=8)
        fs.stamp_incomplete(ax, variant, view)
        ax.set_ylabel(p.ylabel)
        _legend(ax, no_leader_handles(variant, n_string) if p.name == "gap" else ())
    if states_seen:
        from matplotlib.legend import Legend

        first = next(v for v in view.variants if v.first is not None)
        handles = fs.state_handles(states_seen)
        # a second legend beside the line legend (which stays the axes' legend)
        axes[0].add_artist(Legend(axes[0], handles, [h.get_label() for h in handles],
                                  title=f"state ({first.first.vehicle})", loc="lower left",
                                  bbox_to_anchor=(1.01, 0.0), fontsize=8, title_fontsize=8, frameon=False,
                                  borderaxespad=0.0))
    axes[-1].set_xlabel("time t [s]")
    fs.set_time_limits(axes[0], view)
    fs.fit_y(axes, floor=p.floor, clip=p.clip)
    return fig

"""``summary.png``: the whole run on one page, fit for a paper.

One column per variant; rows: speed, gap, acceleration, and a state timeline (one bar per
shown host, coloured by controller state).  Rows share their y-limits across variants and
all axes share the time axis.  Events (cut-in, cut-in leaving, collision) are dashed
vertical lines through every row, labelled in the speed row; a collision also gets a
cross on the host's speed line.  One legend under the figure lists every drawn line,
the no-leader hatching and the states.

Long strings: the first host, the last and evenly spaced ones between them are shown,
:data:`MAX_HOSTS` in all, and the state row's title says which of how many.
"""

from __future__ import annotations

import math

from cosim.results import figstyle as fs
from cosim.results.figdata import RunView, VariantView, flag_runs, runs
from cosim.results.figures import PANELS, no_leader_handles

MAX_HOSTS = 4  # hosts drawn per variant on the one-page figure
DPI = 150
COLUMN_WIDTH_IN = 4.4
MARGIN_WIDTH_IN = 1.0
ROW_HEIGHTS_IN = {"speed": 2.4, "gap": 2.1, "accel": 1.7}  # the rows of figures.PANELS
STATE_ROW_IN = 0.32  # per shown host
STATE_ROW_BASE_IN = 0.5
TITLE_IN = 0.5
LEGEND_IN = 1.0
FAULT_COLOUR = "#d62728"  # the Fault flag's strip in the state row
TAKEOVER_COLOUR = "0.1"  # the driver's takeover strip
MIN_NAMED_RUN = 0.075  # a state run this fraction of the time axis wide gets its name written in


def _name_runs(ax, state_runs, y: float, span: float) -> None:
    """Write the state's name into the runs wide enough for it (readable in grey print)."""
    for state, t0, t1 in state_runs:
        if t1 - t0 >= MIN_NAMED_RUN * span:
            ax.text((t0 + t1) / 2, y, state.replace("_", " "), transform=ax.get_xaxis_transform(), ha="center",
                    va="center", fontsize=6.5, color="white", clip_on=True)


def _state_row(ax, variant: VariantView, n_string: int, flags: list[str]) -> list[str]:
    """One horizontal bar per shown host, coloured by state, with strips where the Fault flag is
    set and where the driver has taken over; returns the states drawn, adds the strips to `flags`."""
    m = max(len(variant.shown), 1)
    span = variant.t_stop - variant.t_start if math.isfinite(variant.t_stop) else 0.0
    states: list[str] = []
    pad = 0.12 / m
    ticks, labels = [], []
    for i, h in enumerate(variant.shown):
        y1, y0 = 1.0 - i / m - pad, 1.0 - (i + 1) / m + pad
        state_runs = runs(h.t, h.state)
        drawn = fs.draw_state_bands(ax, state_runs, y0=y0, y1=y1, alpha=0.85)
        _name_runs(ax, state_runs, (y0 + y1) / 2, span)
        # the Fault flag (red, top third of the bar) and the driver's takeover (black, bottom third)
        h3 = (y1 - y0) / 3
        for flag, colour, lo, name in ((h.fault, FAULT_COLOUR, y1 - h3, "Fault"),
                                       (h.takeover, TAKEOVER_COLOUR, y0, "driver takeover")):
            spans = flag_runs(h.t, flag)
            if spans:
                fs.draw_spans(ax, spans, y0=lo, y1=lo + h3, facecolors=colour, edgecolors="none", alpha=0.9)
                if name not in flags:
                    flags.append(name)
        if not drawn and len(h.t):
            fs.draw_spans(ax, [(float(h.t[0]), float(h.t[-1]))], y0=y0, y1=y1, facecolors=["0.93"],
                          edgecolors="none")
            ax.text(float(h.t[0]), (y0 + y1) / 2, f"  no controller states ({h.controller or 'SUMO'})",
                    transform=ax.get_xaxis_transform(), va="center", ha="left", fontsize=7, color="0.35")
        states += [s for s in drawn if s not in states]
        ticks.append((y0 + y1) / 2)
        labels.append(h.vehicle)
    ax.set_ylim(0.0, 1.0)
    ax.set_yticks(ticks, labels, fontsize=8)
    for lab, h in zip(ax.get_yticklabels(), variant.shown):
        lab.set_color(fs.host_colour(h.pos, n_string))
    ax.tick_params(axis="y", length=0)
    ax.grid(False)
    return states


def _shown_note(variant: VariantView) -> str:
    if not variant.n_hidden:
        return "controller state"
    return f"controller state: {len(variant.shown)} of {len(variant.hosts)} hosts shown (first, last, evenly spaced)"


def summary_figure(view: RunView, title: str):
    """The one-page figure of a run (see the module doc)."""
    n_v = max(len(view.variants), 1)
    n_state = max((len(v.shown) for v in view.variants), default=1) or 1
    heights = (*(ROW_HEIGHTS_IN[p.name] for p in PANELS), STATE_ROW_BASE_IN + STATE_ROW_IN * n_state)
    width = MARGIN_WIDTH_IN + COLUMN_WIDTH_IN * n_v
    fig = fs.new_figure(width, sum(heights) + TITLE_IN + LEGEND_IN, dpi=DPI)
    axes = fig.subplots(len(PANELS) + 1, n_v, sharex=True, sharey="row", squeeze=False,
                        gridspec_kw={"height_ratios": heights})
    if title:
        fig.suptitle(fs.fit_title(title, width, 11), fontsize=11)
    n_string = fs.string_length(view)
    for ax in axes.flat:
        fs.style_axes(ax)
    if not view.variants:
        fs.no_data(axes[0, 0], "data")

    states: list[str] = []
    flags: list[str] = []  # the Fault / takeover strips drawn, for the legend
    for j, variant in enumerate(view.variants):
        col = axes[:, j]
        for ax, p in zip(col, PANELS):  # speed (without state bands: they get their own row), gap, accel
            p.draw(ax, variant, n_string, bands=False)
        states += [s for s in _state_row(col[-1], variant, n_string, flags) if s not in states]
        for i, ax in enumerate(col):
            fs.draw_events(ax, variant, labels=(i == 0), fontsize=7)
            fs.stamp_incomplete(ax, variant, view, text=(i == 0))
        col[0].set_title(variant.title, loc="left", fontsize=10, fontweight="bold")
        col[-1].set_title(_shown_note(variant), fontsize=7.5, loc="left")
    for i, p in enumerate(PANELS):
        axes[i, 0].set_ylabel(p.ylabel, fontsize=9)
    for ax in axes[-1]:
        ax.set_xlabel("time t [s]", fontsize=9)
    fs.set_time_limits(axes[0, 0], view)
    for i, p in enumerate(PANELS):
        fs.fit_y(axes[i], floor=p.floor, clip=p.clip)

    # one legend for the figure: every drawn line once, the no-leader marks, the states
    handles, labels = [], []
    for ax in axes[:-1].flat:
        for h, lab in zip(*ax.get_legend_handles_labels()):
            if lab not in labels:
                handles.append(h)
                labels.append(lab)
    for variant in view.variants:
        for h in no_leader_handles(variant, n_string):
            if h.get_label() not in labels:
                handles.append(h)
                labels.append(h.get_label())
    for h in fs.state_handles(states, alpha=0.85):
        handles.append(h)
        labels.append(h.get_label())
    from matplotlib.patches import Patch

    for name in flags:
        colour = FAULT_COLOUR if name == "Fault" else TAKEOVER_COLOUR
        handles.append(Patch(facecolor=colour, edgecolor="none", label=name))
        labels.append(name)
    if handles:
        ncol = int(min(len(handles), max(3, math.floor(width / 1.6))))
        fig.legend(handles, labels, loc="outside lower center", ncol=ncol, fontsize=8, frameon=False,
                   columnspacing=1.2, handlelength=2.4)
    return fig

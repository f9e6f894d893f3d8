"""Plots of string studies: space-time diagram, peak deviation along the string, |Gamma(jw)|.

Like cosim.results.plots: matplotlib is imported inside the functions only, figures are
rendered on the Agg canvas (``matplotlib.figure.Figure`` + ``FigureCanvasAgg``, no pyplot),
and files are written atomically (cosim.results.writer.write_bytes_atomic); the format
follows the file suffix (png, pdf, svg).

* :func:`plot_space_time`: position against time, one line per vehicle, coloured by speed.
  Positions are the log's ``x`` (distance driven since insertion) plus a constant per
  vehicle, taken from the chain of gaps at the equilibrium time, so that the lines sit at
  their true spacing (up to the vehicle length, which the log does not hold:
  `vehicle_length`).  On a ring (`ring_length`) positions wrap and the lines break there.
  Of a string of more than MAX_TRAJECTORIES vehicles, every k-th one (and the last) is drawn,
  and the title says so.
* :func:`plot_peak_deviation`: peak absolute speed deviation and peak spacing error against
  string position, for one or more runs (string_metrics dicts).
* :func:`plot_gamma`: |Gamma| against frequency: measured points/curves (gamma_vs_frequency
  dicts) with the analytic continuous-time curve and the exact discrete-time curve of the
  lag-plant CTH loop overlaid (cosim.analysis.transfer).
"""

from __future__ import annotations

import io
import math
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from cosim.results.writer import write_bytes_atomic

KMH = 3.6  # (km/h)/(m/s): the colour bar in km/h, as the speed plots (figstyle.MS_TO_KMH)
DPI = 120
SPEED_CMAP = "turbo_r"  # slow = red, fast = blue: stop-and-go waves stand out
MAX_POINTS_PER_LINE = 4000  # decimation of long runs in the space-time diagram
# vehicles drawn at most in the space-time diagram: of a longer string every k-th one (and the
# last), as a 6-inch axis shows no more lines apart; 1000 drawn took 9 s (ninth session)
MAX_TRAJECTORIES = 100


def _figure(width: float, height: float):
    from matplotlib.backends.backend_agg import FigureCanvasAgg  # noqa: PLC0415
    from matplotlib.figure import Figure  # noqa: PLC0415

    fig = Figure(figsize=(width, height), dpi=DPI)
    FigureCanvasAgg(fig)
    return fig


def _save(fig, path) -> Path:
    path = Path(path)
    fmt = path.suffix.lstrip(".").lower() or "png"
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format=fmt, dpi=DPI)
    write_bytes_atomic(path, buf.getvalue(), tmp_suffix=path.suffix or ".png")
    return path


def string_positions(s, vehicle_length: float = 4.5) -> np.ndarray:
    """Front-bumper positions (m), shape (n_vehicles, n_times), of a StringArrays `s`.

    x_i(t) + c_i, with c_i chosen so that at the first time every gap is logged the positions
    satisfy pos_{i-1} - pos_i = gap_i + vehicle_length; the first vehicle keeps its x."""
    pos = s.x.copy()
    if s.x.shape[0] < 2:
        return pos
    ok = np.isfinite(s.gap[1:]).all(axis=0) & np.isfinite(s.x).all(axis=0)
    if ok.any():
        k = int(np.argmax(ok))
        for i in range(1, s.x.shape[0]):
            target = pos[i - 1, k] - s.gap[i, k] - vehicle_length
            pos[i] = s.x[i] + (target - s.x[i, k])
    return pos


def plot_space_time(df, path, *, variant: str | None = None, title: str = "", vehicle_length: float = 4.5,
                    ring_length: float | None = None, speed_range: tuple[float, float] | None = None) -> Path:
    """Space-time diagram of the string of one variant (see the module doc)."""
    from matplotlib.collections import LineCollection  # noqa: PLC0415

    from cosim.analysis.string_stability import string_arrays  # noqa: PLC0415

    s = string_arrays(df, variant)
    pos = string_positions(s, vehicle_length)
    if ring_length is not None:
        if not (math.isfinite(ring_length) and ring_length > 0):
            raise ValueError(f"ring_length = {ring_length!r} must be > 0 m")
        pos = np.mod(pos, ring_length)
    lo, hi = speed_range if speed_range else (np.nanmin(s.v), np.nanmax(s.v))
    if not hi > lo:
        hi = lo + 1.0
    fig = _figure(10.0, 6.0)
    ax = fig.subplots()
    stride = max(1, int(math.ceil(s.t.size / MAX_POINTS_PER_LINE)))
    t = s.t[::stride]
    n = pos.shape[0]
    every = max(1, int(math.ceil(n / MAX_TRAJECTORIES)))
    drawn = list(range(0, n, every))
    if drawn and drawn[-1] != n - 1:
        drawn.append(n - 1)
    coll = None
    for i in drawn:
        p, v = pos[i, ::stride], s.v[i, ::stride]
        seg = np.stack([np.column_stack([t[:-1], p[:-1]]), np.column_stack([t[1:], p[1:]])], axis=1)
        keep = np.isfinite(seg).all(axis=(1, 2))
        if ring_length is not None:
            keep &= np.abs(np.diff(p)) < 0.5 * ring_length  # no segment across the wrap
        coll = LineCollection(seg[keep], array=KMH * 0.5 * (v[:-1] + v[1:])[keep], cmap=SPEED_CMAP, linewidths=1.2)
        coll.set_clim(KMH * lo, KMH * hi)
        ax.add_collection(coll)
    ax.set_xlim(s.t[0], s.t[-1])
    fin = pos[np.isfinite(pos)]
    if fin.size:
        pad = 0.02 * max(np.ptp(fin), 1.0)
        ax.set_ylim(fin.min() - pad, fin.max() + pad)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("position on the ring [m]" if ring_length else "position [m]")
    ax.grid(True, linewidth=0.5, alpha=0.5)
    if coll is not None:
        cb = fig.colorbar(coll, ax=ax)
        cb.set_label("speed [km/h]")
    if every == 1:
        ax.set_title(title or f"space-time diagram ({len(s.vehicles)} vehicles)")
    else:  # a caller's title too says that not every vehicle is drawn
        ax.set_title(f"{title or 'space-time diagram'} ({len(s.vehicles)} vehicles, one in {every} drawn)")
    return _save(fig, path)


def plot_peak_deviation(runs: Mapping[str, Mapping], path, *, title: str = "") -> Path:
    """Peak speed deviation and peak spacing error against string position, one line per run.

    `runs` maps a label to a string_metrics dict.  Position 0 is the first vehicle of the
    string (the lead when there is one)."""
    fig = _figure(8.0, 6.0)
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    for label, m in runs.items():
        pv = np.array([np.nan if x is None else x for x in m["per_vehicle"]["peak_speed_dev"]], float)
        pe = np.array([np.nan if x is None else x for x in m["per_vehicle"]["peak_spacing_err"]], float)
        idx = np.arange(pv.size) - (1 if m.get("has_lead") else 0)
        verdict = {True: " (stable)", False: " (unstable)"}.get(m.get("string_stable"), "")
        ax1.plot(idx, pv, marker="o", label=f"{label}{verdict}")
        ax2.plot(idx, pe, marker="o", label=label)
    ax1.set_ylabel("peak |v - v_eq| [m/s]")
    ax2.set_ylabel("peak |spacing error| [m]")
    ax2.set_xlabel("string position (-1: lead)")
    from matplotlib.ticker import MaxNLocator  # noqa: PLC0415

    ax2.xaxis.set_major_locator(MaxNLocator(integer=True))  # positions are whole numbers
    for ax in (ax1, ax2):
        ax.grid(True, linewidth=0.5, alpha=0.5)
    ax1.legend(fontsize=8, frameon=False)
    ax1.set_title(title or "peak deviation along the string")
    return _save(fig, path)


def plot_gamma(path, estimates: Mapping[str, Mapping | Sequence[Mapping]] = (), *, h: float | None = None,
               tau: float = 0.5, lam: float = 0.1, dt: float | None = 0.1, step_method: str = "ballistic",
               f_range: tuple[float, float] = (0.005, 1.0), title: str = "") -> Path:
    """|Gamma| against frequency (Hz, log axis).

    `estimates` maps a label to one gamma_vs_frequency dict or a list of them (e.g. one sinusoid
    run per frequency): sinusoid results are drawn as markers (one per pair), spectral ones as
    thin lines (one per pair).  With `h` given, the analytic curves of the lag-plant CTH law
    (tau, lam) are overlaid: the continuous-time |Gamma(jw)| and, with `dt`, the exact
    discrete-time |Gamma_d(exp(j w dt))| of the sampled loop (up to the Nyquist frequency)."""
    from cosim.analysis import transfer  # noqa: PLC0415

    fig = _figure(9.0, 5.5)
    ax = fig.subplots()
    f = np.geomspace(f_range[0], f_range[1], 800)
    if h is not None:
        ax.plot(f, np.abs(transfer.cth_continuous(2 * np.pi * f, h, tau, lam)), color="k", lw=1.5,
                label=f"continuous CTH, h={h:g} s, tau={tau:g} s, lam={lam:g}")
        if dt is not None:
            fd = f[f < 0.5 / dt]
            ax.plot(fd, np.abs(transfer.cth_discrete(2 * np.pi * fd, h, tau, lam, dt, step_method)), color="C3",
                    lw=1.5, ls="--", label=f"exact sampled loop, dt={dt:g} s")
    for k, (label, est) in enumerate(dict(estimates).items()):
        items = [est] if isinstance(est, Mapping) else list(est)
        colour = f"C{k % 10}"
        first = True
        for e in items:
            g = np.array([[np.nan if x is None else x for x in row] for row in e["gamma"]], float)
            fe = np.asarray(e["f"], float)
            if e.get("method") == "sinusoid":
                ax.plot(np.repeat(fe, g.shape[0]), g.ravel(), ls="none", marker="o", ms=4, color=colour,
                        alpha=0.7, label=label if first else None)
            else:
                for row in g:
                    ax.plot(fe, row, lw=0.8, color=colour, alpha=0.6, label=label if first else None)
                    first = False
            first = False
    ax.axhline(1.0, color="0.5", lw=0.8)
    ax.set_xscale("log")
    ax.set_xlim(*f_range)
    ax.set_xlabel("frequency [Hz]")
    ax.set_ylabel("|Gamma| = |V_i / V_(i-1)|")
    ax.grid(True, which="both", linewidth=0.5, alpha=0.4)
    ax.legend(fontsize=8, frameon=False)
    ax.set_title(title or "string stability: |Gamma(jw)|")
    return _save(fig, path)

"""Paper-ready figures of a run: the public entry points.

* :func:`plot_speed`, :func:`plot_gap`, :func:`plot_accel` -- one quantity, one row of
  axes per variant (``speed.png``, ``gap.png``, ``accel.png``; :mod:`cosim.results.figures`);
* :func:`plot_summary` -- the one-page figure ``summary.png`` (:mod:`cosim.results.onepage`);
* :func:`plot_all` -- all of them;
* :func:`plot_run` -- every plot a run draws: plot_all, and what its summary holds (the
  string plots ``peak_deviation.png`` and ``space_time_<variant>.png``, the ring's
  ``space_time_ring_<variant>.png``, real traffic's ``comparison.png``); ``cosim run`` and
  ``cosim plot`` both call it.

What is shown is decided in :mod:`cosim.results.figdata` from the tidy log (columns of
:mod:`cosim.layout` only) and, optionally, the run's summary dict (collisions,
per-variant completeness, duration).  Drawing rules (Agg canvas, no pyplot, nothing at
import time, atomic writes, colours) are in :mod:`cosim.results.figstyle`.

Every PNG records in its text chunks whether the run completed: ``cosim.complete`` is
``"true"`` or ``"false"``; an incomplete run adds ``cosim.incomplete_at`` (the earliest
last logged ``t`` of an incomplete variant, s, one decimal) and
``cosim.incomplete_variants`` (comma-separated), and each incomplete variant's axes show
"incomplete at t = ... s".
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import pandas as pd

from cosim.results.figdata import RunView, run_view
from cosim.results.figstyle import STATE_COLOURS, UNKNOWN_STATE_COLOUR, save, state_colour

__all__ = [
    "FILES", "STATE_COLOURS", "UNKNOWN_STATE_COLOUR", "plot_accel", "plot_all", "plot_gap", "plot_run",
    "plot_speed", "plot_summary", "state_colour",
]

# The files plot_all writes, in order.
FILES: tuple[str, ...] = ("speed.png", "gap.png", "accel.png", "summary.png")


PANEL_MAX_HOSTS = 10  # hosts drawn per variant on speed/gap/accel.png (first, last, evenly spaced)


def _write_panel(view: RunView, name: str, path: Path, title: str) -> Path:
    from cosim.results.figures import panel, panel_figure

    view = view.with_max_hosts(PANEL_MAX_HOSTS)
    return save(panel_figure(view, panel(name), title), path, view.metadata(), title)


def _write_summary(view: RunView, path: Path, title: str) -> Path:
    from cosim.results.onepage import MAX_HOSTS, summary_figure

    view = view.with_max_hosts(MAX_HOSTS)
    return save(summary_figure(view, title), path, view.metadata(), title)


def _plot_panel(name: str, df: pd.DataFrame, path: Path, title: str, summary: Mapping | None) -> Path:
    return _write_panel(run_view(df, summary), name, path, title)


def plot_speed(df: pd.DataFrame, path: Path, title: str, summary: Mapping | None = None) -> Path:
    """Speed over time (km/h), one row per variant: hosts, the lead, a cut-in while it is a
    host's leader (dashed, above the hosts), the first host's speed limit and its
    controller states as background bands."""
    return _plot_panel("speed", df, path, title, summary)


def plot_gap(df: pd.DataFrame, path: Path, title: str, summary: Mapping | None = None) -> Path:
    """Gap to the radar leader (m), one row per variant, with the first host's ``d_des`` and
    ``d_min`` (when it has them) and hatching where it has no leader in radar range."""
    return _plot_panel("gap", df, path, title, summary)


def plot_accel(df: pd.DataFrame, path: Path, title: str, summary: Mapping | None = None) -> Path:
    """Acceleration ``a`` (m/s^2), one row per variant, with the first host's ``a_des``."""
    return _plot_panel("accel", df, path, title, summary)


def plot_summary(df: pd.DataFrame, path: Path, title: str, summary: Mapping | None = None) -> Path:
    """The one-page figure: speed, gap, acceleration and state rows, one column per variant."""
    return _write_summary(run_view(df, summary), path, title)


def plot_all(out_dir: Path, df: pd.DataFrame, title: str, summary: Mapping | None = None) -> list[Path]:
    """Write :data:`FILES` into ``out_dir`` (each atomically) and return their paths.

    ``summary`` is the run's summary dict (as in ``summary.json``), optional: with it the
    figures also mark collisions, know which variants stopped early, and grey the part of
    an interrupted run that never ran."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    view = run_view(df, summary)  # read the log once for all figures
    paths = [_write_panel(view, name, out_dir / f"{name}.png", title) for name in ("speed", "gap", "accel")]
    return paths + [_write_summary(view, out_dir / "summary.png", title)]


def plot_run(out_dir: Path, df: pd.DataFrame, title: str, summary: Mapping | None = None, *,
             traffic: bool = False) -> list[Path]:
    """Every plot of a run (what ``cosim run`` draws and ``cosim plot`` redraws): :func:`plot_all`,
    then from the summary the ring's space-time plots (variants with a ``ring`` entry) or else the
    string plots (variants with a ``string`` entry), and with ``traffic`` (the scenario has route
    files: real traffic) ``comparison.png`` of the summary's ``comparison`` table.  Without a
    summary, plot_all's four only."""
    paths = plot_all(out_dir, df, title, summary=summary)
    if not isinstance(summary, Mapping):
        return paths
    variants = summary.get("variants") or {}
    if any(isinstance(v, Mapping) and v.get("ring") for v in variants.values()):
        from cosim.results.ring_summary import ring_plots

        paths += ring_plots(Path(out_dir), df, summary)
    else:
        from cosim.results.string_summary import string_plots

        paths += string_plots(Path(out_dir), df, summary)
    if traffic and summary.get("comparison"):
        from cosim.results.comparison import plot_comparison

        p = plot_comparison(summary["comparison"], Path(out_dir) / "comparison.png", summary.get("scenario", ""))
        paths += [p] if p is not None else []
    return paths

"""Plot readability (a new user's review): titles that fit, host colours that differ, one label
for a run of collisions, rows after a collision drawn as not physical, no string plot or verdict
for one host, space-time colour bars in km/h like the other speed plots."""

from __future__ import annotations

import itertools
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.colors import to_rgb

from cosim.results import figstyle as fs
from cosim.results.figdata import COLLISION

ONE_HOST = """
[scenario]
name = "one"
description = "one host behind a braking lead"
network = "motorway"
duration = 8.0
seed = 1

[hosts]
count = {count}
plant = "lag"
speed = 20.0
set_speed = 25.0

[lead]
speed = 20.0
[[lead.profile]]
at = 2.0
speed = 15.0
accel = 2.0

[variants.edacc]
controller = "edacc"
"""


def test_long_titles_are_wrapped_to_the_figure_width():
    title = "cacc_comparison: 8 lag-plant hosts, h = 0.5 s, lead brakes 25 -> 16 m/s: CACC (V2V 0.1 s / 50% loss)"
    chars = int(0.9 * 4.0 * 72 / (0.6 * 11))
    lines = fs.fit_title(title, 4.0, 11).split("\n")
    assert len(lines) > 1 and all(len(x) <= chars for x in lines) and " ".join(lines) == title
    assert fs.fit_title("paper_fig5", 4.0, 11) == "paper_fig5"


def test_host_colours_are_distinct_enough_for_the_panels():
    from cosim.results.plots import PANEL_MAX_HOSTS

    assert len(fs.HOST_COLOURS) >= PANEL_MAX_HOSTS
    dist = min(np.linalg.norm(np.subtract(to_rgb(a), to_rgb(b))) for a, b in itertools.combinations(fs.HOST_COLOURS, 2))
    assert dist > 0.2, dist  # the old set had two magentas 0.1 apart (host1 and host7 of 8)
    assert len({fs.host_colour(i, 8) for i in range(8)}) == 8


def test_collisions_close_together_share_one_label():
    evs = [(27.2, "collision host3/host2", COLLISION), (27.4, "collision host4/host3", COLLISION),
           (28.0, "cut_in", "cut_in"), (29.1, "collision host5/host4", COLLISION), (80.0, "collision host1/host0", COLLISION)]
    out = fs._cluster_collisions(evs, 6.0)
    assert [e for e in out if e[1]] == [(27.2, "3 collisions from host3/host2", COLLISION), (28.0, "cut_in", "cut_in"),
                                        (80.0, "collision host1/host0", COLLISION)]
    assert sorted(e[0] for e in out) == [e[0] for e in evs]  # every collision keeps its line


def test_after_a_collision_the_host_lines_are_marked(tmp_path):
    from cosim.results.figdata import run_view
    from cosim.results.figures import AFTER_COLLISION_LABEL, draw_speed
    from matplotlib.figure import Figure

    t = np.round(np.arange(0, 10, 0.5), 3)
    rows = []
    for i, h in enumerate(("host0", "host1")):
        for k in t:
            rows.append(dict(variant="v", t=k, vehicle=h, role="host", string_pos=i, state="Trail", v=20.0 - i,
                             gap=10.0 - k if i else 20.0, a=0.0))
    df = pd.DataFrame(rows)
    from cosim.layout import COLUMNS

    for c in COLUMNS:  # the other log columns, empty
        if c.name not in df:
            df[c.name] = np.nan if c.kind == "float" else None
    summary = {"variants": {"v": {"complete": True, "collisions": {"list": [{"t": 5.0, "collider": "host1",
                                                                            "victim": "host0"}]}}}}
    view = run_view(df, summary)
    ax = Figure().subplots()
    draw_speed(ax, view.variants[0], 2, bands=False)
    labels = [ln.get_label() for ln in ax.get_lines()]
    assert labels.count(AFTER_COLLISION_LABEL) == 1
    dotted = [ln for ln in ax.get_lines() if ln.get_linestyle() == ":" and len(ln.get_xdata())]
    assert len(dotted) == 2  # both parties of the collision: host1 and host0
    assert all(np.nanmin(np.where(np.isfinite(ln.get_ydata()), ln.get_xdata(), np.nan)) >= 5.0 for ln in dotted)


def _run(tmp_path, count: int) -> Path:
    f = tmp_path / f"s{count}.toml"
    f.write_text(ONE_HOST.format(count=count))
    out = tmp_path / f"o{count}"
    p = subprocess.run([sys.executable, "-m", "cosim", "run", str(f), "--out", str(out), "--quiet"],
                       capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    return out


def test_one_host_has_no_string_verdict_nor_string_plots(tmp_path):
    out = _run(tmp_path, 1)
    st = json.loads((out / "summary.json").read_text())["variants"]["edacc"]["string"]
    assert st["string_stable"] is None and st["string_stable_linf"] is None
    assert "at least 2 hosts" in st["why_null"]["string_stable"]
    assert not (out / "peak_deviation.png").exists() and not list(out.glob("space_time_*.png"))


def test_space_time_colour_bar_in_km_h(tmp_path, monkeypatch):
    from cosim.results import string_plots

    out = _run(tmp_path, 3)
    df = pd.read_parquet(out / "log.parquet")
    figs = []
    monkeypatch.setattr(string_plots, "_save", lambda fig, path: figs.append(fig) or Path(path))
    string_plots.plot_space_time(df, tmp_path / "st.png", variant="edacc")
    [fig] = figs
    bar = [ax for ax in fig.axes if ax.get_ylabel().startswith("speed")]
    assert [ax.get_ylabel() for ax in bar] == ["speed [km/h]"]
    v = df.loc[df["role"] != "traffic", "v"]
    lo, hi = bar[0].get_ylim()
    assert abs(lo - 3.6 * v.min()) < 0.5 and abs(hi - 3.6 * v.max()) < 0.5  # km/h, not m/s


def test_a_long_string_draws_one_vehicle_in_k_and_says_so(tmp_path, monkeypatch):
    """250 vehicles: every third one and the last are drawn (MAX_TRAJECTORIES = 100), and the
    title says how many the string has and that one in three is drawn."""
    from cosim.harness import Piecewise, run_string
    from cosim.results import string_plots

    df = run_string(lead=Piecewise(20.0), n_hosts=249, duration=3.0, plant="lag")  # the lead and 249 hosts
    figs = []
    monkeypatch.setattr(string_plots, "_save", lambda fig, path: figs.append(fig) or Path(path))
    string_plots.plot_space_time(df, tmp_path / "st.png")
    [fig] = figs
    ax = fig.axes[0]
    assert len(ax.collections) == len(range(0, 250, 3)) == 84  # positions 0, 3, ..., 249 (the last)
    assert ax.get_title() == "space-time diagram (250 vehicles, one in 3 drawn)"
    string_plots.plot_space_time(df, tmp_path / "st.png", title="run / v: space-time diagram")
    assert figs[-1].axes[0].get_title() == "run / v: space-time diagram (250 vehicles, one in 3 drawn)"
    figs.clear()
    string_plots.plot_space_time(df[df.string_pos < 99], tmp_path / "short.png")  # the lead and 99 hosts: all
    assert len(figs[0].axes[0].collections) == 100 and "drawn" not in figs[0].axes[0].get_title()

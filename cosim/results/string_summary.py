"""The string-stability entry of a variant's summary (summary.json: variants.NAME.string).

    entry = variant_string(sc, part / "log.parquet")

Computed in the variant's worker after its run, from only the columns the metrics need (read
from the variant's part log; a string is a few vehicles, so these columns are small), with
:func:`cosim.analysis.string_stability.string_metrics`.  The columns go straight from arrow to
the metrics' StringArrays, without pandas: importing pandas cost each worker about 0.25 CPU-s
(0.5 s of wall time under load), the largest part of a Fig. 5 worker's fixed cost
(benchmarks/README.md).  None when the log holds no string
(fewer than two vehicles in it).

**Window** (recorded under ``window`` and ``window_rule``): from one step before the lead's
first speed change (:func:`cosim.scenario.model.lead_onset`) to the end of the run, so that the
start-up of hosts that start in Standby (their 0.6 s coast) is left out whenever the lead's
disturbance comes later; the whole run when the lead never changes (or there is none).
Deviations are taken about the state at the first logged time (the equilibrium the scenario
starts in).  Every pair is judged, the lead's included (cosim's hosts follow a scripted lead
with the same law as each other) -- except when the lead beacons over V2V (`v2v.lead`) to a
first host that uses it (a `cacc` block): then
the first host feeds the lag-free lead's acceleration forward, its pair's Gamma differs by
construction (cosim.analysis.transfer.cacc_discrete, predecessor="lead"), and only the pairs
of the platoon's members are judged (Ploeg et al. 2014; ``judged_pairs`` = "followers").

**|Gamma| estimate** (``gamma``), for a sinusoidal lead: the amplitude ratio of the fundamental
at the lead's frequency per pair (:func:`cosim.analysis.string_stability.gamma_vs_frequency`),
over the last whole periods of the second half of the sinusoid's time (the first half lets
the transient of its start settle).  ``gamma.median`` over the trusted pairs is the run's
estimate of |Gamma(j 2 pi f)|; for a chirp, the ratio of spectra within (f0, f1) and its peak.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path

from .arrow_numpy import labels, numeric, parquet_with_labels

COLUMNS = ("variant", "t", "vehicle", "role", "string_pos", "leader", "v", "a", "gap", "d_des")
# a string needs at least two hosts: with one host behind a lead (Fig. 5) the verdict and the string
# plots are left out (summary: string_stable null, why_null says so)
MIN_STRING_HOSTS = 2
MIN_SETTLE = 10.0  # s: the sinusoid's estimate starts at least this long after its start




def _unique(x):
    """The sorted distinct values of `x` (which holds no NaN), as ``np.unique(x)`` gives them, without
    its check for a masked array: numpy 2's np.unique asks ``np.ma.is_masked``, which imports numpy.ma
    (0.01 s of every worker, which needs it for nothing else)."""
    import numpy as np

    s = np.sort(x)
    if s.size < 2:
        return s
    return s[np.concatenate(([True], s[1:] != s[:-1]))]


def _median(x) -> float:
    """``float(np.median(x))`` of a non-empty array without NaN, without np.median's masked-array check
    (which imports numpy.ma; see `_unique`): the middle value, or the mean of the two middle ones."""
    import numpy as np

    s = np.sort(x)
    k = s.size // 2
    return float(s[k]) if s.size % 2 else float((s[k - 1] + s[k]) / 2.0)


def _read(path: Path):
    """(StringArrays of the part log's string, the log's last time) without pandas; None without a
    string.  The same arrays as cosim.analysis.string_stability.string_arrays of the log's
    DataFrame (tests/test_string_analysis.py): members are the vehicles with string_pos >= 0 in
    the order of their smallest string_pos (ties: first seen), behind the lead when there is one
    (role lead; of several, the one the first member follows most often); one row per vehicle
    and time, else ValueError."""
    import numpy as np

    from ..analysis.string_stability import StringArrays

    pf, have = parquet_with_labels(path, ("variant", "vehicle", "role", "leader"))
    tb = pf.read(columns=[c for c in COLUMNS if c in have])
    if tb.num_rows == 0:
        return None
    vcode, vwords = labels(tb, "vehicle")
    if len(vwords) < 2:
        return None
    if "variant" in have and len(set(labels(tb, "variant")[1])) > 1:
        raise ValueError("the log holds more than one variant")
    t_all = numeric(tb, "t")
    pos = numeric(tb, "string_pos")
    member = pos >= 0
    if not member.any():
        raise ValueError("the log has no vehicle with string_pos >= 0 (no string)")
    # members by their smallest string_pos, ties in order of first appearance (dictionary order)
    mcodes = _unique(vcode[member])
    smallest = np.array([pos[member & (vcode == c)].min() for c in mcodes])
    vehicles = [int(c) for c in mcodes[np.argsort(smallest, kind="stable")]]
    rcode, rwords = labels(tb, "role")
    lead_codes = _unique(vcode[rcode == rwords.index("lead")]) if "lead" in rwords else np.empty(0, int)
    lead = None
    if lead_codes.size == 1:
        lead = int(lead_codes[0])
    elif lead_codes.size > 1 and "leader" in have:
        lcode, lwords = labels(tb, "leader")
        names = [vwords[c] for c in lead_codes]
        seen = [lwords[c] for c in lcode[member & (vcode == vehicles[0])] if lwords[c] in names]
        if seen:
            counts = {w: seen.count(w) for w in set(seen)}
            best = max(counts.values())
            lead = vwords.index(min(w for w, k in counts.items() if k == best))  # pandas' mode(): the smallest
    if lead is not None:
        vehicles = [lead] + vehicles
    row_of = np.full(len(vwords), -1)
    row_of[vehicles] = np.arange(len(vehicles))
    r = row_of[vcode]
    keep = r >= 0
    t = _unique(t_all[keep])
    col = np.searchsorted(t, t_all[keep])
    cell = r[keep] * t.size + col
    if _unique(cell).size != cell.size:
        raise ValueError("the log has more than one row per vehicle and time in one variant")

    def grid(name: str):
        g = np.full((len(vehicles), t.size), np.nan)
        if name in tb.column_names:
            g.reshape(-1)[cell] = numeric(tb, name)[keep]
        return g

    dts = np.diff(t)
    dt = _median(dts) if dts.size else math.nan
    s = StringArrays(tuple(vwords[c] for c in vehicles), lead is not None, t, grid("v"), grid("a"), grid("x"),
                     grid("gap"), grid("d_des"), dt)
    return s, float(t_all.max())


def string_window(sc) -> tuple[float | None, str]:
    """(t_from, rule) of the string metrics' window (see the module doc)."""
    from ..scenario.model import lead_onset

    t = lead_onset(sc)
    if t is None:
        return None, "the whole run (the lead's speed never changes)"
    return max(t - sc.step, 0.0), "from one step before the lead's first speed change to the end of the run"


def gamma_estimate(df, sc, t_end: float | None = None) -> dict | None:
    """The |Gamma| estimate for a sinusoidal or chirp lead (None for other inputs).  `df`: a tidy
    log, or the StringArrays of one variant with the log's last time `t_end`."""
    import numpy as np

    from ..analysis.string_stability import gamma_vs_frequency
    from ..profiles import Chirp, Sinusoid

    prof = sc.lead.profile if sc.lead else None
    t_end = float(df["t"].max()) if t_end is None else float(t_end)
    if isinstance(prof, Sinusoid):
        f = prof.frequency
        settle = max((t_end - prof.start) / 2.0, MIN_SETTLE)
        periods = math.floor((t_end - prof.start - settle) * f + 1e-9)
        if periods < 1:
            return None
        t_to = t_end
        t_from = t_to - periods / f
        g = gamma_vs_frequency(df, frequency=f, t_from=t_from, t_to=t_to)
        r = [p[0] for p in g["gamma"]]
        ok = [x for x, tr in zip(r, g["trusted"]) if tr and x is not None]
        g.update({"frequency": f, "periods": periods, "median": float(np.median(ok)) if ok else None,
                  "max": max(ok) if ok else None, "min": min(ok) if ok else None,
                  "rule": "amplitude ratio of the fundamental, last whole periods of the second half"})
        return g
    if isinstance(prof, Chirp):
        g = gamma_vs_frequency(df, t_from=max(prof.start - sc.step, 0.0), band=(min(prof.f0, prof.f1),
                                                                                 max(prof.f0, prof.f1)))
        if not g["f"]:
            return None
        med = np.median(np.array(g["gamma"], float), axis=0)
        k = int(np.nanargmax(med))
        return {"method": "spectral", "peak": float(med[k]), "f_peak": float(g["f"][k]), "bins": len(g["f"]),
                "band": [prof.f0, prof.f1], "window": g["window"],
                "rule": "median over pairs of the ratio of spectra, its peak within the band"}
    return None


def variant_string(sc, part: Path, variant: str | None = None) -> dict | None:
    """variants.NAME.string of the summary, from the part log at `part` of `variant` (None: any of
    the scenario's variants decides whether the lead beacons over V2V); None without a string."""
    from ..analysis.string_stability import string_metrics
    from ..kinds import V2V_CONTROLLERS

    part = Path(part)
    if not part.is_file():
        return None
    try:
        got = _read(part)
    except ValueError:  # no string (no string_pos >= 0), two rows of one vehicle and time
        return None
    if got is None:
        return None
    s, t_end = got
    t_from, rule = string_window(sc)
    v2v_lead = any(getattr(v, "lead_v2v", False) and v.blocks[0].controller in V2V_CONTROLLERS
                   for v in sc.variants if variant is None or v.name == variant)
    try:
        out = string_metrics(s, t_from=t_from, include_lead_pair=not v2v_lead)
    except ValueError:  # too few logged times in the window
        return None
    out["window_rule"] = rule
    n_hosts = len(out.get("vehicles", ())) - (1 if out.get("has_lead") else 0)
    if n_hosts < MIN_STRING_HOSTS:  # one host behind a lead is no string: no verdict to claim
        why = f"{n_hosts} host(s): string stability needs a string of at least {MIN_STRING_HOSTS} hosts"
        out.update({"string_stable": None, "string_stable_linf": None,
                    "why_null": {"string_stable": why, "string_stable_linf": why}})
        return out
    try:
        g = gamma_estimate(s, sc, t_end)
    except ValueError:
        g = None
    if g is not None:
        out["gamma"] = g
    return out


def string_hosts(entry: Mapping) -> int:
    """The hosts of a summary's `string` entry (its vehicles but the lead)."""
    return len(entry.get("vehicles", ())) - (1 if entry.get("has_lead") else 0)


def string_plots(out_dir: Path, df, summary: dict) -> list[Path]:
    """With string metrics in the summary: peak_deviation.png (every variant with a string of at
    least MIN_STRING_HOSTS hosts) and space_time_<variant>.png per such variant
    (cosim.results.string_plots).  One host behind a lead (Fig. 5) gets neither."""
    from .string_plots import plot_peak_deviation, plot_space_time

    runs = {name: v["string"] for name, v in summary.get("variants", {}).items()
            if v.get("string") and string_hosts(v["string"]) >= MIN_STRING_HOSTS}
    if not runs:
        return []
    out = [plot_peak_deviation(runs, Path(out_dir) / "peak_deviation.png",
                               title=f"{summary.get('scenario', '')}: peak deviation along the string")]
    for name in runs:
        out.append(plot_space_time(df, Path(out_dir) / f"space_time_{name}.png", variant=name,
                                   title=f"{summary.get('scenario', '')} / {name}: space-time diagram"))
    return out

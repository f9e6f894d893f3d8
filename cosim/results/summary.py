"""Summary metrics of a tidy log (see :mod:`cosim.layout`).

All returned values are JSON-safe: plain ``float`` / ``int`` / ``str`` /
``None``, never numpy types; a metric that does not exist (no rows with a
leader, never closing in on the leader, ...) or is not finite is ``None``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import pandas as pd

from cosim.results.writer import json_safe

# Controller modes in display order (cosim.layout documents the `state` column).
STATES: tuple[str, ...] = ("OFF", "Standby", "Cruise", "Trail", "Brake", "Speed_Limit", "Flat")


def _num(x) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def _finite(values: np.ndarray) -> np.ndarray:
    return values[np.isfinite(values)]


def _floats(g: pd.DataFrame, name: str) -> np.ndarray:
    return g[name].to_numpy(dtype=np.float64, na_value=np.nan)


def _strings(g: pd.DataFrame, name: str) -> np.ndarray:
    return g[name].fillna("").astype(str).to_numpy(dtype=object)


def _state_order(states: Sequence[str]) -> list[str]:
    known = [s for s in STATES if s in states]
    return known + sorted(s for s in states if s not in STATES)


def _one_host(g: pd.DataFrame, dt: float) -> dict:
    gap = _floats(g, "gap")
    v = _floats(g, "v")
    v_lead = _floats(g, "v_leader")
    a = _finite(_floats(g, "a"))
    jerk = _finite(_floats(g, "jerk"))
    has_leader = (_strings(g, "leader") != "") & np.isfinite(gap)

    closing = v - v_lead
    approaching = has_leader & np.isfinite(closing) & (closing > 0)
    # a negative gap (overlap) counts as 0 s to collision
    ttc = np.maximum(gap[approaching], 0.0) / closing[approaching]

    states = pd.Series(_strings(g, "state"))
    counts = states[states != ""].value_counts(sort=False)
    time_in_state = {s: float(int(counts[s]) * dt) for s in _state_order(list(counts.index))}

    controller = next((c for c in _strings(g, "controller") if c), "")
    pos = pd.to_numeric(g["string_pos"], errors="coerce").dropna()
    return {
        "string_pos": int(pos.iloc[0]) if len(pos) else -1,
        "controller": controller,
        "min_gap": _num(gap[has_leader].min()) if has_leader.any() else None,
        "min_ttc": _num(ttc.min()) if ttc.size else None,
        "max_accel": _num(a.max()) if a.size else None,
        "min_accel": _num(a.min()) if a.size else None,
        "max_abs_jerk": _num(np.abs(jerk).max()) if jerk.size else None,
        "rms_accel": _num(np.sqrt(np.mean(a * a))) if a.size else None,
        "time_in_state": time_in_state,
    }


def host_metrics(df: pd.DataFrame, dt: float) -> dict[str, dict]:
    """Per-host metrics of ONE variant of a log.

    Returns ``{vehicle_id: metrics}`` for every vehicle with ``role == "host"``,
    ordered by ``string_pos``.  ``dt`` is the time between two logged rows of
    a vehicle (s).  Each ``metrics`` dict has:

    * ``string_pos`` (int), ``controller`` (str, first non-empty value);
    * ``min_gap`` (m): minimum ``gap`` over the rows with a leader;
    * ``min_ttc`` (s): minimum of ``gap / (v - v_leader)`` over the rows with a
      leader and ``v > v_leader`` (a negative gap counts as 0); ``None`` when
      the host never closes in on a leader (infinite TTC);
    * ``max_accel``, ``min_accel``, ``rms_accel`` (m/s^2) of column ``a``,
      ``max_abs_jerk`` (m/s^3) of column ``jerk`` (non-finite rows ignored);
    * ``time_in_state``: ``{state: rows * dt}`` (s), in the order of
      :data:`STATES`, unknown states after them alphabetically, empty states
      not counted.

    Raises ``ValueError`` if ``df`` holds more than one variant or ``dt`` is
    not positive."""
    dt = float(dt)
    if not (math.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be positive, got {dt}")
    if "variant" in df.columns:
        variants = df["variant"].dropna().unique()
        if len(variants) > 1:
            raise ValueError(f"host_metrics expects one variant, got {sorted(map(str, variants))}")
    hosts = df[df["role"] == "host"]
    if hosts.empty:
        return {}
    metrics = {str(vid): _one_host(g, dt) for vid, g in hosts.groupby("vehicle", sort=False)}
    order = sorted(metrics, key=lambda vid: (metrics[vid]["string_pos"] < 0, metrics[vid]["string_pos"]))
    return {vid: metrics[vid] for vid in order}


def variant_summary(df_variant: pd.DataFrame, dt: float, collisions: list[dict], teleports: int,
                    overrides: int) -> dict:
    """The summary of one variant::

        {"collisions": {"count": n, "list": collisions},
         "teleports": int, "overrides": int,
         "hosts": host_metrics(df_variant, dt)}

    ``collisions`` is copied through :func:`cosim.results.writer.json_safe`
    (numpy values -> Python, inf/nan -> None)."""
    coll = json_safe(list(collisions))
    return {
        "collisions": {"count": len(coll), "list": coll},
        "teleports": int(teleports),
        "overrides": int(overrides),
        "hosts": host_metrics(df_variant, dt),
    }

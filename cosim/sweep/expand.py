"""From a sweep to its runs: combine the values, apply them to the base scenario, validate every run.

    runs = build_runs(load_sweep("SWEEP.toml"))     # raises SweepProblems listing every bad run

The values go into the base scenario's TOML document, by dotted key, *before* validation, so every
run is validated by the scenario's own rules (:func:`cosim.scenario.model.from_dict`): a value out
of range, a key the scenario does not know, a network the zones do not fit.  Setting a key also
removes its other unit spelling from the same table (setting `lead.speed` drops `lead.speed_kmh`,
and the other way round), so a parameter may be given in either unit whatever the base file uses.
Tables on the way are created when missing; array elements (`profile[0]`) must exist.

Order: the grid of the parameters (and zip groups) in declaration order, the last one fastest, and
the replications innermost.  The replication r of a point runs with seed = base seed + r.
"""

from __future__ import annotations

import copy
import itertools
import re
import tomllib
from dataclasses import dataclass
from typing import Any

from ..scenario.check import check_scenario
from ..scenario.model import Scenario, from_dict, resolved_toml
from ..scenario.schema import ScenarioError
from .dataset import format_value, run_id
from .spec import MAX_RUNS, Scalar, Sweep

MAX_PROBLEM_LINES = 20  # problems listed in full; the rest are counted


@dataclass(frozen=True)
class Point:
    """One combination of values, before the scenario is built."""

    index: int
    assignments: tuple[tuple[str, tuple, Scalar], ...]  # (key, segments, value) in application order
    values: tuple[tuple[str, Scalar], ...]  # (name, value) in partition order

    @property
    def run_id(self) -> str:
        return run_id(self.values)


@dataclass(frozen=True)
class Run:
    index: int
    run_id: str  # partition path below runs/
    values: tuple[tuple[str, Scalar], ...]  # (name, value) in partition order
    scenario: Scenario
    resolved: str  # the fully resolved scenario (written as the run's _scenario.toml)


class KeyPathError(ValueError):
    pass


class SweepProblems(ValueError):
    """Runs that do not validate: one line each, `FILE: run I (ID): KEY: PROBLEM`."""

    def __init__(self, lines: list[str], total: int):
        self.lines, self.total = lines, total
        more = [f"... and {total - len(lines)} more problems"] if total > len(lines) else []
        super().__init__("\n".join(lines + more))


def base_document(sw: Sweep) -> dict[str, Any]:
    try:
        text = sw.base.read_text(encoding="utf-8")
    except OSError as e:
        raise ScenarioError(sw.base, "", f"cannot read: {e.strerror or e}") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError(sw.base, "", f"not valid TOML: {e}") from None


def base_seed(sw: Sweep, doc: dict[str, Any]) -> int | None:
    """The replications' base seed: the sweep's, else the base scenario's scenario.seed (else its default)."""
    if sw.replications is None:
        return None
    if sw.replications.seed is not None:
        return sw.replications.seed
    from ..scenario.model import SCHEMA

    seed = doc.get("scenario", {}).get("seed", SCHEMA["scenario"].sub["seed"].default)
    return seed if isinstance(seed, int) and not isinstance(seed, bool) else SCHEMA["scenario"].sub["seed"].default


def points(sw: Sweep, seed0: int | None) -> list[Point]:
    """Every combination, in run order (see the module doc)."""
    axes: list[list[tuple[tuple[int, Scalar], ...]]] = []
    grouped: dict[str, int] = {}
    for i, p in enumerate(sw.params):
        column = [((i, v),) for v in p.values]
        if p.group is None:
            axes.append(column)
        elif p.group not in grouped:
            grouped[p.group] = len(axes)
            axes.append(column)
        else:
            a = grouped[p.group]
            axes[a] = [old + new for old, new in zip(axes[a], column)]
    reps = sw.replications
    n = 1
    for a in axes:
        n *= len(a)
    n *= reps.count if reps else 1
    if n > MAX_RUNS:
        raise ScenarioError(sw.path, "param", f"the sweep has {n} runs; at most {MAX_RUNS}")
    out = []
    for combo in itertools.product(*axes):
        chosen = sorted(itertools.chain.from_iterable(combo))  # declaration order
        assign = tuple((sw.params[i].key, sw.params[i].segments, v) for i, v in chosen)
        vals = tuple((sw.params[i].name, v) for i, v in chosen)
        for r in range(reps.count if reps else 1):
            if reps:
                seed = seed0 + r
                a2, v2 = assign + ((reps.key, reps.segments, seed),), vals + ((reps.name, seed),)
            else:
                a2, v2 = assign, vals
            out.append(Point(len(out), a2, v2))
    return out


def _set(table: dict, name: str, value: Any) -> None:
    table[name] = value
    other = name[:-4] if name.endswith("_kmh") else f"{name}_kmh"
    table.pop(other, None)


def apply(doc: dict[str, Any], segments: tuple, value: Any) -> None:
    """Set the dotted key `segments` of doc to value (in place); KeyPathError says what is in the way."""
    targets: list[tuple[Any, str]] = [(doc, "")]
    for depth, (name, idx) in enumerate(segments):
        last = depth == len(segments) - 1
        nxt = []
        for t, where in targets:
            if not isinstance(t, dict):
                raise KeyPathError(f"{where} is not a table")
            names = list(t) if name == "*" else [name]
            if not names:
                raise KeyPathError(f"`*` matches nothing: {where or 'the scenario'} is empty")
            for n in names:
                path = f"{where}.{n}" if where else n
                if idx is None:
                    if last:
                        _set(t, n, value)
                    else:
                        nxt.append((t.setdefault(n, {}), path))
                    continue
                arr = t.get(n)
                if not isinstance(arr, list):
                    raise KeyPathError(f"{path} is not an array of tables in the base scenario")
                if idx != "*" and int(idx) >= len(arr):
                    raise KeyPathError(f"{path}[{idx}]: the base scenario's array has {len(arr)} element(s)")
                for j in (range(len(arr)) if idx == "*" else [int(idx)]):
                    if last:
                        arr[j] = value
                    else:
                        nxt.append((arr[j], f"{path}[{j}]"))
        targets = nxt


def build_runs(sw: Sweep, doc: dict[str, Any] | None = None) -> list[Run]:
    """Every run of the sweep, validated; raises SweepProblems (one line per bad run) if any is bad."""
    doc = base_document(sw) if doc is None else doc
    pts = points(sw, base_seed(sw, doc))
    runs: list[Run] = []
    failures: list[tuple[Point, str, str, str]] = []  # (point, run id, key, problem)
    seen: dict[str, int] = {}

    def problem(p: Point, rid: str, key: str, what: str) -> None:
        failures.append((p, rid, key, what))

    for p in pts:
        try:
            rid = p.run_id
        except ValueError as e:
            problem(p, ", ".join(f"{n}={v!r}" for n, v in p.values), "", str(e))
            continue
        if rid in seen:
            problem(p, rid, "", f"the same folder as run {seen[rid]}: two values format alike")
            continue
        seen[rid] = p.index
        d = copy.deepcopy(doc)
        try:
            for key, segs, v in p.assignments:
                try:
                    apply(d, segs, v)
                except KeyPathError as e:
                    raise ScenarioError(sw.base, key, str(e)) from None
            sc = check_scenario(from_dict(d, sw.base), sw.base)
            resolved = resolved_toml(sc)
        except ScenarioError as e:
            problem(p, rid, e.key, e.problem)
            continue
        runs.append(Run(p.index, rid, p.values, sc, resolved))
    if failures:
        lines = problem_lines(sw, failures, len(pts))
        raise SweepProblems(lines[:MAX_PROBLEM_LINES], len(lines))
    return runs


def _key_pattern(key: str) -> re.Pattern:
    """A parameter key as a pattern of the concrete keys it sets: `*` one table key, `[*]` any index."""
    pat = re.escape(key).replace(r"\[\*\]", r"\[\d+\]").replace(r"\*", r"[^.\[\]]+")
    return re.compile(pat)


def problem_lines(sw: Sweep, failures: list[tuple[Point, str, str, str]], n_points: int) -> list[str]:
    """One line per bad run, `FILE: run I (ID): KEY: PROBLEM`; but a problem that every run has alike
    (the same key and text: a typo in a parameter's key, a bad base scenario) is said once, naming
    the parameter when the key is one a parameter sets: `FILE: param[N].key: 'KEY': PROBLEM`."""
    counts: dict[tuple[str, str], int] = {}
    for _, _, key, what in failures:
        counts[(key, what)] = counts.get((key, what), 0) + 1
    common = [kw for kw, n in counts.items() if n == n_points and n_points > 1]
    lines = []
    for key, what in common:
        i = next((i for i, prm in enumerate(sw.params) if key and _key_pattern(prm.key).fullmatch(key)), None)
        if i is not None:
            lines.append(f"{sw.path}: param[{i}].key: {sw.params[i].key!r}: {what}")
        else:
            lines.append(f"{sw.path}: every run ({n_points}): {key + ': ' if key else ''}{what}")
    lines += [f"{sw.path}: run {p.index} ({rid}): {key + ': ' if key else ''}{what}"
              for p, rid, key, what in failures if (key, what) not in common]
    return lines


def describe(sw: Sweep, runs: list[Run]) -> str:
    """The dry-run listing: every run, its parameters and its folder."""
    names = list(sw.names)
    head = [f"sweep {sw.name}: {len(runs)} run(s) of {sw.base}"]
    if sw.params:
        axes = []
        for p in sw.params:
            axes.append(f"{p.name} ({p.key}{', group ' + p.group if p.group else ''}): {len(p.values)} value(s)")
        head += [f"  {a}" for a in axes]
    if sw.replications:
        r = sw.replications
        head.append(f"  {r.name} ({r.key}): {r.count} replication(s)")
    cells = [["run", *names, "folder"]] + [[str(r.index), *[format_value(v) for _, v in r.values],
                                             f"runs/{r.run_id}"] for r in runs]
    widths = [max(len(row[c]) for row in cells) for c in range(len(cells[0]))]
    body = ["  ".join(c.ljust(w) for c, w in zip(row, widths)).rstrip() for row in cells]
    return "\n".join(head + [""] + body)

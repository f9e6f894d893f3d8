"""A small declarative validator for scenario TOML: typed keys, defaults, unknown keys rejected.

Errors are `ScenarioError(file, key, problem)`; the CLI prints them as one line
`error: FILE: KEY: PROBLEM` and exits with code 2.  Implausible but legal values give a
`ScenarioWarning(file, key, message)` instead, collected on the validator and carried by the
loaded scenario (`Scenario.warnings`); the CLI prints them as `warning: FILE: KEY: PROBLEM`.

Every number must be finite.  A message quotes at most a short excerpt of the offending value
(`excerpt`), and an error is always one line: control characters are escaped and the text
is cut to a bounded length, so that a 50 MB value can never be echoed.

Speeds may be given in SI (`speed`, m/s) or at the edge in km/h (`speed_kmh`), never
both; the loaded scenario holds SI only, and the resolved scenario written next to the
results uses the SI keys.  A speed in m/s above PLAUSIBLE_SPEED gives a warning that names
the `_kmh` form (it was probably meant in km/h).
"""

from __future__ import annotations

import difflib
import math
import reprlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

EXCERPT = 60  # characters: the longest quote of a value in a message
_MAX_KEY = 200  # characters of a key in a message
_MAX_PROBLEM = 1000  # characters of a problem in a message (allowed-key lists fit)

# m/s: the maxSpeed of cosim's SUMO vehicle types (cosim/sumo/additional.py, checked by
# tests/test_warnings.py).  SUMO refuses to insert a car faster than that; any speed above it
# given in m/s was probably meant in km/h (70 m/s = 252 km/h).
PLAUSIBLE_SPEED = 70.0
MAX_SPEED = 300.0  # m/s (1080 km/h): no road vehicle goes faster; a larger speed is an error


MAX_INT = 2**53  # the largest integer a float holds exactly; no count, index or seed comes near it


def plain(x: Any) -> str:
    """A number as a reader writes it: 500 (not 500.0), 0.1, nan, inf, an integer of 401 digits
    as its first digits (never a Python repr such as np.float64(nan))."""
    if isinstance(x, bool):
        return "true" if x else "false"
    if isinstance(x, int):
        return str(x) if abs(x) < 10**EXCERPT else f"an integer of about {_digits(x)} digits"
    try:
        f = float(x)
    except (TypeError, ValueError, OverflowError):
        return excerpt(x)
    s = f"{f:g}"
    return s if not math.isfinite(f) or float(s) == f else repr(f)


def _digits(v: int) -> int:
    """Decimal digits of an integer, without converting a huge one to a string (4300-digit limit)."""
    return max(1, math.floor(abs(v).bit_length() * math.log10(2)) + 1)


def excerpt(v: Any, limit: int = EXCERPT) -> str:
    """A short repr of `v`: at most `limit` characters, '...' where it was cut."""
    if isinstance(v, str) and len(v) > limit:
        v = v[: limit + 1]  # never repr a huge string whole
    r = reprlib.Repr()
    r.maxstring, r.maxother, r.maxlist, r.maxdict, r.maxlevel = limit, limit, 6, 4, 2
    s = r.repr(v)
    return s if len(s) <= limit else s[: limit - 3] + "..."


def one_line(text: str, limit: int) -> str:
    """`text` with control characters escaped, cut to `limit` characters."""
    if len(text) > 4 * limit:
        text = text[: 4 * limit]
    out = "".join(c if c.isprintable() else repr(c)[1:-1] for c in text)
    return out if len(out) <= limit else out[: limit - 3] + "..."


class ScenarioError(ValueError):
    def __init__(self, file: str | Path, key: str, problem: str):
        self.file = one_line(str(file), 4096)
        self.key = one_line(key, _MAX_KEY)
        self.problem = one_line(problem, _MAX_PROBLEM)
        super().__init__(f"{self.file}: {self.key}: {self.problem}" if self.key else f"{self.file}: {self.problem}")


@dataclass(frozen=True)
class ScenarioWarning:
    """An implausible value: the scenario runs, but the user is told (stderr, summary.json)."""

    file: str
    key: str
    message: str

    def __str__(self) -> str:
        return f"{self.file}: {self.key}: {self.message}"

    def as_dict(self) -> dict[str, str]:
        return {"key": self.key, "message": self.message}


@dataclass(frozen=True)
class Key:
    kind: str  # "float" | "int" | "bool" | "str" | "list[str]" | "speed" | "table" | "tables" | "dict"
    default: Any = None  # None with required=False means "absent"
    required: bool = False
    doc: str = ""
    check: Callable[[Any], str | None] | None = None  # returns a problem or None
    choices: tuple = ()
    sub: dict[str, "Key"] | None = None  # for table / tables
    unit: str = ""


def positive(x) -> str | None:
    return None if x > 0 else "must be > 0"


def non_negative(x) -> str | None:
    return None if x >= 0 else "must be >= 0"


def int_range(lo: int, hi: int) -> Callable[[Any], str | None]:
    def check(x) -> str | None:
        return None if lo <= x <= hi else f"must be between {lo} and {hi}"
    return check


def _type_name(v: Any) -> str:
    return type(v).__name__


def allowed_keys(schema: dict[str, Key]) -> list[str]:
    """The keys a table takes, the `_kmh` form of every speed key included."""
    out = []
    for name, key in schema.items():
        out.append(name)
        if key.kind == "speed":
            out.append(f"{name}_kmh")
    return out


def did_you_mean(word: str, candidates: list[str]) -> str:
    """' (did you mean 'x'?)' or ' (did you mean 'x' or 'y'?)': the candidates that hold `word` as a
    whole part between underscores (headway -> time_headway), else the closest by difflib; or ''."""
    if not isinstance(word, str):
        return ""
    w = word[:EXCERPT].lower()
    lowered = {c.lower(): c for c in candidates}
    parts = [c for lc, c in lowered.items() if w and w != lc and w in lc.split("_")]
    close = parts[:2] or [lowered[c] for c in difflib.get_close_matches(w, list(lowered), n=1, cutoff=0.6)]
    if not close:
        return ""
    return f" (did you mean {' or '.join(map(repr, sorted(close)))}?)"


@dataclass
class Validator:
    file: Path
    warnings: list[ScenarioWarning] = field(default_factory=list)

    def fail(self, key: str, problem: str):
        raise ScenarioError(self.file, key, problem)

    def warn(self, key: str, message: str) -> None:
        w = ScenarioWarning(str(self.file), key, message)
        if w not in self.warnings:
            self.warnings.append(w)

    def table(self, data: Any, schema: dict[str, Key], where: str) -> dict[str, Any]:
        if not isinstance(data, dict):
            self.fail(where, f"must be a table, got {_type_name(data)} {excerpt(data)}")
        known = set(schema)
        # speed keys: `name` in m/s or `name_kmh`
        for k in data:
            base = k[:-4] if k.endswith("_kmh") else k
            if k not in known and not (k.endswith("_kmh") and base in known and schema[base].kind == "speed"):
                allowed = allowed_keys(schema)
                self.fail(_join(where, key_excerpt(k)),
                          f"unknown key{did_you_mean(k, allowed)}; allowed: {', '.join(sorted(allowed))}")
        out: dict[str, Any] = {}
        for name, key in schema.items():
            path = _join(where, name)
            if key.kind == "speed":
                has_si, has_kmh = name in data, f"{name}_kmh" in data
                if has_si and has_kmh:
                    self.fail(path, f"give either {name} (m/s) or {name}_kmh, not both")
                if has_kmh:
                    v = out[name] = self.value(data[f"{name}_kmh"], key, f"{path}_kmh") / 3.6
                    if v > MAX_SPEED:
                        self.fail(f"{path}_kmh", f"{v * 3.6:g} km/h is faster than any road vehicle (at most "
                                                 f"{MAX_SPEED * 3.6:g} km/h)")
                    continue
                if has_si:
                    v = out[name] = self.value(data[name], key, path)
                    if v > MAX_SPEED:
                        self.fail(path, f"{v:g} m/s is faster than any road vehicle (at most {MAX_SPEED:g} m/s); "
                                        f"did you mean {name}_kmh = {v:g}?")
                    if v > PLAUSIBLE_SPEED:
                        self.warn(path, f"{v:g} m/s is {v * 3.6:g} km/h, faster than any car on a road; "
                                        f"did you mean {name}_kmh = {v:g}?")
                    continue
            if name not in data:
                if key.required:
                    alt = f" (or {name}_kmh)" if key.kind == "speed" else ""
                    self.fail(path, f"is required{alt}")
                out[name] = key.default
                continue
            out[name] = self.value(data[name], key, path)
        return out

    def value(self, v: Any, key: Key, path: str) -> Any:
        kind = key.kind
        if kind in ("float", "speed"):
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                self.fail(path, f"must be a number, got {_type_name(v)} {excerpt(v)}")
            try:
                v = float(v)
            except OverflowError:  # an integer literal beyond 1.8e308, e.g. 1 followed by 400 zeros
                self.fail(path, f"must be a finite number, got {plain(v)} (beyond the largest float, 1.8e308)")
            if not math.isfinite(v):
                self.fail(path, f"must be a finite number, got {plain(v)}")
        elif kind == "int":
            if isinstance(v, bool) or not isinstance(v, int):
                self.fail(path, f"must be an integer, got {_type_name(v)} {excerpt(v)}")
            if abs(v) > MAX_INT:
                self.fail(path, f"{plain(v)} is too large an integer (at most 2**53 = {MAX_INT})")
        elif kind == "bool":
            if not isinstance(v, bool):
                self.fail(path, f"must be true or false, got {_type_name(v)} {excerpt(v)}")
        elif kind == "str":
            if not isinstance(v, str):
                self.fail(path, f"must be a string, got {_type_name(v)} {excerpt(v)}")
        elif kind == "list[str]":
            if not isinstance(v, list):
                self.fail(path, f"must be a list of strings, got {_type_name(v)} {excerpt(v)}")
            for i, x in enumerate(v):
                if not isinstance(x, str):
                    self.fail(f"{path}[{i}]", f"must be a string, got {_type_name(x)} {excerpt(x)}")
        elif kind == "table":
            return self.table(v, key.sub or {}, path)
        elif kind == "tables":
            if not isinstance(v, list):
                self.fail(path, f"must be an array of tables ([[{path}]]), got {_type_name(v)}")
            return [self.table(x, key.sub or {}, f"{path}[{i}]") for i, x in enumerate(v)]
        elif kind == "dict":
            if not isinstance(v, dict):
                self.fail(path, f"must be a table, got {_type_name(v)} {excerpt(v)}")
        if key.choices and v not in key.choices:
            self.fail(path, f"must be one of {', '.join(map(repr, key.choices))}, got {excerpt(v)}"
                            f"{did_you_mean(v, list(key.choices))}")
        if key.check is not None and kind in ("float", "speed", "int"):
            problem = key.check(v)
            if problem:
                self.fail(path, f"{problem}, got {plain(v)}")
        return v


def key_excerpt(k: str) -> str:
    """A key as it may appear in a message: cut to about 40 characters."""
    return k if len(k) <= 40 else k[:37] + "..."


def _join(where: str, name: str) -> str:
    return f"{where}.{name}" if where else name


def key_table(walks: list[tuple[dict[str, Key], str]], *, kinds: dict[str, str], unit: bool = True,
              choices: bool = True) -> str:
    """A markdown table of declared keys (docs generated from the declarations): one row per key,
    walking each (schema, prefix) in turn into sub-tables; `kinds` renames key kinds for readers."""
    head = ["key", "type"] + (["unit"] if unit else []) + ["default", "meaning"]
    rows = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]

    def default_of(k: Key) -> str:
        if k.required:
            return "required"
        if k.default is None or k.default == [] or k.default == {} or k.sub:
            return ""
        if isinstance(k.default, bool):
            return f"`{str(k.default).lower()}`"
        if isinstance(k.default, str):
            return f'`"{k.default}"`'
        return f"`{k.default}`"

    def walk(schema: dict[str, Key], prefix: str) -> None:
        for name, k in schema.items():
            path = f"{prefix}{name}"
            kind = kinds.get(k.kind, k.kind)
            if choices and k.choices:
                kind += ": " + ", ".join(f"`{c}`" for c in k.choices)
            cells = [f"`{path}`", kind] + ([k.unit] if unit else []) + [default_of(k), k.doc]
            rows.append("| " + " | ".join(cells) + " |")
            if k.sub:
                walk(k.sub, f"{path}{'[].' if k.kind == 'tables' else '.'}")

    for schema, prefix in walks:
        walk(schema, prefix)
    return "\n".join(rows)

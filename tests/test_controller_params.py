"""ControllerParams and CACCParams refuse a value of the wrong type with a keyed ValueError (issue 9:
`CACCParams(kd="0.7")` raised a bare TypeError from a range comparison), and the scenario loader
reports such a value as `error: FILE: KEY: ...` with exit 2."""

from __future__ import annotations

import dataclasses
import subprocess
import sys

import numpy as np
import pytest

from cosim.control.cacc import CACCParams
from cosim.control.params import ControllerParams


def _typed_fields(cls):
    """(field name, kind) of every bool / number / string field, kind from the annotation."""
    out = []
    for f in dataclasses.fields(cls):
        ann = str(f.type)
        kind = "bool" if "bool" in ann else "number" if ("float" in ann or "int" in ann) else "str"
        out.append((f.name, kind))
    return out


BAD = {"number": ["0.7", True, float("inf"), float("nan"), [1.0]], "bool": ["yes", 1, None], "str": [3, None]}
EXPECTED = {"number": "a number", "bool": "true or false", "str": "a string"}
CASES = [(cls, name, kind, bad) for cls in (ControllerParams, CACCParams) for name, kind in _typed_fields(cls)
         for bad in BAD[kind]]


@pytest.mark.parametrize("cls, name, kind, bad", CASES, ids=[f"{c.__name__}.{n}={b!r}" for c, n, _, b in CASES])
def test_a_value_of_the_wrong_type_is_a_keyed_value_error(cls, name, kind, bad):
    default = getattr(cls(), name)
    if bad is None and default is None:
        pytest.skip("None is this field's own value")
    with pytest.raises(ValueError) as e:
        cls(**{name: bad})
    msg = str(e.value)
    assert f" {name} = " in msg and "\n" not in msg, msg
    if isinstance(bad, float) and not np.isfinite(bad):
        assert msg.endswith("expected a finite number"), msg
    else:
        assert msg.endswith(f"expected {EXPECTED[kind]}"), msg


def test_numbers_of_any_real_type_are_accepted():
    # ints and numpy scalars are numbers; the ranges are still checked after the types
    assert ControllerParams(dwell=1, kp=np.float64(0.5)).kp == 0.5
    assert CACCParams(kd=np.int64(1)).kd == 1
    with pytest.raises(ValueError, match=r"^CACCParams: kd = -1.0 is out of range$"):
        CACCParams(kd=-1.0)


def test_a_huge_value_is_quoted_as_an_excerpt():
    with pytest.raises(ValueError) as e:
        CACCParams(kd="7" * 10_000)
    assert len(str(e.value)) < 120


SCENARIO = """[scenario]
name = "t"
duration = 10.0
[hosts]
speed = 20.0
set_speed = 25.0
block = [{{count = 1, controller = "edacc"}}, {{count = 1, controller = "cacc"}}]
[lead]
speed = 20.0
[variants.a]
{line}
"""


@pytest.mark.parametrize("line, key", [
    ('by_controller = {cacc = {cacc = {kd = "0.7"}}}', "variants.a.by_controller.cacc.cacc.kd"),
    ('params = {kp = "0.7"}', "variants.a.params.kp"),
    ('params = {time_headway = "fast"}', "variants.a.params.time_headway"),
])
@pytest.mark.parametrize("command", ["validate", "run"])
def test_the_loader_names_file_and_key_of_a_value_that_is_no_number(tmp_path, line, key, command):
    f = tmp_path / "s.toml"
    f.write_text(SCENARIO.format(line=line), encoding="utf-8")
    out = tmp_path / "out"
    args = [sys.executable, "-m", "cosim", command, str(f)] + (["--out", str(out)] if command == "run" else [])
    p = subprocess.run(args, capture_output=True, text=True, cwd=tmp_path)
    assert p.returncode == 2, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in p.stderr, p.stderr
    assert lines[0].startswith(f"error: {f}: {key}: "), lines[0]
    assert "number" in lines[0], lines[0]
    assert not out.exists()  # nothing written

"""End-to-end runs of the real `cosim` CLI with the real libsumo, on short scenarios."""

import json
import os
import re
import signal
import subprocess
import sys
import time

import numpy as np
import pandas as pd
import pytest

from cosim.layout import COLUMN_NAMES

pytestmark = pytest.mark.sumo

SHORT = """
[scenario]
name = "short"
description = "e2e"
network = "motorway"
duration = {duration}
seed = 7

[hosts]
count = 2
speed_kmh = 50
set_speed_kmh = 60

[lead]
speed_kmh = 50
gap = 30.0
[[lead.profile]]
at = 5.0
speed_kmh = 30
accel = 1.5

{extra}

[variants.edacc]
controller = "edacc"

[variants.sumo-acc]
controller = "sumo-acc"
"""


def cosim(*args, cwd=None, timeout=600):
    return subprocess.run([sys.executable, "-m", "cosim", *map(str, args)], capture_output=True, text=True,
                          cwd=cwd, timeout=timeout)


def scenario(tmp_path, duration=30.0, extra=""):
    f = tmp_path / "short.toml"
    f.write_text(SHORT.format(duration=duration, extra=extra))
    return f


@pytest.mark.parametrize("cmd", [[], ["run"], ["plot"], ["validate"], ["networks"]])
def test_help(cmd):
    p = cosim(*cmd, "--help")
    assert p.returncode == 0 and "usage" in p.stdout


def test_networks_lists_all():
    p = cosim("networks")
    assert p.returncode == 0
    for name in ("motorway", "onramp", "A10KW"):
        assert name in p.stdout
    assert "ODbL" in p.stdout


def test_run_writes_the_results_contract(tmp_path):
    f = scenario(tmp_path)
    out = tmp_path / "res"
    p = cosim("run", f, "--out", out, "--format", "both")
    assert p.returncode == 0, p.stderr
    assert "%" in p.stderr  # progress on stderr
    for name in ("log.parquet", "log.csv", "summary.json", "scenario.toml", "speed.png", "gap.png"):
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    assert not list(out.glob(".parts-*")) and not list(out.glob(".*.tmp"))
    df = pd.read_parquet(out / "log.parquet")
    assert list(df.columns) == list(COLUMN_NAMES)
    assert set(df.variant) == {"edacc", "sumo-acc"}
    assert set(df.role) == {"host", "lead"}
    n_steps = 300
    assert len(df) == 2 * n_steps * 3  # 2 variants x 300 steps x (2 hosts + lead)
    h = df[(df.role == "host") & (df.variant == "edacc")]
    assert set(h.string_pos) == {0, 1}
    assert set(h.state) <= {"Standby", "Cruise", "Trail", "Brake"}
    assert h.throttle.between(0, 1).all() and (h.gear >= 1).all()
    # host 1 follows host 0: the radar sees it, and the true gap is positive
    h1 = h[h.string_pos == 1]
    assert (h1.leader == "host0").all() and (h1.gap > 0).all()
    lead = df[df.role == "lead"]
    assert lead.state.eq("").all() and lead.a_des.isna().all() and lead.throttle.isna().all()
    assert np.isclose(df.v_limit.dropna(), 120 / 3.6, atol=1e-5).all()
    csv = pd.read_csv(out / "log.csv")
    assert len(csv) == len(df)
    s = json.loads((out / "summary.json").read_text())
    assert s["complete"] is True and s["seed"] == 7 and s["step"] == 0.1 and s["sumo_version"].startswith("1.28")
    for v in ("edacc", "sumo-acc"):
        hosts = s["variants"][v]["hosts"]
        assert set(hosts) == {"host0", "host1"}
        assert s["variants"][v]["collisions"]["count"] == 0
        for key in ("min_gap", "min_ttc", "max_accel", "min_accel", "max_abs_jerk", "rms_accel", "time_in_state"):
            assert key in hosts["host0"]
    resolved = (out / "scenario.toml").read_text()
    assert "set_speed = 16.666" in resolved and "kp = " in resolved
    # the resolved scenario runs as it is
    p2 = cosim("validate", out / "scenario.toml")
    assert p2.returncode == 0, p2.stderr
    # cosim plot redraws
    (out / "speed.png").unlink()
    p3 = cosim("plot", out)
    assert p3.returncode == 0 and (out / "speed.png").is_file()


def test_variant_selection_quiet_csv(tmp_path):
    f = scenario(tmp_path, duration=6.0)
    out = tmp_path / "o"
    p = cosim("run", f, "--out", out, "--variant", "edacc", "--format", "csv", "--quiet", "--no-plot")
    assert p.returncode == 0, p.stderr
    assert p.stderr == "" and p.stdout == ""
    assert (out / "log.csv").is_file() and not (out / "log.parquet").exists() and not (out / "speed.png").exists()
    df = pd.read_csv(out / "log.csv")
    assert set(df.variant) == {"edacc"}


def test_default_output_folder(tmp_path):
    f = scenario(tmp_path, duration=6.0)
    p = cosim("run", f, "--quiet", "--no-plot", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    assert (tmp_path / "results" / "short" / "log.parquet").is_file()


def test_unsafe_insertion_is_reported(tmp_path):
    # a gap SUMO cannot insert the cosim-driven hosts at is refused before anything starts (exit 2,
    # validate and run alike: cosim.scenario.check.insertion_gap); a gap that only SUMO's own ACC
    # model refuses (5 m, above its minGap) fails each such variant at the start: exit 1, not 2 (the
    # scenario file is valid), each with its error in summary.json, and no rows
    f = scenario(tmp_path, duration=6.0).read_text()
    g = tmp_path / "bad.toml"
    g.write_text(f.replace("count = 2", "count = 2\ngap = 0.0"))
    for cmd in (("run", g, "--out", tmp_path / "o0", "--quiet"), ("validate", g)):
        p = cosim(*cmd)
        assert p.returncode == 2 and "Traceback" not in p.stderr, p.stderr
        assert p.stderr.count("\n") == 1 and p.stderr.startswith(f"error: {g}: hosts.gap: 0 m is too small"), p.stderr
    assert not (tmp_path / "o0").exists()
    g.write_text(f.replace("count = 2", "count = 2\ngap = 5.0").replace('controller = "edacc"', 'controller = "sumo-acc"'))
    p = cosim("run", g, "--out", tmp_path / "o", "--quiet")
    assert p.returncode == 1 and "pending" in p.stderr and "Traceback" not in p.stderr
    assert p.stderr.count("\n") == 1 and p.stderr.startswith("error: variants edacc, sumo-acc failed")
    s = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert s["failed"] == ["edacc", "sumo-acc"] and s["complete"] is False
    assert all("pending" in s["variants"][v]["error"] for v in s["failed"])
    assert len(pd.read_parquet(tmp_path / "o" / "log.parquet")) == 0


def test_a_failed_variant_keeps_the_others(tmp_path):
    # at a 5 m gap SUMO's own ACC model refuses to insert host1; the edacc variant runs
    f = scenario(tmp_path, duration=6.0).read_text().replace("count = 2", "count = 2\ngap = 5.0")
    g = tmp_path / "close.toml"
    g.write_text(f)
    p = cosim("run", g, "--out", tmp_path / "o", "--quiet")
    assert p.returncode == 1, p.stderr
    assert p.stderr.count("\n") == 1 and "Traceback" not in p.stderr
    assert p.stderr.startswith("error: variant sumo-acc failed: SUMO could not insert") and str(g) not in p.stderr
    s = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert s["failed"] == ["sumo-acc"] and s["complete"] is False
    assert s["variants"]["edacc"]["complete"] is True and set(s["variants"]["edacc"]["hosts"]) == {"host0", "host1"}
    df = pd.read_parquet(tmp_path / "o" / "log.parquet")
    assert set(df.variant) == {"edacc"} and len(df) == 60 * 3


def test_ctrl_c_leaves_readable_incomplete_results(tmp_path):
    f = scenario(tmp_path, duration=3000.0).read_text().replace("network = \"motorway\"", "network = \"motorway\"\nlog_every = 1")
    g = tmp_path / "long.toml"
    g.write_text(f.replace("at = 5.0\nspeed_kmh = 30", "at = 600.0\nspeed_kmh = 0"))  # the lead stops within 12 km
    out = tmp_path / "o"
    proc = subprocess.Popen([sys.executable, "-m", "cosim", "run", str(g), "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    # wait until both variants are stepping (progress lines on stderr), then press Ctrl-C
    deadline = time.time() + 120
    seen = ""
    while time.time() < deadline:
        line = proc.stderr.readline()
        seen += line
        if re.search(r"\b[1-9]\d*%", line):  # a variant past 0 % (the lines may skip 1 % and 2 %)
            break
    time.sleep(1.0)
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, seen + err
    assert "incomplete" in err
    s = json.loads((out / "summary.json").read_text())
    assert s["complete"] is False
    df = pd.read_parquet(out / "log.parquet")
    assert len(df) > 0 and df.t.max() < 3000.0

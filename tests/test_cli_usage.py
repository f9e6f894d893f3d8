"""The command line's usage edges a new user meets: `--gui` without a display, shipped sweeps by
name, the help texts.  Real subprocesses of `python -m cosim` where the behaviour is the CLI's."""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import pytest

from cosim.cli import gui_problem

ENV = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])}


def cosim(*args, env=None, cwd=None, timeout=300):
    return subprocess.run([sys.executable, "-m", "cosim", *map(str, args)], capture_output=True, text=True,
                          env=env, cwd=cwd, timeout=timeout)


def test_gui_without_display_is_one_line_exit_2_nothing_written(tmp_path):
    env = {**os.environ, "DISPLAY": ""}
    out = tmp_path / "o"
    p = cosim("run", "paper_fig5", "--gui", "--variant", "edacc", "--out", out, env=env)
    assert p.returncode == 2, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and "--gui" in lines[0] and "DISPLAY" in lines[0]
    assert p.stdout == "" and not out.exists()


def test_gui_problem_names_each_missing_piece(tmp_path):
    home = tmp_path / "sumo"
    assert "sumo-gui is not in" in gui_problem({"DISPLAY": ":0"}, "linux", home)
    (home / "bin").mkdir(parents=True)
    (home / "bin" / "sumo-gui").write_text("")
    assert gui_problem({"DISPLAY": ":0"}, "linux", home) is None
    assert "DISPLAY is not set" in gui_problem({}, "linux", home)
    assert "DISPLAY is not set" in gui_problem({"DISPLAY": ""}, "darwin", home)
    (home / "bin" / "sumo-gui.exe").write_text("")
    assert gui_problem({}, "win32", home) is None  # no X display on Windows


def test_shipped_sweeps_by_name_and_listed(tmp_path):
    from cosim.resources import data_dir, shipped_sweeps

    sweeps = shipped_sweeps()
    on_disk = {p.stem for p in (data_dir("scenarios") / "sweeps").glob("*.toml") if "[sweep]" in p.read_text()}
    assert set(sweeps) == on_disk and "headway_lag" in sweeps and "headway_lag_base" not in sweeps
    p = cosim("sweep", "headway_lag", "--dry-run", cwd=tmp_path)
    assert p.returncode == 0 and "18 run(s)" in p.stdout, p.stderr
    p = cosim("sweep", "no_such_sweep", "--dry-run", cwd=tmp_path)
    assert p.returncode == 2 and p.stderr.strip().splitlines() == [
        "error: no_such_sweep: no such file, and no shipped sweep of that name (shipped: "
        + ", ".join(sweeps) + ")"]
    p = cosim("scenarios", cwd=tmp_path)
    listing = p.stdout.split("Sweeps (cosim sweep NAME):\n")
    assert p.returncode == 0 and len(listing) == 2
    assert "paper_fig5" in listing[0] and "headway_lag" not in listing[0]
    assert [line.split()[0] for line in listing[1].strip().splitlines()] == list(sweeps)


STRING = """
[scenario]
name = "plot_again"
description = "3 hosts behind a braking lead"
network = "motorway"
duration = 8.0
seed = 1

[hosts]
count = 3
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


def test_plot_redraws_every_plot_a_run_draws(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text(STRING)
    a, b = tmp_path / "a", tmp_path / "b"
    p = cosim("run", f, "--out", a, "--quiet")
    assert p.returncode == 0, p.stderr
    p = cosim("run", f, "--out", b, "--quiet", "--no-plot")
    assert p.returncode == 0, p.stderr
    assert not list(b.glob("*.png"))
    p = cosim("plot", b)
    assert p.returncode == 0, p.stderr
    drawn = sorted(x.name for x in a.glob("*.png"))
    assert {"speed.png", "gap.png", "accel.png", "summary.png", "peak_deviation.png", "space_time_edacc.png"} <= set(drawn)
    assert "comparison.png" not in drawn  # real traffic (route files) only
    assert sorted(x.name for x in b.glob("*.png")) == drawn
    assert sorted(Path(line).name for line in p.stdout.split()) == drawn


def test_help_texts_name_the_plots_and_defaults():
    run = cosim("run", "--help").stdout
    assert "peak_deviation" in " ".join(run.split()) and "(default: parquet)" in " ".join(run.split())
    plot = " ".join(cosim("plot", "--help").stdout.split())
    assert "Redraw every plot a run draws" in plot and "peak_deviation" in plot


def test_report_names_the_ring_all_human_variant_as_human():
    from cosim.cli import _report

    v = {"controller": "edacc", "collisions": {"count": 0}, "overrides": 0, "hosts": {"host0": {"min_gap": 5.0}}}
    s = {"scenario": "ring", "duration": 1.0, "wall_time": 0.1, "sumo_version": "1.28.0",
         "variants": {"all_human": {**v, "ring": {"human_hosts": True}}, "edacc": {**v, "ring": {"human_hosts": False}}}}
    lines = _report(s, Path("r")).splitlines()
    assert "all_human (human driver):" in lines[1] and "edacc (edacc):" in lines[2]


def test_the_cosim_command_exits_with_main_s_code_and_flushes(tmp_path):
    # cosim.cli.entry skips the interpreter's teardown (os._exit): the exit code and every line
    # written must survive it, and a reader that leaves early (| head) gets no traceback
    ok = subprocess.run([sys.executable, "-m", "cosim", "scenarios"], capture_output=True, text=True, env=ENV,
                        timeout=120)
    assert ok.returncode == 0 and "paper_fig5" in ok.stdout and ok.stdout.endswith("\n"), ok.stderr
    bad = subprocess.run([sys.executable, "-m", "cosim", "validate", str(tmp_path / "none.toml")],
                         capture_output=True, text=True, env=ENV, timeout=120)
    assert bad.returncode == 2 and bad.stderr.startswith("error: ") and len(bad.stderr.splitlines()) == 1, bad.stderr
    head = subprocess.run(f"{sys.executable} -m cosim scenarios | head -1", shell=True, capture_output=True,
                          text=True, env=ENV, timeout=120)
    assert head.stdout.count("\n") == 1 and "Traceback" not in head.stderr, head.stderr


def entry_report(module: str, report: str, cwd=None) -> list[str]:
    """`cosim validate paper_fig5` through cosim.cli.entry, with `module` imported inside the command's
    main, where entry's refusals apply (`cosim validate` itself imports no numba, tests/test_groups.py;
    a run's warm-up does), and `report` (the body of a function run at exit, which prints one line);
    returns that line's words."""
    code = ("import atexit, sys\n"
            "from cosim import cli\n"
            "validate = cli.main\n"
            "def main():\n"
            f"    import {module}  # noqa: F401\n"
            "    return validate()\n"
            "cli.main = main\n"
            "def report():\n" + "".join(f"    {line}\n" for line in report.strip().splitlines()) +
            "atexit.register(report)\n"
            "sys.argv = ['cosim', 'validate', 'paper_fig5']\n"
            "cli.entry()\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=ENV, timeout=300, cwd=cwd)
    assert r.returncode == 0, r.stdout + r.stderr
    return r.stdout.splitlines()[-1].split()


@pytest.mark.skipif(importlib.util.find_spec("coverage") is None, reason="coverage is not installed here")
def test_the_cosim_command_does_not_import_coverage(tmp_path):
    # cosim.cli.entry keeps coverage out: numba's import would load it (0.04 s of every run) where it is installed
    assert entry_report("numba", "print('coverage' in sys.modules, 'numba' in sys.modules, flush=True)") == \
        ["False", "True"]


@pytest.mark.skipif(importlib.util.find_spec("yaml") is None, reason="PyYAML is not installed here")
@pytest.mark.parametrize("config", [False, True])
def test_numba_reads_its_config_file_only_where_there_is_one(tmp_path, config):
    # cosim.cli.entry: numba's config imports PyYAML to read .numba_config.yaml from the working folder;
    # where there is none the command refuses that one import (0.01 s), and where there is one numba reads it
    if config:
        (tmp_path / ".numba_config.yaml").write_text("warnings: 0\n", encoding="utf-8")
    # whether numba came in is read before report's own import
    assert entry_report("numba", """
seen = 'numba' in sys.modules
import numba.core.config as c
print(c._HAVE_YAML, seen, flush=True)""", cwd=tmp_path) == [str(config), "True"]


@pytest.mark.skipif(importlib.util.find_spec("cloudpickle") is None, reason="cloudpickle is not installed here")
def test_pyarrow_s_import_does_not_load_cloudpickle_in_the_cosim_command(tmp_path):
    # cosim.cli.entry: pyarrow.lib imports cloudpickle (installed with dask) and then rebinds the name to the
    # standard pickle; the command refuses that one import (0.007 s of every run), and anyone else, such as
    # the sweep's Dask executor, imports cloudpickle as usual afterwards
    assert entry_report("pyarrow", """
before = 'cloudpickle' in sys.modules
import cloudpickle  # noqa: F401
print(before, 'pyarrow' in sys.modules, flush=True)""") == ["False", "True"]


@pytest.mark.skipif(importlib.util.find_spec("scipy") is None, reason="SciPy is not installed here")
def test_numba_s_import_does_not_load_scipy_in_the_cosim_command(tmp_path):
    # cosim.cli.entry: numba's import loads SciPy only to check its version; the command refuses that one
    # import (0.01 s of every run), and scipy imports as usual afterwards
    assert entry_report("numba", """
before = 'scipy' in sys.modules
import scipy  # noqa: F401
print(before, 'numba' in sys.modules, flush=True)""") == ["False", "True"]

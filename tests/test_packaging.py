"""Packaging (issue 9): the wheel carries the networks and the shipped scenarios, and a
non-editable install runs a shipped scenario by name from an empty folder, with the networks
built into the per-user cache, never into the install tree."""

from __future__ import annotations

import fnmatch
import json
import os
import shutil
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
DATA = {"cosim._data.sumo_networks": "sumo_networks", "cosim._data.scenarios": "scenarios"}


def test_every_package_is_listed():
    # the list is explicit (a mapped folder needs one): a new subpackage must be added to it
    listed = set(PYPROJECT["tool"]["setuptools"]["packages"])
    on_disk = {".".join(p.parent.relative_to(ROOT).parts) for p in (ROOT / "cosim").rglob("__init__.py")}
    assert listed == on_disk | set(DATA)
    assert PYPROJECT["tool"]["setuptools"]["package-dir"] == DATA


def test_package_data_globs_cover_every_shipped_file():
    globs = PYPROJECT["tool"]["setuptools"]["package-data"]
    for pkg, folder in DATA.items():
        files = [p.relative_to(ROOT / folder).as_posix() for p in (ROOT / folder).rglob("*") if p.is_file()]
        assert files
        for f in files:
            assert any(fnmatch.fnmatch(f, g) and f.count("/") == g.count("/") for g in globs[pkg]), f


def test_data_is_found_in_the_checkout():
    from cosim.resources import data_dir, shipped_scenarios

    assert data_dir("sumo_networks") == ROOT / "sumo_networks"
    assert set(shipped_scenarios()) == {p.stem for p in (ROOT / "scenarios").glob("*.toml")}


@pytest.mark.slow
@pytest.mark.sumo
def test_wheel_runs_a_shipped_scenario_from_an_empty_folder(tmp_path):
    # build from a copy of the sources, so the build leaves nothing in the checkout
    src = tmp_path / "src"
    src.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / name, src / name)
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc")
    for name in ("cosim", "sumo_networks", "scenarios"):
        shutil.copytree(ROOT / name, src / name, ignore=ignore)
    wheels = tmp_path / "wheels"
    r = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w",
                        str(wheels), str(src)], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    [wheel] = wheels.glob("cosim-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    for f in ("cosim/_data/sumo_networks/motorway/motorway.edg.xml", "cosim/_data/scenarios/paper_fig5.toml"):
        assert f in names

    site = tmp_path / "site"
    r = subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target", str(site), str(wheel)],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    empty = tmp_path / "empty"
    empty.mkdir()
    cache = tmp_path / "cache"
    # the installed cosim, with this venv's dependencies; the source checkout out of reach
    env = {**os.environ, "PYTHONPATH": str(site), "COSIM_CACHE_DIR": str(cache)}

    def cosim(*args):
        return subprocess.run([sys.executable, "-m", "cosim", *args], capture_output=True, text=True, cwd=empty,
                              env=env, timeout=900)

    r = subprocess.run([sys.executable, "-c", "import cosim; print(cosim.__file__)"], capture_output=True,
                       text=True, cwd=empty, env=env)
    assert Path(r.stdout.strip()).is_relative_to(site), r.stdout
    r = cosim("scenarios")
    assert r.returncode == 0 and "paper_fig5" in r.stdout, r.stderr
    assert "Sweeps (cosim sweep NAME):" in r.stdout and "headway_lag " in r.stdout
    r = cosim("sweep", "headway_lag", "--dry-run")  # a shipped sweep by name, its base beside it
    assert r.returncode == 0 and "18 run(s)" in r.stdout, r.stderr
    r = cosim("run", "paper_fig5", "--quiet")
    assert r.returncode == 0, r.stderr
    out = empty / "results" / "paper_fig5"
    s = json.loads((out / "summary.json").read_text())
    assert s["complete"] is True and set(s["variants"]) == {"acc", "edacc"}
    assert (out / "log.parquet").is_file() and (out / "speed.png").is_file()
    # networks built into the cache, nothing written into the install tree
    assert list(cache.glob("networks/motorway-*/motorway.net.xml"))
    assert not [p for p in site.rglob("*.net.xml")]
    assert sorted(os.listdir(empty)) == ["results"]

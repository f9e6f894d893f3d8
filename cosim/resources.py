"""Where cosim's shipped data is: the own networks' plain XML and the shipped scenarios.

    from cosim.resources import data_dir, shipped_scenarios
    data_dir("sumo_networks") / "motorway" / "motorway.edg.xml"
    shipped_scenarios()["paper_fig5"]        # Path of scenarios/paper_fig5.toml
    shipped_sweeps()["headway_lag"]          # Path of scenarios/sweeps/headway_lag.toml

Both folders live at the top of the repository (``sumo_networks/``, ``scenarios/``).  A wheel
carries them as package data under ``cosim/_data/`` (pyproject.toml maps them there), found
with :mod:`importlib.resources`; a source checkout (``pip install -e .``, or ``PYTHONPATH``
pointing at it) uses the top-level folders themselves.  Nothing is looked up relative to the
current folder.  Built networks never go here: they are cached per user
(:func:`cosim.road.networks.cache_root`).

Pure standard library, no import-time side effects.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

DATA_FOLDERS = ("sumo_networks", "scenarios")


def _package_dir() -> Path:
    root = resources.files("cosim")
    if not isinstance(root, Path):  # a zip import: netconvert and SUMO need real files
        raise RuntimeError(f"cosim must be installed as files, not imported from {root}")
    return root


def data_dir(name: str) -> Path:
    """The folder `name` ("sumo_networks" or "scenarios") of this cosim.

    The package data of an installed wheel (``cosim/_data/<name>``) if present, else the
    top-level folder of the source checkout cosim is imported from.  When neither exists the
    wheel's path is returned, so that the caller's "cannot read" message names where it looked.
    """
    if name not in DATA_FOLDERS:
        raise ValueError(f"unknown data folder {name!r}; expected one of {DATA_FOLDERS}")
    pkg = _package_dir()
    installed = pkg / "_data" / name
    if installed.is_dir():
        return installed
    checkout = pkg.parent / name
    if checkout.is_dir():
        return checkout
    return installed


def checkout_root() -> Path | None:
    """The root of the source checkout cosim is imported from (the folder holding
    pyproject.toml beside ``cosim/``), or None for an installed wheel."""
    root = _package_dir().parent
    return root if (root / "pyproject.toml").is_file() and (root / "cosim").is_dir() else None


@dataclass(frozen=True)
class ShippedScenario:
    name: str  # the file name without .toml; `cosim run NAME` runs it
    path: Path
    description: str  # [scenario] description, "" when absent or unreadable


def shipped_scenarios() -> dict[str, ShippedScenario]:
    """Every shipped scenario by name, sorted by name.  Reads only each file's description
    (no validation): listing stays fast and a broken file still shows up."""
    out = {}
    for path in sorted(data_dir("scenarios").glob("*.toml")):
        try:
            with path.open("rb") as f:
                desc = tomllib.load(f).get("scenario", {}).get("description", "")
        except (OSError, tomllib.TOMLDecodeError, AttributeError):
            desc = ""
        out[path.stem] = ShippedScenario(path.stem, path, desc if isinstance(desc, str) else "")
    return out


def shipped_sweeps() -> dict[str, ShippedScenario]:
    """Every shipped sweep file by name (`cosim sweep NAME`), sorted by name: the files of
    scenarios/sweeps/ with a [sweep] table (their base scenarios beside them are left out), with
    [sweep] description.  Like shipped_scenarios, no validation; an unreadable file is left out,
    since it cannot be told from a base scenario."""
    out = {}
    for path in sorted((data_dir("scenarios") / "sweeps").glob("*.toml")):
        try:
            with path.open("rb") as f:
                table = tomllib.load(f).get("sweep")
        except (OSError, tomllib.TOMLDecodeError):
            continue
        if not isinstance(table, dict):
            continue
        desc = table.get("description", "")
        out[path.stem] = ShippedScenario(path.stem, path, desc if isinstance(desc, str) else "")
    return out

"""The module boundaries: arrows point down (issue 6: "no module imports one above it").

The layers, top first, are the developers' guide's: CLI -> runner -> bridge/harness -> hosts ->
control -> vehicle, with scenario and results as data below them.  A type that two layers share
lives below both, so the parameter and data types of the upper packages (ControllerParams, the
modes, VehicleParams and its engine map, the radar and fault parameters, the takeover, the V2V
channel, the host events, the lead profiles) sit in the data layer with the scenario and the
results.  A module belongs to the layer of its longest matching prefix.

Every import of a cosim module by another is read from the source (module-level and inside
functions alike: a lazy import is an arrow too) and checked, and so is what the packages on the
way run: importing cosim.sensors.faults runs cosim/sensors/__init__.py, whose own imports count
as the importer's.  The test fails on any upward import.  (Until the seventh session a list of
the ones still there was kept here; the last four, the scenario's reads of the road networks,
went when the networks moved from cosim.sumo to the data layer's cosim.road.)"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1] / "cosim"

LAYERS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("cli", ("cosim.cli", "cosim.__main__", "cosim.sweep.cli", "cosim.fuzz", "cosim.docgen")),
    ("runner", ("cosim.runner", "cosim.prewarm", "cosim.procs", "cosim.outdir", "cosim.sweep")),
    ("bridge/harness", ("cosim.sumo", "cosim.harness")),
    # the snapshot, the sensors between it and the Measurements, and the log rows: shared by the
    # bridge and the harness, so below both; effective_lag builds and runs plants, as a host group does
    ("hosts", ("cosim.hosts", "cosim.sensing", "cosim.sensors", "cosim.logrows", "cosim.analysis.effective_lag")),
    ("control", ("cosim.control",)),
    ("vehicle", ("cosim.vehicle",)),
    ("data", ("cosim.scenario", "cosim.results", "cosim.analysis", "cosim.profiles", "cosim.layout",
              "cosim.road", "cosim.units", "cosim.resources", "cosim.timing", "cosim.refuse", "cosim.stepgc", "cosim.pages",
              "cosim._data", "cosim.kinds", "cosim.humans", "cosim.xmlattr",
              "cosim.control.params", "cosim.control.modes", "cosim.vehicle.params",
              "cosim.vehicle.engine", "cosim.sensors.faults", "cosim.sensors.radar", "cosim.takeover", "cosim.v2v",
              "cosim.events",
              # the vTypes of SUMO's own models and the additional file's XML: shared by the scenario's checks
              # (insertion gaps) and the bridge (the file it hands SUMO); text, as cosim.results.writer's files
              "cosim.sumo.additional")),
)

def layer_of(module: str) -> int:
    """The index in LAYERS (0: top) of the layer whose longest prefix names `module` (the package
    `cosim` itself, its version and nothing else, is data)."""
    if module == "cosim":
        return len(LAYERS) - 1
    best, best_len = None, -1
    for i, (_, prefixes) in enumerate(LAYERS):
        for p in prefixes:
            if (module == p or module.startswith(p + ".")) and len(p) > best_len:
                best, best_len = i, len(p)
    if best is None:
        raise AssertionError(f"{module} is in no layer: add it to LAYERS")
    return best


def modules() -> dict[str, Path]:
    out = {}
    for p in sorted(ROOT.rglob("*.py")):
        parts = p.relative_to(ROOT.parent).with_suffix("").parts
        out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = p
    return out


def imports(name: str, path: Path, known: dict[str, Path]) -> set[str]:
    """The cosim modules that module `name` (at `path`) imports, anywhere in its source."""
    return imports_of(name, path, path.read_text(encoding="utf-8"), known)


def imports_of(name: str, path: Path, source: str, known: dict[str, Path]) -> set[str]:
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names if a.name.split(".")[0] == "cosim")
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target.split(".")[0] != "cosim":
                continue
            for a in node.names:  # `from . import x` imports the module x where there is one
                found.add(f"{target}.{a.name}" if f"{target}.{a.name}" in known else target)
    return found


def eager(package: str, known: dict[str, Path]) -> set[str]:
    """What importing `package` runs: the cosim modules its __init__.py imports at module level."""
    path = known[package]
    if path.name != "__init__.py":
        return set()
    tree = ast.parse(path.read_text(encoding="utf-8"))
    top = ast.Module(body=[n for n in tree.body if isinstance(n, (ast.Import, ast.ImportFrom))], type_ignores=[])
    return imports_of(package, path, ast.unparse(top), known)


def upward(known: dict[str, Path] | None = None) -> set[tuple[str, str]]:
    known = modules() if known is None else known
    found = set()
    for name, path in known.items():
        for target in imports(name, path, known):
            parts = target.split(".")
            # the target, and each package on the way that the importer is not inside (its __init__ runs)
            ways = [target] + [".".join(parts[:i]) for i in range(2, len(parts))
                               if not name.startswith(".".join(parts[:i]) + ".") and ".".join(parts[:i]) in known]
            for way in ways:
                runs = {way} if way == target else eager(way, known)
                if any(layer_of(m) < layer_of(name) for m in runs):
                    found.add((name, way))
    return found


def test_every_module_is_in_a_layer():
    for name in modules():
        layer_of(name)
    with pytest.raises(AssertionError, match="is in no layer"):  # a new top-level module must be placed
        layer_of("cosim.something_new")


def test_no_module_imports_one_above_it():
    new = sorted(upward())
    assert not new, "imports of a module above: " + ", ".join(f"{a} -> {b} ({LAYERS[layer_of(b)][0]})" for a, b in new)


@pytest.mark.parametrize("source, expected", [
    ("from ..runner import lead_onset", {"cosim.runner"}),  # a lazy import, relative: an arrow too
    ("from cosim.sumo import bridge", {"cosim.sumo.bridge"}),
    ("import cosim.hosts", {"cosim.hosts"}),
    ("from .writer import LogWriter", {"cosim.results.writer"}),
])
def test_imports_are_read_as_python_resolves_them(tmp_path, source, expected):
    """So that the check can fail: the reader finds relative, absolute and lazy imports."""
    f = tmp_path / "m.py"
    f.write_text(f"def later():\n    {source}\n")
    assert imports("cosim.results.m", f, modules()) == expected
    if expected == {"cosim.runner"}:
        assert layer_of("cosim.runner") < layer_of("cosim.results.m")


def test_what_a_package_runs_on_the_way_counts(tmp_path):
    """Importing cosim.sensors.faults runs cosim/sensors/__init__.py: were it to import the suite (a
    module of the hosts' layer), the scenario's import of the radar's parameters would reach above."""
    known = modules()
    assert eager("cosim.sensors", known) == {"cosim.sensors.faults", "cosim.sensors.radar"}  # data only
    assert ("cosim.scenario.model", "cosim.sensors") not in upward(known)
    pkg = tmp_path / "sensors"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("from .faults import FaultSpec\nfrom .suite import SensorSuite\n")
    changed = {**known, "cosim.sensors": pkg / "__init__.py"}
    assert eager("cosim.sensors", changed) == {"cosim.sensors.faults", "cosim.sensors.suite"}
    assert ("cosim.scenario.model", "cosim.sensors") in upward(changed)

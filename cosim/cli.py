"""The `cosim` command line: run, plot, validate, scenarios, networks.  Also `python -m cosim`.

Exit codes:
  0    done;
  1    a variant failed (recorded in summary.json, the other variants' results kept), or
       writing the results failed (one line; the run's temporary files deleted);
  2    bad input, one line `error: FILE: KEY: PROBLEM`, before anything is written (a bad
       scenario, a bad `--out`, a folder another run holds);
  128+N  stopped by signal N (130 SIGINT, 143 SIGTERM, 129 SIGHUP): readable results marked
       incomplete.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from .scenario.model import Scenario

EXIT_FAILED = 1
EXIT_USAGE = 2
EXIT_INTERRUPTED = 130  # 128 + SIGINT
_MAX_MESSAGE = 300  # characters of an error message from SUMO quoted on the one line


def _err(msg: str, code: int = EXIT_USAGE) -> int:
    print(f"error: {msg}", file=sys.stderr)
    return code


def _short(text: str) -> str:
    text = " ".join(str(text).split())
    return text if len(text) <= _MAX_MESSAGE else text[: _MAX_MESSAGE - 3] + "..."


def _scenario_file(arg: str) -> str:
    """A scenario argument is a file, or the name of a shipped scenario (`cosim scenarios`)."""
    from .scenario.schema import ScenarioError

    p = Path(arg)
    if p.is_file() or (arg.endswith(".toml") and ("/" in arg or "\\" in arg)):
        return arg
    from .resources import shipped_scenarios

    shipped = shipped_scenarios()
    hit = shipped.get(arg.removesuffix(".toml"))
    if hit is not None:  # also when a folder of that name is here (e.g. the results of `--out ring`)
        return str(hit.path)
    if p.exists():  # a folder or another non-file: the loader says what it is
        return arg
    raise ScenarioError(arg, "", f"no such file, and no shipped scenario of that name (shipped: {', '.join(shipped)})")


def _load(path: str, quiet: bool = False):
    """The scenario, completely validated (cosim.scenario.check.validate_all: the same checks for
    validate and run); its warnings go to stderr as `warning: FILE: KEY: PROBLEM` unless quiet."""
    from .scenario.check import validate_all

    sc, warnings = validate_all(path)
    if not quiet:
        for w in warnings:
            print(f"warning: {w}", file=sys.stderr)
    return sc


MAX_LISTED = 20  # names listed in one line (variants); the rest are counted


def _names(names, limit: int = MAX_LISTED) -> str:
    """`a, b, c`, or the first `limit` and `... and N more`."""
    names = list(names)
    more = f", ... and {len(names) - limit} more" if len(names) > limit else ""
    return ", ".join(names[:limit]) + more


def gui_problem(env=None, platform: str | None = None, home: Path | None = None) -> str | None:
    """Why `--gui` cannot work here, or None: sumo-gui must be in the SUMO installation, traci
    importable, and (but on Windows) an X display named by DISPLAY (sumo-gui is an X11/FOX program;
    under Wayland it runs on XWayland, which sets DISPLAY).  Checked before a run starts: without it
    traci retried the start about 60 times and left a partial results folder."""
    import importlib.util
    import os

    env = os.environ if env is None else env
    platform = sys.platform if platform is None else platform
    if home is None:
        from .road import sumo_home

        home = sumo_home()
    exe = home / "bin" / ("sumo-gui.exe" if platform == "win32" else "sumo-gui")
    if not exe.is_file():
        return f"sumo-gui is not in the SUMO installation ({exe} missing)"
    if importlib.util.find_spec("traci") is None:
        return "needs traci (pip install traci) to drive sumo-gui"
    if platform != "win32" and not env.get("DISPLAY"):
        return "sumo-gui needs a display, and DISPLAY is not set (run without --gui, or under X/xvfb-run)"
    return None


def _prepare_run(a) -> tuple[Scenario, Path, tuple[str, ...]] | int:
    """`cosim run`'s checks: (scenario, results folder, formats), or the exit code of a bad argument."""
    from .outdir import out_problem

    path = _scenario_file(a.scenario)
    problem = out_problem(a.out)
    if problem is not None:
        return _err(f"{problem[0]}: --out: {problem[1]}")
    sc = _load(path, quiet=a.quiet)
    known = [v.name for v in sc.variants]
    seen: set[str] = set()
    for v in a.variant or []:
        if v not in known:
            return _err(f"{path}: --variant {v}: no such variant; the scenario has {_names(known)}")
        if v in seen:  # two workers would write one variant's files (issue 9)
            return _err(f"{path}: --variant {v}: given twice; name each variant once")
        seen.add(v)
    if a.jobs is not None and a.jobs < 1:
        return _err(f"{path}: --jobs {a.jobs}: must be at least 1")
    if a.gui:
        problem = gui_problem()
        if problem is not None:
            return _err(f"{path}: --gui: {problem}")
    out = Path(a.out) if a.out is not None else Path("results") / sc.name
    problem = out_problem(str(out))
    if problem is not None:  # the default results/<name>/ below a working directory that is not UTF-8
        return _err(f"{problem[0]}: --out: {problem[1]}")
    formats = {"parquet": ("parquet",), "csv": ("csv",), "both": ("parquet", "csv")}[a.format]
    return sc, out, formats


def cmd_run(a) -> int:
    from .stepgc import frozen_while_inside

    with frozen_while_inside():  # what the start-up froze is the collector's again, for a caller of main() that goes on
        return _cmd_run(a)


def _cmd_run(a) -> int:
    from .stepgc import start_up

    # the runner's imports and the scenario's checks without the collector (cosim.stepgc.start_up): what
    # they make lives as long as the run
    with start_up():
        from .outdir import OutputError
        from .runner import RunIOError, run_scenario

        ready = _prepare_run(a)
    if isinstance(ready, int):
        return ready
    sc, out, formats = ready
    try:
        r = run_scenario(sc, out, overwrite=a.overwrite, variants=a.variant, formats=formats, plot=a.plot,
                         quiet=a.quiet, gui=a.gui, jobs=a.jobs)
    except OutputError as e:
        return _err(str(e))
    except RunIOError as e:
        return _err(e.strerror, EXIT_FAILED)
    where = f"{r.out_dir}/"
    if r.out_dir.resolve() != out.resolve():
        where += f" (the earlier results in {out}/ are kept)"
    if r.kept_old is not None:
        print(f"warning: files that appeared in the old results during the run are kept in {r.kept_old}/",
              file=sys.stderr)
    if not a.quiet:
        for line in _sumo_notes(r.summary, r.out_dir):
            print(line, file=sys.stderr)
    if r.failed:  # one line that blames the variants, not the scenario file
        errs = {v: _short(r.summary["variants"][v].get("error", "")) for v in r.failed}
        if len(errs) == 1:
            what = f"variant {r.failed[0]} failed: {errs[r.failed[0]]}"
        else:
            what = f"variants {', '.join(errs)} failed: " + "; ".join(f"{v}: {e}" for v, e in errs.items())
        ok = [v for v in r.summary["variants"] if v not in r.failed]
        kept = f"; the results of {', '.join(ok)} are in {where}" if ok else f"; see {where}summary.json"
        return _err(what + kept, EXIT_FAILED)
    if r.signal is not None:
        state = ("results in {} are complete (every variant had finished)" if r.complete
                 else "partial results in {} are marked incomplete").format(where)
        print(f"interrupted ({r.summary['stopped_by']}): {state}", file=sys.stderr)
        return 128 + r.signal
    if not a.quiet:
        print(_report(r.summary, r.out_dir))
    return 0


def _sumo_notes(summary: dict, out: Path) -> list[str]:
    """One line per variant in which SUMO warned: SUMO's own lines stay in its log file."""
    lines = []
    for name, v in summary.get("variants", {}).items():
        sw = v.get("sumo_warnings") or {}
        n = int(sw.get("count", 0))
        if n:
            first = _short(sw["first"][0]) if sw.get("first") else ""
            lines.append(f"note: variant {name}: SUMO gave {n} warning(s), the first: {first} "
                         f"(all in {out}/sumo/{name}/sumo.log)")
    return lines


def _report(summary: dict, out: Path) -> str:
    lines = [f"{summary['scenario']}: {summary['duration']:g} s simulated in {summary['wall_time']:.1f} s "
             f"(SUMO {summary['sumo_version']}); results in {out}/"]
    for name, v in summary["variants"].items():
        n_col = v["collisions"]["count"]
        hosts = v["hosts"]
        mg = min((h["min_gap"] for h in hosts.values() if h["min_gap"] is not None), default=None)
        mg_s = f"{mg:.1f} m" if mg is not None else "-"
        ctrl = "human driver" if (v.get("ring") or {}).get("human_hosts") else v["controller"]
        lines.append(f"  {name:>10} ({ctrl}): collisions {n_col}, overrides {v['overrides']}, "
                     f"min gap {mg_s}, hosts {len(hosts)}")
    return "\n".join(lines)


def _plot_meta(d: Path) -> tuple[str, bool]:
    """The title `cosim run` gave the plots ("NAME: DESCRIPTION", the folder's name when its
    scenario.toml cannot be read) and whether the scenario has real traffic (route files)."""
    import tomllib

    try:
        doc = tomllib.loads((d / "scenario.toml").read_text(encoding="utf-8"))
        sc, tr = doc.get("scenario", {}), doc.get("traffic", {})
        name, desc = str(sc.get("name", "")), str(sc.get("description", ""))
        traffic = isinstance(tr, dict) and bool(tr.get("route_files") or tr.get("wheel_route_files"))
    except (OSError, ValueError, AttributeError):
        name, desc, traffic = "", "", False
    return f"{name}: {desc}".strip(": ") or d.resolve().name, traffic


def cmd_plot(a) -> int:
    import pyarrow as pa

    from .outdir import add_to_marker, is_results_folder
    from .results.writer import final_name, read_log

    d = Path(a.dir)
    if not d.is_dir():
        return _err(f"{d}: not a folder")
    if not is_results_folder(d):
        return _err(f"{d}: not a cosim results folder (no .cosim marker or summary.json of cosim)")
    try:
        df = read_log(d)
    except FileNotFoundError:
        return _err(f"{d}: no {final_name('parquet')} or {final_name('csv')} here")
    except (OSError, ValueError, pa.ArrowException) as e:
        return _err(f"{d}: the log cannot be read: {_short(e)}")
    from .results.plots import plot_run

    summary = None
    try:
        summary = json.loads((d / "summary.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        pass  # the figures then take collisions and completeness from the log alone
    title, traffic = _plot_meta(d)
    paths = plot_run(d, df, title, summary=summary if isinstance(summary, dict) else None, traffic=traffic)
    add_to_marker(d, [p.name for p in paths])
    for p in paths:
        print(p)
    return 0


def cmd_scenarios(a) -> int:
    from .resources import shipped_scenarios, shipped_sweeps

    shipped, sweeps = shipped_scenarios(), shipped_sweeps()
    width = max((len(n) for n in [*shipped, *sweeps]), default=0)
    for name, s in shipped.items():
        print(f"{name:<{width}}  {s.description}".rstrip())
    if sweeps:
        print()
        print("Sweeps (cosim sweep NAME):")
        for name, s in sweeps.items():
            print(f"{name:<{width}}  {s.description}".rstrip())
    return 0


def cmd_validate(a) -> int:
    path = _scenario_file(a.scenario)
    sc = _load(path)
    n_warn = f", {len(sc.warnings)} warning(s)" if sc.warnings else ""
    print(f"ok: {path}: scenario {sc.name!r} on {sc.network}, {sc.duration:g} s, "
          f"{sc.hosts.count} host(s), variants {_names(v.name for v in sc.variants)}{n_warn}")
    return 0


def cmd_networks(a) -> int:
    from .road.networks import describe_all, format_table
    from .road.osm import all_networks, format_routes

    print(format_table(describe_all()))
    print()
    print("Host routes on the OpenStreetMap motorways in the eclipse-sumo wheel (docs/networks.md):")
    print(format_routes(all_networks()))
    return 0


def parser() -> argparse.ArgumentParser:
    # allow_abbrev=False (here and on every subcommand): an abbreviated option is an error, not a
    # guess at which option was meant
    p = argparse.ArgumentParser(prog="cosim", description="Co-simulate the Event-Driven ACC with SUMO (libsumo).",
                                allow_abbrev=False)
    sub = p.add_subparsers(dest="command", required=True)

    r = sub.add_parser("run", allow_abbrev=False, help="run a scenario", description="Run every variant of a scenario in SUMO.")
    r.add_argument("scenario", help="scenario TOML file, or the name of a shipped one (cosim scenarios)")
    r.add_argument("--out", help="results folder (default: results/<scenario name>/); must be new or empty")
    r.add_argument("--overwrite", action="store_true",
                   help="replace the results of an earlier run in --out (only once this run succeeds)")
    r.add_argument("--variant", action="append", metavar="NAME",
                   help="run only this variant (repeatable, each variant once: a repeated name is an error)")
    r.add_argument("--format", choices=("parquet", "csv", "both"), default="parquet",
                   help="log format: log.parquet, log.csv or both (default: parquet)")
    r.add_argument("--plot", action=argparse.BooleanOptionalAction, default=True,
                   help="write the plots: speed, gap, accel, summary.png, and as the run has them peak_deviation, "
                        "space_time_<variant>, comparison.png (default: --plot; redraw later with cosim plot)")
    r.add_argument("--quiet", action="store_true", help="no progress on stderr, no report")
    r.add_argument("--gui", action="store_true", help="watch the run in sumo-gui (one variant at a time)")
    r.add_argument("--jobs", type=int, default=None, help="parallel SUMO processes (default: cores)")
    r.set_defaults(func=cmd_run)

    pl = sub.add_parser("plot", allow_abbrev=False, help="plot a results folder",
                        description="Redraw every plot a run draws (speed, gap, accel, summary.png, and as the "
                                    "run has them peak_deviation, space_time_<variant>, comparison.png), e.g. "
                                    "after cosim run --no-plot.")
    pl.add_argument("dir", help="results folder of cosim run")
    pl.set_defaults(func=cmd_plot)

    v = sub.add_parser("validate", allow_abbrev=False, help="check a scenario file", description="Validate a scenario without running it.")
    v.add_argument("scenario", help="scenario TOML file, or the name of a shipped one")
    v.set_defaults(func=cmd_validate)

    sl = sub.add_parser("scenarios", allow_abbrev=False, help="list the shipped scenarios and sweeps",
                        description="List the shipped scenarios (run one with `cosim run NAME`) and sweeps "
                                    "(`cosim sweep NAME`).")
    sl.set_defaults(func=cmd_scenarios)

    n = sub.add_parser("networks", allow_abbrev=False, help="list the road networks", description="List networks: length, lanes, limits.")
    n.set_defaults(func=cmd_networks)

    from .sweep.cli import register as register_sweep  # `sweep`, `sweep-plot`: cosim/sweep/cli.py

    register_sweep(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    from .scenario.schema import ScenarioError

    a = parser().parse_args(argv)
    try:
        return a.func(a)
    except ScenarioError as e:
        return _err(str(e))
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED


def entry() -> None:
    """The `cosim` command (and `python -m cosim`): :func:`main`, then the process ends without the
    interpreter's teardown.  Freeing every module of numpy, pyarrow, numba and llvmlite one by one
    took 0.13-0.18 s of each run's wall time (benchmarks/README.md, fourth session), after every
    result was written and closed.  The atexit handlers still run, and stdout and stderr are
    flushed; only the module teardown and the final garbage collection are skipped.  The coverage
    package is not imported, nor PyYAML by numba's config, nor SciPy by numba's version check, nor
    cloudpickle by pyarrow (below)."""
    import atexit
    import os

    from .refuse import RefuseImport

    if "coverage" not in sys.modules:  # not run under a coverage measurement (it has imported coverage)
        # where coverage is installed (a developer's environment; cosim does not depend on it), numba's
        # import loads it to report compiled lines to a running measurement: 0.04 s of every run, measured
        sys.meta_path.insert(0, RefuseImport("coverage", "(not loaded by the cosim command)"))
    if not os.path.isfile(".numba_config.yaml"):
        # numba's config imports PyYAML (installed with dask) only to read that file from the working
        # folder, where there is none: 0.01 s of every run.  Refused during that import alone (dask and
        # everything after import yaml as usual); with the file there numba reads it as before
        sys.meta_path.insert(0, RefuseImport("yaml", "(numba finds no .numba_config.yaml here)",
                                             during="numba.core.config"))
    # numba's import loads SciPy (installed with the tests) only to check that it is 1.0 or later: 0.01 s
    # of every run.  Refused during that import alone; numba imports scipy.linalg itself where it needs it
    sys.meta_path.insert(0, RefuseImport("scipy", "(numba's version check of it is skipped in the cosim command)",
                                         during="numba"))
    # pyarrow.lib imports cloudpickle (installed with dask) as its `pickle` where it can, and then
    # rebinds that name to the standard pickle (pyarrow 23: compat.pxi, then types.pxi and io.pxi): an
    # import for nothing, 0.007 s of every run.  Refused during pyarrow.lib's own import alone: the
    # sweep's Dask executor imports cloudpickle as usual
    sys.meta_path.insert(0, RefuseImport("cloudpickle", "(pyarrow.lib does not keep it; refused by the cosim command)",
                                         during="pyarrow.lib"))
    try:
        rc = main()
    except BrokenPipeError:  # stdout's reader left (cosim scenarios | head): say nothing more there
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # the Python docs' recipe (signal, SIGPIPE)
        rc = 1
    atexit._run_exitfuncs()  # what a normal exit would run first (none of cosim's own: only libraries')
    for f in (sys.stdout, sys.stderr):
        try:
            f.flush()
        except (OSError, ValueError):  # a closed pipe (cosim ... | head): nothing more can be said there
            pass
    os._exit(0 if rc is None else rc)  # main returns an exit code (cosim.cli: EXIT_*)


if __name__ == "__main__":
    entry()

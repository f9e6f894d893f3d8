"""`cosim sweep` and `cosim sweep-plot` (registered on the main parser by cosim.cli).

Exit codes: 0 every run complete; 1 some runs failed (recorded in the sweep table); 2 bad input,
before anything is written (one line per problem: `error: FILE: KEY: PROBLEM`, and for a run
`error: FILE: run I (ID): KEY: PROBLEM`); 130 stopped by Ctrl-C (complete runs stay, --resume
finishes the rest).
"""

from __future__ import annotations

import argparse
import hashlib
import os
import sys
from pathlib import Path

EXIT_FAILED_RUNS = 1
EXIT_USAGE = 2
EXIT_INTERRUPTED = 130


def _err(line: str) -> int:
    print(f"error: {line}", file=sys.stderr)
    return EXIT_USAGE


def register(sub) -> None:
    s = sub.add_parser("sweep", allow_abbrev=False, help="run a parameter sweep",
                       description="Run every combination of a sweep file's parameters into one partitioned "
                                   "parquet dataset (docs/sweeps.md).")
    s.add_argument("sweep", help="sweep TOML file, or the name of a shipped one (cosim scenarios)")
    s.add_argument("--out", help="results folder (default: results/<sweep name>/)")
    s.add_argument("--dry-run", action="store_true", help="validate and list the runs; run nothing")
    s.add_argument("--workers", type=int, default=None, help="parallel SUMO processes (default: the cores)")
    s.add_argument("--executor", choices=("process", "dask"), default="process",
                   help="a local process pool (default) or an existing Dask cluster")
    s.add_argument("--scheduler", metavar="ADDRESS", help="the Dask scheduler, e.g. tcp://10.0.0.5:8786")
    s.add_argument("--resume", action="store_true", help="finish a stopped sweep: skip its complete runs")
    s.add_argument("--quiet", action="store_true", help="no progress on stderr, no report")
    s.set_defaults(func=cmd_sweep)

    p = sub.add_parser("sweep-plot", allow_abbrev=False, help="plot a metric of a sweep",
                       description="Plot a metric of the sweep table against a parameter, one line per value of "
                                   "another.")
    p.add_argument("dir", help="the sweep's results folder")
    p.add_argument("--metric", required=True, help="a column of sweep.parquet, or a unique dotted suffix of one")
    p.add_argument("--x", required=True, help="the parameter on the x axis")
    p.add_argument("--by", help="one line per value of this parameter")
    p.add_argument("--where", action="append", default=[], metavar="NAME=VALUE",
                   help="fix a parameter (repeatable, each parameter once: a repeated NAME is an error)")
    p.add_argument("--out", help="PNG file (default: DIR/<metric>_vs_<x>.png)")
    p.add_argument("--logx", action="store_true")
    p.add_argument("--logy", action="store_true")
    p.add_argument("--title", default="")
    p.set_defaults(func=cmd_sweep_plot)


def sweep_file(arg: str) -> str:
    """A sweep argument is a file, or the name of a shipped sweep (scenarios/sweeps/NAME.toml,
    listed by `cosim scenarios`).  A name that is neither is an error naming the shipped ones."""
    p = Path(arg)
    if p.is_file() or (arg.endswith(".toml") and ("/" in arg or "\\" in arg)):
        return arg
    from ..resources import shipped_sweeps

    shipped = shipped_sweeps()
    hit = shipped.get(arg.removesuffix(".toml"))
    if hit is not None:
        return str(hit.path)
    if p.exists() or arg.endswith(".toml"):  # a folder, or a file name: the loader says what it is
        return arg
    from ..scenario.schema import ScenarioError

    raise ScenarioError(arg, "", f"no such file, and no shipped sweep of that name (shipped: {', '.join(shipped)})")


def cmd_sweep(a) -> int:
    from ..scenario.schema import ScenarioError
    from .driver import SweepFolderError, run_sweep
    from .execute import DaskExecutor, ExecutorError, ProcessExecutor
    from .expand import SweepProblems, base_document, base_seed, build_runs, describe
    from .spec import load_sweep, resolved_toml

    a.sweep = sweep_file(a.sweep)
    if a.workers is not None and a.workers < 1:
        return _err(f"{a.sweep}: --workers: must be >= 1, got {a.workers}")
    if a.executor == "dask" and not a.scheduler:
        return _err(f"{a.sweep}: --executor dask: needs --scheduler ADDRESS (a running Dask scheduler)")
    if a.scheduler and a.executor != "dask":
        return _err(f"{a.sweep}: --scheduler: only with --executor dask")
    from ..scenario.check import path_problem

    if path_problem(a.sweep):
        return _err(f"{a.sweep}: {path_problem(a.sweep)}")
    try:
        sw = load_sweep(a.sweep)
        doc = base_document(sw)
        runs = build_runs(sw, doc)
    except SweepProblems as e:
        for line in str(e).splitlines():
            print(f"error: {line}" if not line.startswith("...") else line, file=sys.stderr)
        return EXIT_USAGE
    except ScenarioError as e:
        return _err(str(e))
    from ..outdir import out_problem

    out = Path(a.out) if a.out is not None else Path("results") / sw.name
    problem = out_problem(a.out) or out_problem(str(out))
    if problem is not None:
        return _err(f"{problem[0]}: --out: {problem[1]}")
    if a.dry_run:
        print(describe(sw, runs))
        return 0
    if a.executor == "dask":
        try:
            import distributed  # noqa: F401
        except ImportError:
            return _err(f"{a.sweep}: --executor dask: needs Dask distributed (pip install 'cosim[dask]')")
        token = hashlib.sha256(str(out.absolute()).encode()).hexdigest()[:10]

        if a.quiet:  # the client's own warnings (a lost worker, a rescheduled task)
            import logging

            logging.getLogger("distributed").setLevel(logging.ERROR)

        def make(n: int):
            ex = DaskExecutor(a.scheduler, token=token)
            many = {w: n for w, n in ex.nthreads().items() if n > 1}
            if many and not a.quiet:
                print(f"note: {len(many)} Dask worker(s) have more than one thread; their runs take turns "
                      "(libsumo holds one simulation per process): start workers with --nthreads 1",
                      file=sys.stderr)
            return ex
    else:
        workers = a.workers or os.cpu_count() or 1

        def make(n: int):
            return ProcessExecutor(min(workers, n))
    try:
        r = run_sweep(sw, runs, out, make, resume=a.resume, quiet=a.quiet,
                      resolved_sweep=resolved_toml(sw, base_seed(sw, doc)))
    except SweepFolderError as e:
        return _err(str(e))
    except ExecutorError as e:
        return _err(f"{a.sweep}: --scheduler: {e}")
    if not a.quiet:
        parts = [f"{r.complete} complete"] + ([f"{r.failed} failed"] if r.failed else []) + \
                ([f"{r.not_run} not run"] if r.not_run else []) + ([f"{r.skipped} of them before"] if r.skipped else [])
        print(f"{sw.name}: {r.total} runs: {', '.join(parts)}; results in {r.out_dir}/ "
              f"({', '.join(r.files)}, runs/)")
    if r.interrupted:
        print(f"interrupted: complete runs are kept; `cosim sweep {a.sweep} --resume"
              f"{' --out ' + str(a.out) if a.out else ''}` finishes the rest", file=sys.stderr)
        return EXIT_INTERRUPTED
    if r.failed:
        print(f"error: {r.failed} run(s) failed; see the error column of {r.out_dir}/sweep.csv", file=sys.stderr)
        return EXIT_FAILED_RUNS
    return 0


def cmd_sweep_plot(a) -> int:
    from .plot import PlotError, plot_sweep
    from .table import read_table

    d = Path(a.dir)
    where = {}
    for w in a.where:
        k, eq, v = w.partition("=")
        if not eq:
            return _err(f"{d}: --where {w}: expected NAME=VALUE")
        if k in where:  # the later one would silently win
            return _err(f"{d}: --where {w}: {k} is already fixed (--where {k}={where[k]}); fix each parameter once")
        where[k] = v
    try:
        st = read_table(d)
    except FileNotFoundError:
        return _err(f"{d}: no sweep.parquet here (run `cosim sweep` first)")
    out = Path(a.out) if a.out else None
    if out is not None and out.suffix != ".png":
        return _err(f"{d}: --out {out}: must end in .png")
    try:
        p = plot_sweep(st.df, st.params, a.metric, a.x, by=a.by, where=where, replication=st.replication,
                       out_dir=out.parent if out else d, file=out.name if out else None, logx=a.logx, logy=a.logy,
                       title=a.title, name=st.name, keys=st.keys, groups=st.groups)
    except PlotError as e:
        return _err(f"{d}: {e}")
    print(p)
    return 0


def main(argv: list[str] | None = None) -> int:  # for tests and `python -m cosim.sweep.cli`
    p = argparse.ArgumentParser(prog="cosim")
    register(p.add_subparsers(dest="command", required=True))
    a = p.parse_args(argv)
    return a.func(a)


if __name__ == "__main__":
    sys.exit(main())

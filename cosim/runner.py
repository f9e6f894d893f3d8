"""Run a scenario: every variant in a worker process of its own (libsumo holds one simulation
per process), then merge the logs, write the summary and plot.

    from cosim.runner import run_scenario
    outcome = run_scenario(load("scenarios/paper_fig5.toml"), Path("results/paper_fig5"))
    outcome.summary, outcome.out_dir, outcome.signal, outcome.failed

Outputs in the results folder (docs/results.md), each written atomically:
  log.parquet (and/or log.csv), summary.json, scenario.toml (fully resolved), speed.png and
  gap.png (with plots), sumo/<variant>/cosim.add.xml (what SUMO was given),
  sumo/<variant>/sumo.log (SUMO's warnings, never printed raw: cosim.sumo.sumolog), and the marker
  .cosim (the list of what cosim wrote there; :mod:`cosim.outdir` has the folder rules).

The parts of a run:

* :func:`run_variant_to_parquet` is the unit of work: one variant, in the current process,
  streamed to ``part_dir/log.parquet``; every batch it logs also feeds the variant's summary
  accumulator, so the summary comes back with the result and no log is read back for it.
  A sweep maps the same function.
* :mod:`cosim.procs` starts the workers, forwards stop signals and makes the workers die with
  the parent.
* :func:`cosim.results.merge.merge_parts` streams the parts into the one log.

A run stopped by SIGINT/SIGTERM/SIGHUP still leaves a readable log and a summary with
"complete": false; a variant that fails (SUMO refuses it, its worker dies) is recorded with its
error while the other variants' results are kept.  The parent imports neither pandas nor
matplotlib unless it plots.
"""

from __future__ import annotations

import os
import platform
import shutil
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Callable, Sequence

from . import __version__
from .outdir import Output, OutputError, prepare, write_marker
from .pages import small_pages
from .prewarm import warm_parent
from .procs import Finished, StopSignals, Task, run_tasks
from .scenario.model import Scenario, lead_onset, resolved_toml

PARTS = ".parts"  # in the run's work folder: one sub-folder per variant
# What a worker imports; with fork the parent imports it once, before the workers start.  None of
# them imports pandas, which neither the parent nor a worker needs.
# The result modules each worker and then the parent import anyway: once, before the fork, instead
# of in each worker (0.05-0.1 s each, in every worker's start-up).  Not pyarrow.compute (about 40 ms):
# only an Array.cast imports it, and the merge reads its parts without one; the writer's string
# columns call arrow's take kernel through pyarrow._compute (4 ms) instead (cosim.results.writer._take;
# benchmarks/README.md, "Eighth session" and "Ninth session").
WORKER_MODULES = ("numpy", "pyarrow", "pyarrow._compute", "pyarrow.parquet", "cosim.results.writer",
                  "cosim.results.summary", "cosim.results.events", "cosim.results.comparison",
                  "cosim.results.string_summary", "cosim.analysis.string_stability", "cosim.sumo.bridge")


def _summary_accumulator():
    from .results.summary import SummaryAccumulator

    return SummaryAccumulator


def _warm_up(sc: Scenario):
    """The summary's warm-up: `scenario.warm_up` seconds, or the auto rule capped at the scenario's
    first scripted change (lead ramp, cut-in, host event, speed sign), which it must not swallow."""
    from .results.warmup import WarmUp

    if sc.warm_up is not None:
        return float(sc.warm_up)
    times = [lead_onset(sc)] if lead_onset(sc) is not None else []
    times += [c.at - c.lead_time for c in sc.cut_ins] + [e.t for e in sc.events] + [s.at for s in sc.signs]
    return WarmUp.auto(first_event=min(times, default=None))


class RunIOError(OSError):
    """Writing the results failed (a full disk, ...); the run's temporary files are gone."""


@dataclass(frozen=True)
class RunOutcome:
    summary: dict
    out_dir: Path  # where the results are (the .incomplete sibling when an old run was kept)
    signal: int | None  # the stop signal received, None when the run was not stopped
    failed: tuple[str, ...]  # variants that failed (not those interrupted)
    kept_old: Path | None = None  # an old results folder that held files of others (see cosim.outdir)

    @property
    def complete(self) -> bool:
        return bool(self.summary.get("complete"))


# --------------------------------------------------------------------------------- one variant


class _Tee:
    """The writer the bridge sees: each batch goes to the log writer and to every sink (the summary,
    the event detector, the comparison metrics).

    A sink keeps no view of a batch's arrays, only what it computes from them (or copies): once
    the log writer has written a batch (`buffered_rows` 0), cosim.logrows fills the same buffers
    with the next rows (tests/test_logrows.py runs a string through this tee)."""

    def __init__(self, writer, *sinks):
        self.writer, self.sinks = writer, sinks

    def append(self, columns) -> None:
        self.writer.append(columns)
        for s in self.sinks:
            s.add(columns)

    @property
    def buffered_rows(self) -> int:
        """The log writer's rows not yet written (cosim.logrows reuses a chunk's buffers at 0)."""
        return self.writer.buffered_rows


@small_pages()  # the part log's read-backs (host warnings, string metrics) make arrays of 4 MiB and more (cosim.pages)
def run_variant_to_parquet(sc: Scenario, variant: str, part_dir: str, gui: bool = False, *,
                           progress: Callable[[int, int], None] | None = None) -> dict:
    """Run one variant in this process and stream its log to ``part_dir/log.parquet``.

    Returns the bridge's VariantResult as a dict, plus ``"summary"`` (the variant's summary,
    computed while streaming), ``"interrupted"`` and ``"error"`` ("" when none; SUMO refusing
    the scenario is an error, not an exception).  `progress(k, n)` is called as steps go by."""
    from .results.comparison import TrafficMetrics
    from .results.events import EventDetector
    from .results.writer import LogWriter
    from .sumo.bridge import BridgeError, run_variant
    from .sumo.sumolog import LOG_NAME, read_warnings

    part = Path(part_dir)
    writer = LogWriter(part, formats=("parquet",), scratch=True)  # read back by the merge and the string metrics only
    acc = _summary_accumulator()(sc.step * sc.log_every, sc.step, warm_up=_warm_up(sc))
    events = EventDetector(variant)
    traffic = TrafficMetrics(sc.step * sc.log_every, all_traffic=sc.log_traffic == "all",
                             route_edges=_main_route(sc) if sc.log_traffic == "all" else ())
    out = {"variant": variant, "complete": False, "steps": 0, "collisions": [], "teleports": 0, "teleport_list": [],
           "hosts": [], "arrivals": [],
           "overrides": 0, "sumo_version": "", "error": "", "interrupted": False}
    try:
        try:
            out.update(asdict(run_variant(sc, sc.variant(variant), part, _Tee(writer, acc, events, traffic), gui=gui,
                                          progress=progress)))
        except BridgeError as e:
            out["error"] = str(e)
        except KeyboardInterrupt:  # stopped before the bridge's step loop could catch it
            out["interrupted"] = True
        out["interrupted"] = out["interrupted"] or (not out["complete"] and not out["error"])
    finally:
        writer.close(complete=bool(out["complete"]))
        hosts = out.get("hosts") or [f"host{i}" for i in range(sum(b.count for b in sc.variant(variant).blocks))]
        events.add_sumo(out["collisions"], out["teleport_list"], hosts, arrivals=out["arrivals"])
        events.write(part, complete=bool(out["complete"]), durable=False)  # a part: the merge writes the durable one
    out["summary"] = acc.finish(out["collisions"], out["teleports"], out["overrides"], bool(out["complete"]),
                                warnings=[w.as_dict() for w in sc.warnings] + _host_warnings(sc, variant, out, part),
                                sumo_warnings=read_warnings(part / LOG_NAME))
    out["summary"]["events"] = events.summary()
    out["summary"]["traffic"] = traffic.finish(out["summary"]["events"], arrivals=out["arrivals"],
                                               hosts=hosts)
    if sc.penetration is not None:  # which cars of the demand became the hosts (cosim.sumo.bridge._take_over)
        p = sc.penetration
        out["summary"]["penetration"] = {"rate": p.rate, "window": p.window, "margin": p.margin, "route": p.route,
                                         "eligible": p.eligible, "drawn": len(p.drawn),
                                         "hosts": len(out.get("hosts", [])),
                                         "taken_over": list(out.get("taken_over", []))}
    if sc.hosts.placement == "take_over":  # which cars of the demand became the string, and where (m along the route)
        out["summary"]["take_over"] = {"hosts": list(out.get("taken_over", [])),
                                       "start_m": list(out.get("start_m", []))}
    if out["steps"] and sc.ring is not None:  # a ring has no string behind a lead: its own entry instead
        from .results.ring_summary import variant_ring
        from .road.ring_traffic import start_distances

        try:
            ring = variant_ring(sc, part / "log.parquet", sc.variant(variant), start_distances(sc))
        except Exception as e:  # noqa: BLE001 - the metrics must never cost the variant its results
            ring = {"error": f"{type(e).__name__}: {e}".splitlines()[0]}
        if ring is not None:
            out["summary"]["ring"] = ring
    elif out["steps"]:
        from .results.string_summary import variant_string

        try:
            string = variant_string(sc, part / "log.parquet", variant)
        except Exception as e:  # noqa: BLE001 - the metrics must never cost the variant its results
            string = {"error": f"{type(e).__name__}: {e}".splitlines()[0]}
        if string is not None:
            out["summary"]["string"] = string
    return out


def _host_warnings(sc: Scenario, variant: str, out: dict, part: Path) -> list[dict]:
    """cosim.results.host_warnings: unscheduled Faults, hosts that never engage, collisions."""
    from .results.host_warnings import host_warnings, read_host_rows

    hosts = out.get("hosts") or [f"host{i}" for i in range(sum(b.count for b in sc.variant(variant).blocks))]
    try:
        return host_warnings(sc, sc.variant(variant), hosts, read_host_rows(part / "log.parquet"), out["collisions"])
    except Exception as e:  # noqa: BLE001 - a warning must never cost the variant its results
        return [{"key": "run", "message": f"host warnings not computed: {type(e).__name__}: {e}".splitlines()[0]}]


def _main_route(sc: Scenario) -> tuple[str, ...]:
    """The edges of the scenario's main route (for the speed spread on it), () when unknown."""
    if sc.ring is not None:
        return ()
    from .road.networks import network, network_size

    try:
        return tuple(network(sc.network, sc.zones, **network_size(sc)).main_route)
    except Exception:  # noqa: BLE001 - the metric is then left out, never the run
        return ()


# --------------------------------------------------------------------------------- progress


class Progress:
    """One progress line on stderr for all variants; silent when quiet.

    On a terminal the line is redrawn in place; otherwise (a log file, a pipe) a new line is
    printed whenever a variant starts stepping or passes a tenth of its steps.  A variant that
    has not started yet shows "-"."""

    def __init__(self, name: str, variants: Sequence[str], quiet: bool):
        self.name = name
        self.frac: dict[str, float | None] = {v: None for v in variants}
        self.quiet = quiet
        self.tty = sys.stderr.isatty()
        self._last_print = -1.0
        self._last_deciles: tuple = ()

    def update(self, variant: str, k: int, n: int) -> None:
        self.frac[variant] = k / n if n else 1.0
        if self.quiet:
            return
        now = time.monotonic()
        mean = sum(f or 0.0 for f in self.frac.values()) / len(self.frac)
        parts = "  ".join(f"{v} {'-' if f is None else f'{100 * f:3.0f}%':>4}" for v, f in self.frac.items())
        if self.tty:
            if now - self._last_print > 0.2 or mean >= 1.0:
                bar = "#" * int(30 * mean)
                print(f"\r{self.name} [{bar:<30}] {parts}", end="", file=sys.stderr, flush=True)
                self._last_print = now
        else:
            deciles = tuple(-1 if f is None else int(10 * f) for f in self.frac.values())
            if deciles != self._last_deciles:
                print(f"{self.name}: {parts}", file=sys.stderr, flush=True)
                self._last_deciles = deciles

    def close(self) -> None:
        if not self.quiet and self.tty:
            print(file=sys.stderr)


# --------------------------------------------------------------------------------- a whole run


@small_pages()  # the parent's merge and summary too (cosim.pages; forked workers inherit the setting)
def run_scenario(sc: Scenario, out_dir: Path, *, overwrite: bool = False, variants: Sequence[str] | None = None,
                 formats: Sequence[str] = ("parquet",), plot: bool = True, quiet: bool = False,
                 gui: bool = False, jobs: int | None = None) -> RunOutcome:
    """Run the scenario into `out_dir` (see the module doc).

    Raises :class:`cosim.outdir.OutputError` before anything is written when `out_dir` may not
    be written (:func:`cosim.outdir.prepare`), and :class:`RunIOError` when writing fails later
    (its temporary files deleted, an old run left as it was)."""
    names = list(variants) if variants else [v.name for v in sc.variants]
    resolved = resolved_toml(sc)  # before anything runs: a scenario that cannot be written back fails early
    started = time.time()
    with StopSignals() as stop:
        output = prepare(out_dir, overwrite=overwrite)
        try:
            done = _run_variants(sc, names, output, gui=gui, jobs=jobs, quiet=quiet, stop=stop)
            summary = _write_results(sc, names, done.results, output.work, formats=formats, plot=plot,
                                     resolved=resolved, started=started, stop=stop)
        except OSError as e:
            output.abort()
            raise RunIOError(e.errno, f"{out_dir}: cannot write the results: {e.strerror or e}") from None
        except BaseException:
            output.abort()
            raise
        failed = tuple(summary["failed"])
        success = summary["complete"] and not failed  # a signal during the merge does not undo a finished run
        try:
            final = output.commit(success)
        except OSError as e:
            raise RunIOError(e.errno, f"{out_dir}: cannot move the results into place: {e.strerror or e}") from None
    return RunOutcome(summary, final, stop.signum, failed, output.kept_old)


def _run_variants(sc: Scenario, names: list[str], output: Output, *, gui: bool, jobs: int | None, quiet: bool,
                  stop: StopSignals):
    parts = output.work / PARTS
    jobs = 1 if gui else max(1, min(jobs or os.cpu_count() or 1, len(names)))
    prog = Progress(sc.name, names, quiet)
    tasks = [Task(v, run_variant_to_parquet, (sc, v, str(parts / v), gui),
                  orphan_cleanup=(str(parts / v), str(parts), str(output.work))) for v in names]
    try:
        # quiet: no progress line, so the workers send none (a hundred messages each, every one waking
        # the parent on a core the workers step on)
        return run_tasks(tasks, jobs, stop=stop, preload=WORKER_MODULES, on_progress=None if quiet else prog.update,
                         warm=lambda: warm_parent(sc, names, gui))
    finally:
        prog.close()


def _variant_entry(sc: Scenario, name: str, fin: Finished | None) -> tuple[dict, bool]:
    """The summary of one variant, and whether it failed."""
    if fin is None:
        fin = Finished(name, None, "not run", interrupted=True)
    r = fin.value or {}
    entry = dict(r.get("summary") or _empty_summary(r))
    entry["complete"] = bool(r.get("complete"))
    entry["controller"] = sc.variant(name).controller
    entry["steps"] = int(r.get("steps", 0))
    error = fin.error or r.get("error", "")
    interrupted = fin.interrupted or bool(r.get("interrupted"))
    failed = bool(error) and not interrupted
    if error:
        entry["error"] = error
    if fin.traceback:
        entry["traceback"] = fin.traceback
    return entry, failed


def _empty_summary(r: dict) -> dict:
    from .results.writer import json_safe

    coll = json_safe(list(r.get("collisions", [])))
    return {"collisions": {"count": len(coll), "list": coll}, "teleports": int(r.get("teleports", 0)),
            "overrides": int(r.get("overrides", 0)), "hosts": {}}


def _write_results(sc: Scenario, names: list[str], results: dict[str, Finished], work: Path, *,
                   formats: Sequence[str], plot: bool, resolved: str, started: float, stop: StopSignals) -> dict:
    from .results.comparison import comparison_table
    from .results.events import FILE_NAME as EVENTS_FILE
    from .results.events import merge_events
    from .results.merge import merge_parts
    from .results.writer import write_json_atomic, write_text_atomic
    from .sumo.sumolog import LOG_NAME, read_warnings

    parts = work / PARTS
    per_variant, failed = {}, []
    for v in names:
        per_variant[v], bad = _variant_entry(sc, v, results.get(v))
        why = _unreadable(parts / v / "log.parquet")
        if why:  # keep the other variants: this one's log is dropped and the variant failed
            (parts / v / "log.parquet").unlink()
            per_variant[v]["error"] = "; ".join(filter(None, [per_variant[v].get("error", ""), why]))
            per_variant[v]["complete"], bad = False, True
        if bad:
            failed.append(v)
    complete = all(e["complete"] for e in per_variant.values())
    files: list[str] = []
    for v in names:  # what SUMO was given and what it said (sumo.log), beside the results
        given = sorted((parts / v).glob("*.xml")) + sorted((parts / v).glob(LOG_NAME))
        if "sumo_warnings" not in per_variant[v]:  # its worker died: what SUMO said is still in its log
            ws = read_warnings(parts / v / LOG_NAME)
            per_variant[v]["sumo_warnings"] = {"count": len(ws), "first": ws[:5]}
        for f in given if (parts / v).is_dir() else []:
            (work / "sumo" / v).mkdir(parents=True, exist_ok=True)
            os.replace(f, work / "sumo" / v / f.name)
            files.append(f"sumo/{v}/{f.name}")
    logs = merge_parts([parts / v / "log.parquet" for v in names], work, formats, complete=complete)
    logs.append(merge_events([parts / v / EVENTS_FILE for v in names], work, complete=complete))
    shutil.rmtree(parts, ignore_errors=True)  # absent when no worker started (a signal came first)
    top = [p.name for p in logs]
    write_text_atomic(work / "scenario.toml", resolved)
    results_of = [f.value for f in results.values() if f.value]
    sig = stop.signum
    summary = {
        "complete": complete,
        "scenario": sc.name,
        "scenario_file": str(sc.path),
        "seed": sc.seed,
        "step": sc.step,
        "plant_step": sc.plant_step,
        "duration": sc.duration,
        "wall_time": round(time.time() - started, 3),
        "cosim_version": __version__,
        "sumo_version": next((r["sumo_version"] for r in results_of if r.get("sumo_version")), ""),
        "python": platform.python_version(),
        "stopped_by": _signal_name(sig) if sig is not None else None,
        "failed": failed,
        "warnings": [w.as_dict() for w in sc.warnings],
        "variants": per_variant,
        "comparison": comparison_table(per_variant),
        "files": top,
    }
    if plot:
        top += _plot(sc, work, summary)
    summary["files"] = top + ["summary.json", "scenario.toml"]
    write_json_atomic(work / "summary.json", summary)
    write_marker(work, summary["files"] + files)
    return summary


def _plot(sc: Scenario, work: Path, summary: dict) -> list[str]:
    """The plots' file names.  A plot that fails for another reason than I/O costs a warning,
    never the run's results."""
    from .results.plots import plot_run
    from .results.writer import read_log

    df = read_log(work)
    if not len(df):
        return []
    try:  # the same function as `cosim plot` (string, ring, traffic plots from the summary)
        return [p.name for p in plot_run(work, df, f"{sc.name}: {sc.description}".strip(": "), summary=summary,
                                            traffic=bool(sc.route_files))]
    except OSError:
        raise
    except Exception as e:  # noqa: BLE001 - reported, the log and summary are still written
        print(f"warning: no plots: {type(e).__name__}: {e}".splitlines()[0], file=sys.stderr)
        return []


def _unreadable(part: Path) -> str:
    """Why a variant's part log cannot be merged ("" if it can, or if there is none)."""
    if not part.is_file():
        return ""
    import pyarrow as pa
    import pyarrow.parquet as pq

    try:
        pq.ParquetFile(part).metadata
    except (OSError, pa.ArrowException) as e:
        return f"its log cannot be read back: {e}".splitlines()[0]
    return ""


def _signal_name(signum: int) -> str:
    import signal

    try:
        return signal.Signals(signum).name
    except ValueError:
        return str(signum)


__all__ = ["OutputError", "Progress", "RunIOError", "RunOutcome", "run_scenario", "run_variant_to_parquet"]

"""Run a scenario: every variant in its own process (libsumo holds one simulation per process),
then merge the logs, summarise and plot.

    from cosim.runner import run_scenario
    summary = run_scenario(load("scenarios/paper_fig5.toml"), Path("results/paper_fig5"))

Outputs in the results folder, each written atomically:
  log.parquet (and/or log.csv), summary.json, scenario.toml (fully resolved),
  speed.png and gap.png (with plots), sumo/<variant>/cosim.add.xml (what SUMO was given).
A run interrupted with Ctrl-C still leaves a readable log and a summary with
"complete": false.  `run_variant_to_parquet` is the unit of work a Dask sweep maps.
"""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing as mp
import os
import platform
import queue as queue_mod
import shutil
import signal
import sys
import threading
import time
from dataclasses import asdict
from multiprocessing.managers import SyncManager
from pathlib import Path
from typing import Sequence

from . import __version__
from .scenario.model import Scenario, resolved_toml


def run_variant_to_parquet(sc: Scenario, variant: str, part_dir: str, gui: bool = False, q=None) -> dict:
    """Run one variant in this process and stream its log to part_dir/log.parquet.  Returns its result.

    q: an optional queue that receives (variant, step, n_steps) progress tuples.
    """
    from .results.writer import LogWriter
    from .sumo.bridge import BridgeError, run_variant

    def progress(k: int, n: int) -> None:
        if q is not None:
            q.put((variant, k, n))

    part = Path(part_dir)
    writer = LogWriter(part, formats=("parquet",))
    complete = False
    try:
        res = run_variant(sc, sc.variant(variant), part, writer, gui=gui, progress=progress)
        complete = res.complete
        return asdict(res)
    except BridgeError as e:
        return {"variant": variant, "complete": False, "steps": 0, "collisions": [], "teleports": 0,
                "overrides": 0, "sumo_version": "", "error": str(e)}
    finally:
        writer.close(complete=complete)


class Progress:
    """One progress line on stderr for all variants; silent when quiet."""

    def __init__(self, name: str, variants: Sequence[str], quiet: bool):
        self.name = name
        self.frac = {v: 0.0 for v in variants}
        self.quiet = quiet
        self.tty = sys.stderr.isatty()
        self._last_print = -1.0
        self._last_decile = -1

    def update(self, variant: str, k: int, n: int) -> None:
        self.frac[variant] = k / n if n else 1.0
        if self.quiet:
            return
        now = time.monotonic()
        mean = sum(self.frac.values()) / len(self.frac)
        parts = "  ".join(f"{v} {100 * f:3.0f}%" for v, f in self.frac.items())
        if self.tty:
            if now - self._last_print > 0.2 or mean >= 1.0:
                bar = "#" * int(30 * mean)
                print(f"\r{self.name} [{bar:<30}] {parts}", end="", file=sys.stderr, flush=True)
                self._last_print = now
        else:
            decile = int(10 * mean)
            if decile != self._last_decile:
                print(f"{self.name}: {parts}", file=sys.stderr, flush=True)
                self._last_decile = decile

    def close(self) -> None:
        if not self.quiet and self.tty:
            print(file=sys.stderr)


def run_scenario(sc: Scenario, out_dir: Path, *, variants: Sequence[str] | None = None,
                 formats: Sequence[str] = ("parquet",), plot: bool = True, quiet: bool = False,
                 gui: bool = False, jobs: int | None = None) -> dict:
    from .results.writer import (
        LogWriter,
        read_log,
        write_json_atomic,
        write_text_atomic,
    )

    names = list(variants) if variants else [v.name for v in sc.variants]
    resolved = resolved_toml(sc)  # before anything runs: a scenario that cannot be written back fails early
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    parts_root = out_dir / f".parts-{os.getpid()}"
    if parts_root.exists():
        shutil.rmtree(parts_root)
    jobs = 1 if gui else max(1, min(jobs or os.cpu_count() or 1, len(names)))
    prog = Progress(sc.name, names, quiet)
    started = time.time()
    results: dict[str, dict] = {}
    interrupted = False
    ctx = mp.get_context("spawn")
    manager = SyncManager(ctx=ctx)
    manager.start(signal.signal, (signal.SIGINT, signal.SIG_IGN))  # Ctrl-C must not kill the progress queue
    q = manager.Queue()
    stop = threading.Event()

    def pump() -> None:
        while not stop.is_set():
            try:
                v, k, n = q.get(timeout=0.1)
            except queue_mod.Empty:
                continue
            except (EOFError, OSError):
                return
            prog.update(v, k, n)

    pumper = threading.Thread(target=pump, daemon=True)
    pumper.start()
    try:
        with cf.ProcessPoolExecutor(max_workers=jobs, mp_context=ctx) as pool:
            futs = {pool.submit(run_variant_to_parquet, sc, v, str(parts_root / v), gui, q): v for v in names}
            pending = set(futs)
            while pending:
                try:
                    done, pending = cf.wait(pending, return_when=cf.FIRST_COMPLETED)
                except KeyboardInterrupt:
                    interrupted = True  # the workers got the same SIGINT and stop at their next step
                    continue
                for f in done:
                    v = futs[f]
                    try:
                        results[v] = f.result()
                    except Exception as e:  # a worker that died (e.g. interrupted while starting)
                        results[v] = {"variant": v, "complete": False, "steps": 0, "collisions": [],
                                      "teleports": 0, "overrides": 0, "sumo_version": "", "error": repr(e)}
    except KeyboardInterrupt:
        interrupted = True
    finally:
        stop.set()
        pumper.join(timeout=1.0)
        manager.shutdown()
        prog.close()

    errors = [r["error"] for r in results.values() if r.get("error") and not interrupted]
    if errors:
        shutil.rmtree(parts_root, ignore_errors=True)
        raise RunError(errors[0])

    try:
        # --- merge the parts into one log ---------------------------------------------------
        complete = (not interrupted) and all(r.get("complete") for r in results.values()) and len(results) == len(names)
        import pandas as pd
        import pyarrow.parquet as pq

        from .layout import COLUMN_NAMES
        from .results.summary import variant_summary

        dt_log = sc.step * sc.log_every
        per_variant = {}
        with LogWriter(out_dir, formats=formats) as w:
            for v in names:
                part = parts_root / v / "log.parquet"
                r = results.get(v, {})
                dv = pq.read_table(part).to_pandas() if part.exists() else None
                if dv is not None:
                    w.append(dv)
                per_variant[v] = variant_summary(dv if dv is not None else pd.DataFrame(columns=COLUMN_NAMES),
                                                 dt_log, r.get("collisions", []), r.get("teleports", 0),
                                                 r.get("overrides", 0))
                per_variant[v]["complete"] = bool(r.get("complete"))
                per_variant[v]["controller"] = sc.variant(v).controller
                add = parts_root / v / "cosim.add.xml"
                if add.exists():
                    (out_dir / "sumo" / v).mkdir(parents=True, exist_ok=True)
                    os.replace(add, out_dir / "sumo" / v / "cosim.add.xml")
            w_paths = w.close(complete=complete)
        sumo_version = next((r.get("sumo_version") for r in results.values() if r.get("sumo_version")), "")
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
            "sumo_version": sumo_version,
            "python": platform.python_version(),
            "variants": per_variant,
            "files": [p.name for p in w_paths],
        }
        write_text_atomic(out_dir / "scenario.toml", resolved)
        df = read_log(out_dir) if plot else None
        if plot and len(df):
            from .results.plots import plot_all

            summary["files"] += [p.name for p in plot_all(out_dir, df, f"{sc.name}: {sc.description}".strip(": "))]
        summary["files"] += ["summary.json", "scenario.toml"]
        write_json_atomic(out_dir / "summary.json", summary)
        for stale in ({"log.parquet", "log.csv", "speed.png", "gap.png"} - set(summary["files"])):
            (out_dir / stale).unlink(missing_ok=True)  # left by an earlier run with other options
    finally:
        shutil.rmtree(parts_root, ignore_errors=True)
    if interrupted:
        raise Interrupted(summary)
    return summary


class RunError(RuntimeError):
    """A variant could not run (SUMO refused the scenario)."""


class Interrupted(KeyboardInterrupt):
    def __init__(self, summary: dict):
        super().__init__("interrupted")
        self.summary = summary

"""Parameter sweeps (cosim.sweep): expansion against hand-computed runs, validation through the real
CLI, and real sweeps with libsumo on the process pool and on a Dask LocalCluster: identical run files,
failures recorded and retried, a worker killed with SIGKILL, and --resume after Ctrl-C.

The scenarios are short (2-10 s, the lag plant, 1-2 hosts) so that the whole file stays quick."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pyarrow.dataset as pads
import pyarrow.parquet as pq
import pytest

from cosim.scenario.schema import ScenarioError
from cosim.sweep import dataset as ds
from cosim.sweep.expand import KeyPathError, apply, build_runs, points
from cosim.sweep.spec import arange, from_dict, logspace, resolved_toml
from cosim.sweep.table import flatten, to_arrow

BASE = """
[scenario]
name = "sweep_base"
network = "motorway"
duration = {duration}
seed = 7

[hosts]
count = 2
plant = "lag"
speed_kmh = 50
set_speed_kmh = 60

[lead]
speed_kmh = 50
gap = 30.0
[[lead.profile]]
at = 1.0
speed_kmh = 40
accel = 1.5

[variants.edacc]
controller = "edacc"
"""


def base(tmp_path: Path, duration: float = 2.0) -> Path:
    f = tmp_path / "base.toml"
    f.write_text(BASE.format(duration=duration))
    return f


def sweep_file(tmp_path: Path, body: str, name: str = "t", base_name: str = "base.toml") -> Path:
    f = tmp_path / "sweep.toml"
    f.write_text(f'[sweep]\nname = "{name}"\nbase = "{base_name}"\n\n{body}')
    return f


def sweep_doc(tmp_path: Path, body: str):
    import tomllib

    base(tmp_path)
    f = sweep_file(tmp_path, body)
    return from_dict(tomllib.loads(f.read_text()), f)


def cosim(*args, timeout=600, **kw):
    return subprocess.run([sys.executable, "-m", "cosim", *map(str, args)], capture_output=True, text=True,
                          timeout=timeout, **kw)


# ------------------------------------------------------------------------------ expansion


def test_ranges_and_logspace_by_hand():
    assert arange(0.3, 1.5, 0.3) == [0.3, 0.6, 0.9, 1.2, 1.5]  # stop on the grid: included, no 0.8999999
    assert arange(0.0, 1.0, 0.3) == [0.0, 0.3, 0.6, 0.9]  # stop off the grid: left out
    assert arange(1, 7, 2) == [1, 3, 5, 7] and all(type(v) is int for v in arange(1, 7, 2))
    assert arange(1.5, 0.5, -0.5) == [1.5, 1.0, 0.5]
    assert logspace(0.01, 1.0, 3) == [0.01, 0.1, 1.0]
    assert logspace(1.0, 16.0, 5) == [1.0, 2.0, 4.0, 8.0, 16.0]
    assert logspace(2.0, 2.0, 1) == [2.0]


def test_grid_is_the_product_in_declaration_order(tmp_path):
    sw = sweep_doc(tmp_path, """
[[param]]
key = "variants.edacc.params.time_headway"
name = "h"
values = [0.5, 1.0]
[[param]]
key = "hosts.count"
range = {start = 1, stop = 3, step = 1}
""")
    ids = [p.run_id for p in points(sw, None)]
    assert ids == ["h=0.5/count=1", "h=0.5/count=2", "h=0.5/count=3",
                   "h=1.0/count=1", "h=1.0/count=2", "h=1.0/count=3"]


def test_zip_groups_and_grid_together(tmp_path):
    # a and b zipped (group g), crossed with c; the group sits where its first member is declared
    sw = sweep_doc(tmp_path, """
[[param]]
key = "hosts.count"
name = "n"
values = [1, 2]
group = "g"
[[param]]
key = "lead.gap"
name = "c"
values = [20.0, 30.0]
[[param]]
key = "variants.edacc.params.time_headway"
name = "h"
values = [0.8, 1.6]
group = "g"
""")
    got = [p.values for p in points(sw, None)]
    assert got == [(("n", 1), ("c", 20.0), ("h", 0.8)), (("n", 1), ("c", 30.0), ("h", 0.8)),
                   (("n", 2), ("c", 20.0), ("h", 1.6)), (("n", 2), ("c", 30.0), ("h", 1.6))]
    # unequal lengths in one group are an error naming the parameter
    with pytest.raises(ScenarioError, match=r"param\[1\]: has 3 values but param\[0\]"):
        sweep_doc(tmp_path, """
[[param]]
key = "hosts.count"
values = [1, 2]
group = "g"
[[param]]
key = "lead.length"
values = [1.0, 2.0, 3.0]
group = "g"
""")


def test_replications_get_distinct_seeds_innermost(tmp_path):
    sw = sweep_doc(tmp_path, """
[[param]]
key = "hosts.count"
values = [1, 2]
[replications]
count = 3
seed = 100
""")
    runs = build_runs(sw)
    assert [r.run_id for r in runs] == [f"count={n}/seed={s}" for n in (1, 2) for s in (100, 101, 102)]
    assert [r.scenario.seed for r in runs] == [100, 101, 102] * 2
    assert [r.scenario.hosts.count for r in runs] == [1, 1, 1, 2, 2, 2]
    # without a seed the replications start at the base scenario's seed (7)
    sw2 = sweep_doc(tmp_path, "[replications]\ncount = 2\n")
    assert [r.scenario.seed for r in build_runs(sw2)] == [7, 8]
    assert "seed = 7" in resolved_toml(sw2, 7)


def test_values_reach_the_validated_scenario(tmp_path):
    sw = sweep_doc(tmp_path, """
[[param]]
key = "variants.*.params.time_headway"
name = "h"
logspace = {start = 0.5, stop = 2.0, num = 3}
[[param]]
key = "lead.speed"
name = "v_lead"
values = [12.0]
""")
    runs = build_runs(sw)
    assert [r.scenario.variant("edacc").params.time_headway for r in runs] == [0.5, 1.0, 2.0]
    # lead.speed (m/s) replaced the base's lead.speed_kmh instead of clashing with it
    assert all(r.scenario.lead.profile.v0 == 12.0 for r in runs)
    assert all("speed_kmh" not in r.scenario.raw["lead"] for r in runs)


def test_apply_dotted_keys():
    doc = {"a": {"b": 1, "s_kmh": 36}, "arr": [{"x": 1}, {"x": 2}], "v": {"p": {"k": 1}, "q": {"k": 2}}}
    apply(doc, (("a", None), ("b", None)), 5)
    apply(doc, (("a", None), ("s", None)), 10.0)
    apply(doc, (("arr", "1"), ("x", None)), 9)
    apply(doc, (("v", None), ("*", None), ("k", None)), 0)
    apply(doc, (("new", None), ("t", None)), "z")
    assert doc == {"a": {"b": 5, "s": 10.0}, "arr": [{"x": 1}, {"x": 9}], "v": {"p": {"k": 0}, "q": {"k": 0}},
                   "new": {"t": "z"}}
    with pytest.raises(KeyPathError, match=r"arr\[2\]: the base scenario's array has 2"):
        apply(doc, (("arr", "2"), ("x", None)), 1)
    with pytest.raises(KeyPathError, match="a.b is not a table"):
        apply(doc, (("a", None), ("b", None), ("c", None)), 1)


def test_partition_values_are_formatted_stably():
    assert [ds.format_value(v) for v in (0.5, 1.0, 1e-05, 3, True, "edacc", -0.25)] == \
        ["0.5", "1.0", "1e-05", "3", "true", "edacc", "-0.25"]
    for bad in ("a/b", "_x", ".x", "a b", "50%", float("nan")):
        with pytest.raises(ValueError):
            ds.format_value(bad)


def test_flatten_keeps_scalars_and_drops_lists():
    s = {"variants": {"edacc": {"hosts": {"host0": {"min_gap": 3.5, "at": {"min_gap": {"t": 1.0}}}},
                                "collisions": {"count": 0, "list": []},
                                "string": {"worst": {"accel_l2_ratio": 1.2}, "pairs": [{"x": 1}],
                                           "string_stable": False}}}}
    assert flatten(s) == {"variants.edacc.hosts.host0.min_gap": 3.5, "variants.edacc.hosts.host0.at.min_gap.t": 1.0,
                          "variants.edacc.collisions.count": 0, "variants.edacc.string.worst.accel_l2_ratio": 1.2,
                          "variants.edacc.string.string_stable": False}
    t = to_arrow([{"a": 1, "b": None, "c": "x"}, {"a": 2.5, "b": None, "c": 3}])
    assert str(t.schema.field("a").type) == "double" and str(t.schema.field("c").type) == "string"


def test_merge_keeps_every_variant_in_order(tmp_path):
    # a run's variants go into one part-0.parquet, in the scenario's order, marked complete
    import numpy as np

    from cosim.layout import COLUMNS
    from cosim.results.writer import COMPLETE_KEY, LogWriter
    from cosim.sweep.execute import _merge

    parts = []
    for i, name in enumerate(("edacc", "acc")):
        cols = {c.name: (np.full(3, name) if c.name == "variant" else
                         np.arange(3) * 0.1 + i if c.kind == "float" else
                         np.full(3, "x") if c.kind == "str" else
                         np.zeros(3, bool) if c.kind == "bool" else np.zeros(3, int)) for c in COLUMNS}
        with LogWriter(tmp_path / name) as w:
            w.append(cols)
        parts.append(tmp_path / name / "log.parquet")
    _merge(parts, tmp_path / "part-0.parquet")
    f = pq.ParquetFile(tmp_path / "part-0.parquet")
    t = f.read().to_pandas()
    assert list(t["variant"]) == ["edacc"] * 3 + ["acc"] * 3 and list(t["t"]) == [0.0, 0.1, 0.2, 1.0, 1.1, 1.2]
    assert f.metadata.metadata[COMPLETE_KEY.encode()] == b"true"
    assert sorted(x.name for x in tmp_path.iterdir()) == ["acc", "edacc", "part-0.parquet"]


def test_plot_rules(tmp_path):
    from cosim.sweep.plot import PlotError, metric_column, plot_sweep

    rows = [{"run": i, "run_id": f"r{i}", "h": h, "g": 5 + 25 * h, "tau": tau, "seed": s, "status": "complete",
             "variants.edacc.string.worst.accel_l2_ratio": 1.5 - h + tau, "variants.edacc.string.string_stable": h > tau,
             "variants.acc.string.worst.accel_l2_ratio": 2.0}
            for i, (h, tau, s) in enumerate((h, tau, s) for h in (0.5, 1.0) for tau in (0.3, 0.5) for s in (1, 2))]
    df = pd.DataFrame(rows)
    params = ("h", "g", "tau", "seed")
    cols = [c for c in df.columns if c not in params]
    assert metric_column(cols, "edacc.string.worst.accel_l2_ratio") == "variants.edacc.string.worst.accel_l2_ratio"
    with pytest.raises(PlotError, match="matches 2 columns"):
        metric_column(cols, "string.worst.accel_l2_ratio")
    with pytest.raises(PlotError, match="no column 'nope'"):
        metric_column(cols, "nope")
    kw = {"replication": "seed", "out_dir": tmp_path, "groups": {"h": "hg", "g": "hg"}}
    # g is zipped with h: it moves with x; tau is free and must be fixed or drawn as lines
    with pytest.raises(PlotError, match="parameter 'tau' also varies"):
        plot_sweep(df, params, "edacc.string.worst.accel_l2_ratio", "h", **kw)
    with pytest.raises(PlotError, match="parameter 'g' also varies"):
        plot_sweep(df, params, "edacc.string.worst.accel_l2_ratio", "h", by="tau", **{**kw, "groups": {}})
    p = plot_sweep(df, params, "edacc.string.worst.accel_l2_ratio", "h", by="tau", **kw)
    q = plot_sweep(df, params, "edacc.string.string_stable", "h", where={"tau": "0.3"}, file="v.png", **kw)
    assert p.name == "variants_edacc_string_worst_accel_l2_ratio_vs_h.png" and q.name == "v.png"
    assert p.read_bytes()[:4] == q.read_bytes()[:4] == b"\x89PNG"
    with pytest.raises(PlotError, match="no complete run matches"):
        plot_sweep(df, params, "edacc.string.string_stable", "h", where={"tau": 0.9}, **kw)


def test_shipped_sweep_validates():
    root = Path(__file__).resolve().parents[1]
    p = cosim("sweep", root / "scenarios" / "sweeps" / "headway_lag.toml", "--dry-run")
    assert p.returncode == 0, p.stderr
    assert "18 run(s)" in p.stdout and "runs/h=1.6/lead_gap=45.0/tau=0.8" in p.stdout


# ------------------------------------------------------------------------------ validation (real CLI)


def test_bad_runs_are_named_one_line_each_exit_2(tmp_path):
    base(tmp_path)
    f = sweep_file(tmp_path, """
[[param]]
key = "hosts.count"
values = [1, 0, -1]
[[param]]
key = "scenario.duration"
values = [2.0, 2.05]
""")
    p = cosim("sweep", f, "--out", tmp_path / "o")
    assert p.returncode == 2 and "Traceback" not in p.stderr
    lines = p.stderr.strip().splitlines()
    # runs 1, 3 (duration 2.05 s), 2, 4, 5: every bad run, each on one line naming the run and the key
    assert lines[0] == f"error: {f.resolve()}: run 1 (count=1/duration=2.05): scenario.duration: must be a whole " \
                       "number of steps of 0.1 s"
    # (the problem's wording is the scenario validator's; the sweep adds the run and its values)
    assert any(ln.startswith(f"error: {f.resolve()}: run 2 (count=0/duration=2.0): hosts.count: must be ")
               and ln.endswith("got 0") for ln in lines)
    assert len(lines) == 5 and all(ln.startswith(f"error: {f.resolve()}: run ") for ln in lines)
    assert not (tmp_path / "o").exists()


def in_process(capsys, *args) -> tuple[int, str, str]:
    """The CLI's main() in this process (the same code path as the command, without its start-up)."""
    from cosim.cli import main

    code = main([str(a) for a in args])
    out = capsys.readouterr()
    return code, out.out, out.err


def test_sweep_file_errors_exit_2(tmp_path, capsys):
    base(tmp_path)
    cases = [
        ('[[param]]\nkey = "hosts.count"\nvalue = [1]\n', "param[0].value: unknown key"),
        ('[[param]]\nkey = "hosts.count"\n', "param[0]: give exactly one of values, range, logspace"),
        ('[[param]]\nkey = "hosts.gap"\nvalues = [1.0]\n',
         "param[0].name: 'gap' (the last segment of 'hosts.gap'; set `name` to choose another) is a column of the log"),
        ('[[param]]\nkey = "hosts.count"\nrange = {start = 1, stop = 3, step = -1}\n', "param[0].range: step -1"),
        ('[[param]]\nkey = "scenario.seed"\nvalues = [1]\n[replications]\ncount = 2\n',
         "param[0].key: 'scenario.seed' receives the replications' seeds"),
        ('[[param]]\nkey = "hosts.count"\nvalues = [1]\n[[plot]]\nmetric = "m"\nx = "h"\n',
         "plot[0].x: 'h' is not a parameter of the sweep"),
        ('[[param]]\nkey = "variants.edacc.controller"\nname = "ctrl"\nvalues = ["edacc", "a/b"]\n',
         "param[0].values[1]: 'a/b' cannot name a partition folder"),
        ('[[param]]\nkey = "hosts.count"\nvalues = [1, 2, 1]\n', "param[0].values: 1 appears twice (values 0 and 2)"),
    ]
    for body, expected in cases:
        code, _, err = in_process(capsys, "sweep", sweep_file(tmp_path, body), "--dry-run")
        assert code == 2 and expected in err and err.count("\n") == 1, (body, err)
    code, _, err = in_process(capsys, "sweep", sweep_file(tmp_path, '[[param]]\nkey = "hosts.count"\nvalues = [1]\n',
                                                          base_name="nope"), "--dry-run")
    assert code == 2 and "sweep.base: 'nope': no such file beside the sweep file, and no shipped" in err
    code, _, err = in_process(capsys, "sweep", sweep_file(tmp_path, '[[param]]\nkey = "hosts.count"\nvalues = [1]\n'),
                              "--executor", "dask")
    assert code == 2 and "--executor dask: needs --scheduler ADDRESS" in err


def test_dry_run_lists_the_runs_and_writes_nothing(tmp_path):
    base(tmp_path)
    f = sweep_file(tmp_path, """
[[param]]
key = "variants.edacc.params.time_headway"
name = "h"
values = [0.5, 1.5]
[replications]
count = 2
seed = 3
""")
    p = cosim("sweep", f, "--dry-run", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    rows = [ln.split() for ln in p.stdout.splitlines() if ln[:1].isdigit()]
    assert rows == [["0", "0.5", "3", "runs/h=0.5/seed=3"], ["1", "0.5", "4", "runs/h=0.5/seed=4"],
                    ["2", "1.5", "3", "runs/h=1.5/seed=3"], ["3", "1.5", "4", "runs/h=1.5/seed=4"]]
    assert sorted(x.name for x in tmp_path.iterdir()) == ["base.toml", "sweep.toml"]


# ------------------------------------------------------------------------------ real sweeps (libsumo)

SMALL = """
[[param]]
key = "variants.edacc.params.time_headway"
name = "h"
values = [0.8, 1.6]
[replications]
count = 2
seed = 1
[[plot]]
metric = "hosts.host1.min_gap"
x = "h"
"""


def run_files(out: Path) -> dict[str, bytes]:
    root = out / ds.RUNS
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    """The small sweep run once on a process pool of 2 workers."""
    d = tmp_path_factory.mktemp("small")
    base(d)
    f = sweep_file(d, SMALL)
    p = cosim("sweep", f, "--out", d / "pool2", "--workers", 2)
    return d, f, p


@pytest.mark.sumo
def test_small_sweep_on_the_process_pool(small):
    d, _, p = small
    out = d / "pool2"
    assert p.returncode == 0, p.stderr
    assert "4/4 runs" in p.stderr and "left" in p.stderr  # progress counts runs, with the time left
    # the dataset: hive partitions readable by pandas, pyarrow.dataset and Dask
    df = pd.read_parquet(out / "runs")
    assert len(df) == 4 * 20 * 3  # runs x logged steps (2 s / 0.1 s) x vehicles (2 hosts + lead)
    assert sorted(df["h"].astype(str).unique()) == ["0.8", "1.6"] and sorted(df["seed"].astype(str).unique()) == ["1", "2"]
    t = pads.dataset(out / "runs", partitioning="hive").to_table()
    assert t.num_rows == len(df) and {"h", "seed", "variant", "d_des"} <= set(t.column_names)
    dd = pytest.importorskip("dask.dataframe")
    assert len(dd.read_parquet(str(out / "runs")).compute()) == len(df)
    # each partition's hosts keep d_des = d0 + h v with that partition's h (d0 = 5 m, ControllerParams)
    hosts = df[df.role == "host"]
    for h, g in hosts.groupby(hosts["h"].astype(str), observed=True):
        assert (g["d_des"] - 5.0 - float(h) * g["v"]).abs().max() < 1e-9
    # the sweep table: one row per run, parameters, status, wall time, flattened summary
    tab = pd.read_parquet(out / "sweep.parquet")
    assert list(tab["run_id"]) == ["h=0.8/seed=1", "h=0.8/seed=2", "h=1.6/seed=1", "h=1.6/seed=2"]
    assert list(tab["h"]) == [0.8, 0.8, 1.6, 1.6] and list(tab["seed"]) == [1, 2, 1, 2]
    assert (tab["status"] == "complete").all() and (tab["attempts"] == 1).all() and (tab["wall_time"] > 0).all()
    assert "variants.edacc.hosts.host1.min_gap" in tab and len(pd.read_csv(out / "sweep.csv")) == 4
    assert (out / "variants_edacc_hosts_host1_min_gap_vs_h.png").stat().st_size > 1000
    # the resolved sweep beside the results gives the same runs
    again = cosim("sweep", out / "sweep.toml", "--dry-run")
    assert again.returncode == 0 and again.stdout.count("runs/h=") == 4
    # nothing in a run's files names the time or the worker
    summary = json.loads((out / "runs" / "h=0.8" / "seed=1" / ds.SUMMARY).read_text())
    assert "wall_time" not in json.dumps(summary) and summary["parameters"] == {"h": 0.8, "seed": 1}
    assert sorted(os.listdir(out / "runs" / "h=0.8" / "seed=1")) == sorted(ds.RUN_FILES)


@pytest.mark.sumo
def test_a_run_matches_the_same_scenario_run_alone(small, tmp_path):
    # the sweep's run h=1.6/seed=2 against `cosim run` of its resolved scenario: same log, same metrics
    d, _, _ = small
    run = d / "pool2" / "runs" / "h=1.6" / "seed=2"
    p = cosim("run", run / ds.SCENARIO, "--out", tmp_path / "single", "--quiet", "--no-plot")
    assert p.returncode == 0, p.stderr
    single = pd.read_parquet(tmp_path / "single" / "log.parquet")
    # (pandas.read_parquet of the file alone would add the partition columns h and seed from its path)
    pd.testing.assert_frame_equal(pq.ParquetFile(run / ds.PART).read().to_pandas(), single)
    alone = json.loads((tmp_path / "single" / "summary.json").read_text())["variants"]["edacc"]
    tab = pd.read_parquet(d / "pool2" / "sweep.parquet").set_index("run_id")
    for k in ("min_gap", "min_accel", "rms_accel"):
        assert tab.loc["h=1.6/seed=2", f"variants.edacc.hosts.host1.{k}"] == alone["hosts"]["host1"][k]


@pytest.mark.sumo
def test_sweep_plot_command(small, tmp_path, capsys):
    d, _, _ = small
    p = cosim("sweep-plot", d / "pool2", "--metric", "host0.max_accel", "--x", "h", "--out", tmp_path / "a.png")
    assert p.returncode == 0, p.stderr
    assert (tmp_path / "a.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    code, _, err = in_process(capsys, "sweep-plot", d / "pool2", "--metric", "no_such_metric", "--x", "h")
    assert code == 2 and err.startswith("error: ") and "no column 'no_such_metric'" in err


@pytest.mark.sumo
def test_run_files_are_bit_identical_with_1_worker_and_on_dask(small):
    d, f, p = small
    assert p.returncode == 0, p.stderr
    reference = run_files(d / "pool2")
    assert len(reference) == 4 * len(ds.RUN_FILES)
    p1 = cosim("sweep", f, "--out", d / "pool1", "--workers", 1, "--quiet")
    assert p1.returncode == 0 and p1.stderr == "", p1.stderr
    assert run_files(d / "pool1") == reference

    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address=None) as cluster:
        pd_ = cosim("sweep", f, "--out", d / "dask", "--executor", "dask", "--scheduler", cluster.scheduler_address,
                    "--quiet")
    assert pd_.returncode == 0, pd_.stderr
    assert run_files(d / "dask") == reference
    tab = pd.read_parquet(d / "dask" / "sweep.parquet")
    assert (tab["status"] == "complete").all()


@pytest.mark.sumo
def test_failed_run_and_killed_worker_are_recorded_and_retried(tmp_path):
    # SUMO's own ACC model refuses to insert host1 at hosts.gap = 5 m (runs 0, 1; a gap below what
    # SUMO inserts cosim's hosts at is refused before the sweep starts); the worker of run 3 is killed
    base(tmp_path, duration=10.0)
    (tmp_path / "base.toml").write_text((tmp_path / "base.toml").read_text().replace(
        'controller = "edacc"', 'controller = "sumo-acc"'))
    f = sweep_file(tmp_path, """
[[param]]
key = "hosts.gap"
name = "host_gap"
values = [5.0, 40.0, 60.0]
[[param]]
key = "variants.edacc.params.time_headway"
name = "h"
values = [0.8, 1.2]
""")
    out = tmp_path / "o"
    proc = subprocess.Popen([sys.executable, "-m", "cosim", "sweep", f, "--out", out, "--workers", "2"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    pid_file = out / ds.PARTIAL / "3-a1" / ".worker"
    killed, t0 = None, time.monotonic()
    while killed is None and time.monotonic() - t0 < 120 and proc.poll() is None:
        try:
            killed = int(pid_file.read_text().strip().split(":")[1])
        except (OSError, ValueError, IndexError):
            time.sleep(0.005)
            continue
        os.kill(killed, signal.SIGKILL)
    _, stderr = proc.communicate(timeout=300)
    assert killed is not None, stderr
    assert proc.returncode == 1, stderr  # some runs failed for good
    tab = pd.read_parquet(out / "sweep.parquet").set_index("run")
    assert list(tab["status"]) == ["failed", "failed", "complete", "complete", "complete", "complete"]
    for i in (0, 1):  # SUMO's refusal: recorded with its error, tried twice
        assert tab.loc[i, "attempts"] == 2 and "could not insert" in tab.loc[i, "error"]
    journal = [json.loads(ln) for ln in (out / ds.JOURNAL).read_text().splitlines()]
    died = [r for r in journal if r["worker_died"]]
    assert [r["index"] for r in died] == [3] and "worker process died" in died[0]["error"]
    assert tab.loc[3, "attempts"] == 2 and "worker process died" in tab.loc[3, "retried_after"]
    assert (tab.loc[[2, 4, 5], "attempts"] == 1).all()
    assert "failed, will retry" in stderr
    # the other runs are whole, the failed ones left nothing, no attempt is left half-written
    assert sorted(str(p.relative_to(out / "runs")) for p in (out / "runs").glob("*/*")) == \
        ["host_gap=40.0/h=0.8", "host_gap=40.0/h=1.2", "host_gap=60.0/h=0.8", "host_gap=60.0/h=1.2"]
    assert not any((out / ds.PARTIAL).iterdir())


@pytest.mark.sumo
def test_resume_after_ctrl_c_finishes_the_rest(tmp_path):
    base(tmp_path, duration=3.0)
    f = sweep_file(tmp_path, """
[[param]]
key = "variants.edacc.params.time_headway"
name = "h"
range = {start = 0.8, stop = 1.5, step = 0.1}
""")
    out = tmp_path / "o"
    proc = subprocess.Popen([sys.executable, "-m", "cosim", "sweep", f, "--out", out, "--workers", "2"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    journal = out / ds.JOURNAL
    t0 = time.monotonic()
    while time.monotonic() - t0 < 120 and proc.poll() is None:
        if journal.exists() and journal.read_text().count('"complete"') >= 2:
            break
        time.sleep(0.02)
    os.killpg(proc.pid, signal.SIGINT)  # Ctrl-C in a terminal: the whole process group
    _, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130, stderr
    assert "--resume" in stderr and "Traceback" not in stderr
    tab = pd.read_parquet(out / "sweep.parquet")
    done = set(tab.loc[tab.status == "complete", "run_id"])
    assert 2 <= len(done) < 8 and set(tab.status) <= {"complete", "not run"}
    first = {rid: os.stat(out / "runs" / rid / ds.PART) for rid in done}
    # taking a sweep folder up again needs --resume; a foreign folder is refused
    p = cosim("sweep", f, "--out", out, "--quiet")
    assert p.returncode == 2 and "holds a sweep already; add --resume" in p.stderr
    (tmp_path / "foreign").mkdir()
    (tmp_path / "foreign" / "notes.txt").write_text("mine")
    p = cosim("sweep", f, "--out", tmp_path / "foreign", "--resume", "--quiet")
    assert p.returncode == 2 and "not a cosim sweep folder" in p.stderr
    assert (tmp_path / "foreign" / "notes.txt").read_text() == "mine"

    p = cosim("sweep", f, "--out", out, "--resume", "--quiet")
    assert p.returncode == 0, p.stderr
    tab = pd.read_parquet(out / "sweep.parquet")
    assert (tab.status == "complete").all() and len(tab) == 8
    assert list(tab["h"]) == [0.8, 0.9, 1.0, 1.1, 1.2, 1.3, 1.4, 1.5]
    for rid, st in first.items():  # the complete runs were not redone
        now = os.stat(out / "runs" / rid / ds.PART)
        assert (now.st_ino, now.st_mtime_ns) == (st.st_ino, st.st_mtime_ns)
    completions = [json.loads(ln)["run"] for ln in journal.read_text().splitlines() if '"complete"' in ln]
    assert sorted(completions) == sorted(tab["run_id"])  # each run completed exactly once


def test_shipped_headway_lag_crosses_one_as_docs_sweeps_says(tmp_path):
    """docs/sweeps.md: the worst ratio crosses 1 between h = 0.6 and 0.8 s for tau = 0.3 s and between
    1.4 and 1.6 s for tau = 0.8 s (at or below h = 2 tau). That needs the ideal radar of the analytic
    boundary: with the nominal radar (latency, filter) tau = 0.8 never got below 1 (1.12 at h = 1.6)."""
    root = Path(__file__).resolve().parents[1]
    shipped = root / "scenarios" / "sweeps" / "headway_lag_base.toml"
    (tmp_path / "base.toml").write_text(shipped.read_text())
    f = sweep_file(tmp_path, """
[[param]]
key = "variants.edacc.params.time_headway"
name = "h"
values = [0.6, 0.8, 1.4, 1.6]
group = "h"
[[param]]
key = "lead.gap"
name = "lead_gap"
values = [20.0, 25.0, 40.0, 45.0]
group = "h"
[[param]]
key = "hosts.tau"
name = "tau"
values = [0.3, 0.8]
""")
    # 8 runs, of which four bracket the two crossings
    p = cosim("sweep", f, "--out", tmp_path / "o", "--quiet", "--workers", "1")
    assert p.returncode == 0, p.stderr
    t = pd.read_parquet(tmp_path / "o" / "sweep.parquet")
    r = {(row.h, row.tau): row["variants.edacc.string.worst.accel_l2_ratio"] for _, row in t.iterrows()}
    assert r[(0.6, 0.3)] > 1.0 > r[(0.8, 0.3)]
    assert r[(1.4, 0.8)] > 1.0 > r[(1.6, 0.8)]


def test_a_typo_in_a_param_key_is_one_line_naming_the_param(tmp_path):
    base(tmp_path)
    for typo, name, said in (("hosts.taus", "tau", "unknown key (did you mean 'tau'?)"),
                             ("lead.profile[*].speeed", "ps", "unknown key (did you mean 'speed'?)"),
                             ("variants.*.params.time_headwy", "h", "unknown controller parameter")):
        f = sweep_file(tmp_path, f"""
[[param]]
key = "scenario.duration"
values = [2.0, 3.0, 4.0]
[[param]]
key = "{typo}"
name = "{name}"
values = [0.3, 0.5]
""")
        p = cosim("sweep", f, "--dry-run")
        assert p.returncode == 2 and "Traceback" not in p.stderr
        lines = p.stderr.strip().splitlines()  # 6 runs with the same problem: one line, not 6
        assert len(lines) == 1, lines
        assert lines[0].startswith(f"error: {f}: param[1].key: '{typo}': {said}"), lines[0]

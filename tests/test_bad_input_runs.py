"""Bad input a careless user gives `cosim run`, `cosim validate` and `cosim sweep` (issue 9, second
review): every case exits 2 with one line `error: ...` naming the file or the option and the key, no
traceback, nothing written, and validate agrees with run where the input is a scenario.

* checks that need the network: a closed lane the road does not have, route files that are empty,
  not XML, or name an unknown edge, initial gaps SUMO cannot insert at, a SUMO output file in a
  folder that does not exist, `--end` in sumo.extra_args, an option that makes the dry start crawl;
* options: a repeated --variant (or sweep-plot --where), an empty --out, paths that are not UTF-8
  (--out, the scenario file, the working directory);
* sweeps: unsafe names, a range of a billion values (counted, not expanded);
* the dry start of SUMO: SIGINT stops it promptly (130), SIGKILL of cosim leaves no sumo behind.
"""

from __future__ import annotations

import concurrent.futures as cf
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from test_bad_input import BASE, ROOT, Case, _cosim, _write, add, after, sub

LONG_ROUTE = '<routes>\n  <route id="r" edges="mw0 nope"/>\n</routes>\n'

SCENARIO_CASES: list[Case] = [
    Case("closed-lane-unknown-edge", add('[sumo]\nclosed_lanes = ["nope_0"]'), "sumo.closed_lanes[0]",
         "'nope_0' is not a lane of motorway"),
    Case("closed-lane-index-missing", add('[sumo]\nclosed_lanes = ["mw1_5"]'), "sumo.closed_lanes[0]",
         "edge 'mw1' has 3 lane(s)"),
    Case("closed-lane-no-index", add('[sumo]\nclosed_lanes = ["mw1"]'), "sumo.closed_lanes[0]", "EDGE_INDEX"),
    Case("route-file-empty", add('[traffic]\nroute_files = ["empty.rou.xml"]'), "traffic.route_files[0]",
         "is empty"),
    Case("route-file-not-xml", add('[traffic]\nroute_files = ["text.rou.xml"]'), "traffic.route_files[0]",
         "not a valid XML route file"),
    Case("route-file-unknown-edge", add('[traffic]\nroute_files = ["edge.rou.xml"]'), "traffic.route_files[0]",
         "names edge 'nope'"),
    Case("route-file-trip-unknown-edge", add('[traffic]\nroute_files = ["trip.rou.xml"]'),
         "traffic.route_files[0]", "<trip to=...> names edge 'gone'"),
    Case("gap-zero", after("[hosts]", "gap = 0.0"), "hosts.gap", "too small for SUMO to insert host1"),
    Case("gap-half-metre", after("[hosts]", "gap = 0.5"), "hosts.gap", "needs more than 3.50 m"),
    Case("gap-one-metre", after("[hosts]", "gap = 1.0"), "hosts.gap", "needs more than 3.50 m"),
    Case("gap-at-the-bound", after("[hosts]", "gap = 3.5"), "hosts.gap", "needs more than 3.50 m"),  # measured: refused
    Case("gap-1500-hosts", sub("count = 2", "count = 1500").replace("[hosts]\n", "[hosts]\ngap = 0.5\n"),
         "hosts.gap", "too small"),
    Case("lead-gap-too-small", after("[lead]", "gap = 1.0"), "lead.gap", "behind the lead"),
    Case("extra-args-output-folder-missing", add('[sumo]\nextra_args = ["--summary-output", "/proc/nope/x.xml"]'),
         "sumo.extra_args[1]", "--summary-output: '/proc/nope/x.xml': the folder '/proc/nope' does not exist"),
    Case("extra-args-output-inline-missing", add('[sumo]\nextra_args = ["--fcd-output=nope/dir/fcd.xml"]'),
         "sumo.extra_args[0]", "does not exist"),
    Case("extra-args-output-is-folder", add('[sumo]\nextra_args = ["--summary-output", "."]'),
         "sumo.extra_args[1]", "is a folder"),
    Case("extra-args-end", add('[sumo]\nextra_args = ["--end", "5"]'), "sumo.extra_args[0]", "use scenario.duration"),
    Case("extra-args-threads-100000", add('[sumo]\nextra_args = ["--threads", "100000"]'), "sumo.extra_args[1]",
         "at most 1024"),
    # a weight file that is a FIFO with no writer: SUMO blocks opening it, the dry start's bound ends it
    Case("extra-args-dry-start-hangs", add('[sumo]\nextra_args = ["--weight-files", "fifo.xml"]'), "sumo.extra_args",
         "did not end"),
]

ROUTE_FILES = {"empty.rou.xml": "", "text.rou.xml": "hello, not XML\n", "edge.rou.xml": LONG_ROUTE,
               "trip.rou.xml": '<routes>\n  <trip id="t" depart="0" from="mw0" to="gone"/>\n</routes>\n'}


@pytest.fixture(scope="module")
def scenario_outcomes(tmp_path_factory):
    folder = tmp_path_factory.mktemp("bad_runs")
    for name, text in ROUTE_FILES.items():
        (folder / name).write_text(text, encoding="utf-8")
    os.mkfifo(folder / "fifo.xml")
    files = {c.id: _write(folder, c) for c in SCENARIO_CASES}
    outs = {c.id: folder / f"out-{c.id}" for c in SCENARIO_CASES}
    with cf.ThreadPoolExecutor(max_workers=max(2, 2 * (os.cpu_count() or 1))) as pool:
        runs = {c.id: pool.submit(_cosim, "run", files[c.id], "--out", outs[c.id], cwd=folder) for c in SCENARIO_CASES}
        vals = {c.id: pool.submit(_cosim, "validate", files[c.id], cwd=folder) for c in SCENARIO_CASES}
        return {c.id: (files[c.id], outs[c.id], runs[c.id].result(), vals[c.id].result()) for c in SCENARIO_CASES}


def _one_error_line(p: subprocess.CompletedProcess, prefix: str, words: str = "") -> str:
    assert "Traceback" not in p.stderr, p.stderr[-2000:]
    assert p.returncode == 2, (p.returncode, p.stderr[-2000:])
    lines = p.stderr.splitlines()
    assert len(lines) == 1, p.stderr[-2000:]
    assert lines[0].startswith(prefix), (prefix, lines[0])
    assert words in lines[0], (words, lines[0])
    assert p.stdout == ""
    return lines[0]


@pytest.mark.parametrize("case", SCENARIO_CASES, ids=[c.id for c in SCENARIO_CASES])
def test_network_checks_refuse_before_anything_starts(scenario_outcomes, case):
    f, out, run, val = scenario_outcomes[case.id]
    for p in (run, val):
        _one_error_line(p, f"error: {f}: {case.key}", case.words)
    assert not out.exists(), sorted(os.listdir(out))
    assert run.stderr == val.stderr  # validate agrees with run


def test_a_gap_just_above_the_insertion_bound_is_inserted_by_sumo(tmp_path):
    """The rule's other side (measured: 3.6 m at 10 m/s is inserted): the run completes."""
    f = tmp_path / "ok.toml"
    f.write_text(after("[hosts]", "gap = 3.6").replace("duration = 10.0", "duration = 1.0"), encoding="utf-8")
    p = _cosim("run", f, "--out", tmp_path / "out", "--no-plot", "--quiet", cwd=tmp_path)
    assert p.returncode == 0, p.stderr[-2000:]
    assert (tmp_path / "out" / "log.parquet").is_file()


# --- options -----------------------------------------------------------------------------------------


@pytest.fixture()
def scenario(tmp_path) -> Path:
    f = tmp_path / "ok.toml"
    f.write_text(BASE, encoding="utf-8")
    return f


def _nothing_written(folder: Path, before: set[str]) -> None:
    assert set(os.listdir(folder)) == before, sorted(set(os.listdir(folder)) - before)


def test_a_repeated_variant_is_refused(tmp_path, scenario):
    before = set(os.listdir(tmp_path))
    p = _cosim("run", scenario, "--variant", "edacc", "--variant", "edacc", "--out", tmp_path / "o", cwd=tmp_path)
    _one_error_line(p, f"error: {scenario}: --variant edacc", "given twice")
    _nothing_written(tmp_path, before)


def test_an_empty_out_is_refused(tmp_path, scenario):
    before = set(os.listdir(tmp_path))
    p = _cosim("run", scenario, "--out", "", cwd=tmp_path)
    _one_error_line(p, "error: '': --out", "empty path")
    _nothing_written(tmp_path, before)


def _bytes_run(args: list[bytes], cwd: bytes) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run([sys.executable.encode(), b"-m", b"cosim", *args], capture_output=True, cwd=cwd, env=env,
                          timeout=300)


def _text(p: subprocess.CompletedProcess) -> subprocess.CompletedProcess:
    return subprocess.CompletedProcess(p.args, p.returncode, p.stdout.decode("utf-8", "replace"),
                                       p.stderr.decode("utf-8", "replace"))


def test_an_out_that_is_not_utf8_is_refused_before_the_run(tmp_path, scenario):
    before = set(os.listdir(tmp_path))
    p = _text(_bytes_run([b"run", os.fsencode(scenario), b"--out", b"out\xe9"], os.fsencode(tmp_path)))
    _one_error_line(p, "error: out", "--out: the path is not UTF-8")
    _nothing_written(tmp_path, before)


def test_a_scenario_file_name_that_is_not_utf8_is_refused_by_run_and_validate(tmp_path):
    name = b"ok\xe9.toml"
    (os.fsencode(tmp_path) + b"/" + name)
    with open(os.fsencode(tmp_path) + b"/" + name, "w", encoding="utf-8") as fh:
        fh.write(BASE)
    before = set(os.listdir(tmp_path))
    run = _text(_bytes_run([b"run", name, b"--out", b"o"], os.fsencode(tmp_path)))
    val = _text(_bytes_run([b"validate", name], os.fsencode(tmp_path)))
    for p in (run, val):
        _one_error_line(p, "error: ok", "the path is not UTF-8")
    assert run.stderr == val.stderr
    _nothing_written(tmp_path, before)


def test_a_working_directory_that_is_not_utf8_is_refused(tmp_path, scenario):
    cwd = os.fsencode(tmp_path) + b"/cwd\xe9"
    os.mkdir(cwd)
    p = _text(_bytes_run([b"run", os.fsencode(scenario)], cwd))
    _one_error_line(p, "error: results/bad: --out", "working directory's path is not UTF-8")
    assert os.listdir(cwd) == []


def test_abbreviated_options_are_errors(tmp_path, scenario):
    p = _cosim("run", scenario, "--over", "--out", tmp_path / "o", cwd=tmp_path)
    assert p.returncode == 2 and "unrecognized arguments: --over" in p.stderr
    assert not (tmp_path / "o").exists()


def test_validate_caps_the_list_of_variants(tmp_path):
    f = tmp_path / "many.toml"
    f.write_text(BASE + "".join(f'\n[variants.v{i:02d}]\ncontroller = "edacc"\n' for i in range(30)),
                 encoding="utf-8")
    p = _cosim("validate", f, cwd=tmp_path)
    assert p.returncode == 0, p.stderr[-2000:]
    assert "... and 11 more" in p.stdout and "v29" not in p.stdout  # 31 variants: 20 named


# --- sweeps ------------------------------------------------------------------------------------------

SWEEP = """\
[sweep]
name = "{name}"
base = "base.toml"

[[param]]
key = "hosts.count"
{values}
"""


def _sweep(tmp_path: Path, name: str = "s", values: str = "values = [1, 2]") -> Path:
    (tmp_path / "base.toml").write_text(BASE, encoding="utf-8")
    f = tmp_path / "sweep.toml"
    f.write_text(SWEEP.format(name=name, values=values), encoding="utf-8")
    return f


@pytest.mark.parametrize("name, words", [("../evil", "not a path"), ("/tmp/x/ABS", "not a path"),
                                         ("", "must not be empty"), (".hidden", "start with '.'")])
def test_an_unsafe_sweep_name_is_refused(tmp_path, name, words):
    f = _sweep(tmp_path, name)
    work = tmp_path / "work"
    work.mkdir()
    for args in (("sweep", f), ("sweep", f, "--dry-run")):
        p = _cosim(*args, cwd=work)
        _one_error_line(p, f"error: {f}: sweep.name", words)
    assert os.listdir(work) == [] and not (tmp_path / "evil").exists() and not Path("/tmp/x/ABS").exists()


def test_a_billion_run_range_is_counted_not_expanded(tmp_path):
    f = _sweep(tmp_path, values="range = {start = 1, stop = 1e9, step = 1}")
    p = _cosim("sweep", f, "--dry-run", cwd=tmp_path)
    _one_error_line(p, f"error: {f}: param[0].range", "gives 1,000,000,000 values; a sweep has at most 100,000 runs")


def test_sweep_refuses_an_empty_out_and_a_repeated_where(tmp_path):
    f = _sweep(tmp_path)
    before = set(os.listdir(tmp_path))
    p = _cosim("sweep", f, "--out", "", cwd=tmp_path)
    _one_error_line(p, "error: '': --out", "empty path")
    p = _cosim("sweep-plot", tmp_path / "nope", "--metric", "m", "--x", "count", "--where", "a=1", "--where", "a=2",
               cwd=tmp_path)
    _one_error_line(p, f"error: {tmp_path / 'nope'}: --where a=2", "already fixed")
    _nothing_written(tmp_path, before)


# --- the dry start of SUMO ---------------------------------------------------------------------------


def _children(pid: int) -> list[int]:
    try:
        with open(f"/proc/{pid}/task/{pid}/children") as fh:
            return [int(x) for x in fh.read().split()]
    except OSError:
        return []


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().split(") ")[-1][0] != "Z"
    except OSError:
        return False


def _start_slow_dry_start(tmp_path: Path, command: str = "validate") -> tuple[subprocess.Popen, int]:
    """`cosim validate` (or run) on a scenario whose dry start hangs (a weight file that is a FIFO
    with no writer); returns it and the pid of its sumo child once that runs."""
    f = tmp_path / "slow.toml"
    os.mkfifo(tmp_path / "fifo.xml")
    f.write_text(add('[sumo]\nextra_args = ["--weight-files", "fifo.xml"]'), encoding="utf-8")
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    args = [command, str(f)] + (["--out", str(tmp_path / "out")] if command == "run" else [])
    # SIGINT restored in the child: a shell's background job (a CI runner's) starts with it ignored, and an
    # ignored signal stays ignored across exec, so cosim would never see the Ctrl-C this test sends
    proc = subprocess.Popen([sys.executable, "-m", "cosim", *args], cwd=tmp_path, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        for c in _children(proc.pid):
            try:
                cmd = Path(f"/proc/{c}/cmdline").read_bytes()
            except OSError:
                continue
            if b"--weight-files" in cmd:
                return proc, c
        if proc.poll() is not None:
            pytest.skip(f"the dry start ended before it could be caught: {proc.stderr.read()[-300:]}")
        time.sleep(0.02)
    proc.kill()
    pytest.fail("no dry start of sumo seen")


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG and /proc are Linux's")
@pytest.mark.parametrize("command, sig, code", [("validate", signal.SIGINT, 130), ("run", signal.SIGINT, 130),
                                                ("run", signal.SIGTERM, -signal.SIGTERM)])
def test_a_signal_stops_the_dry_start_promptly(tmp_path, command, sig, code):
    """SIGINT: exit 130 (SIGTERM: cosim ends by it, the shell's 143), and the sumo child goes too."""
    proc, sumo = _start_slow_dry_start(tmp_path, command)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == code, (proc.returncode, err[-2000:])
    # (had it waited for the dry start's bound, it would exit 2 with the "did not end" line)
    assert not (tmp_path / "out").exists()
    assert "Traceback" not in err
    deadline = time.monotonic() + 10
    while _alive(sumo) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not _alive(sumo)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG and /proc are Linux's")
def test_sigkill_of_cosim_during_the_dry_start_leaves_no_sumo(tmp_path):
    proc, sumo = _start_slow_dry_start(tmp_path)
    proc.kill()
    proc.wait(timeout=30)
    deadline = time.monotonic() + 5
    while _alive(sumo) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not _alive(sumo), "the sumo of the dry start outlived cosim"

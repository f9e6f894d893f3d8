"""The results folder rules (issue 9, cosim.outdir), the streaming merge (cosim.results.merge),
`cosim plot` on what is not a results folder, shipped scenarios by name, and I/O errors.

Refusals are checked to be one line, exit 2, no traceback, and to write nothing: the whole
folder tree around the output is compared before and after."""

from __future__ import annotations

import errno
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from cosim import outdir
from cosim.layout import COLUMN_NAMES
from cosim.outdir import MARKER, OutputError, prepare
from cosim.results.merge import merge_parts
from cosim.results.writer import LogWriter, read_log

ROOT = Path(__file__).resolve().parents[1]

SHORT = """
[scenario]
name = "{name}"
network = "motorway"
duration = {duration}
seed = 7

[hosts]
count = 1
speed_kmh = 50
set_speed_kmh = 60

[lead]
speed_kmh = 50
gap = 30.0

[variants.edacc]
controller = "edacc"

[variants.sumo-acc]
controller = "sumo-acc"
"""


def cosim(*args, cwd: Path, timeout: float = 300):
    return subprocess.run([sys.executable, "-m", "cosim", *map(str, args)], capture_output=True, text=True,
                          cwd=cwd, timeout=timeout, env={**os.environ, "PYTHONPATH": str(ROOT)})


def scenario(tmp_path: Path, duration: float = 2.0, name: str = "short") -> Path:
    f = tmp_path / f"{name if name.isidentifier() else 'odd'}.toml"
    f.write_text(SHORT.format(duration=duration, name=name.replace("\\", "\\\\").replace('"', '\\"')))
    return f


def tree(root: Path) -> dict[str, bytes | None]:
    """Every path under root (hidden ones too), with the bytes of the files."""
    out = {}
    for dirpath, dirs, files in os.walk(root):
        for d in dirs:
            out[os.path.relpath(os.path.join(dirpath, d), root)] = None
        for f in files:
            p = os.path.join(dirpath, f)
            out[os.path.relpath(p, root)] = Path(p).read_bytes()
    return out


def refused(p, *words: str) -> None:
    assert p.returncode == 2, (p.returncode, p.stderr)
    assert p.stderr.count("\n") == 1 and p.stderr.startswith("error: ") and "Traceback" not in p.stderr, p.stderr
    for w in words:
        assert w in p.stderr, p.stderr


def columns(n: int, variant: str, t0: float = 0.0) -> dict:
    """n rows of a valid log, every column at its missing value but a few."""
    from cosim import layout

    out = {}
    for c in layout.COLUMNS:
        if c.kind == layout.STR:
            out[c.name] = np.full(n, "", dtype=object)
        elif c.kind == layout.INT:
            out[c.name] = np.full(n, -1, dtype=np.int32)
        elif c.kind == layout.FLOAT:
            out[c.name] = np.full(n, np.nan)
        else:
            out[c.name] = np.zeros(n, dtype=bool)
    out["variant"][:] = variant
    out["t"] = t0 + 0.1 * np.arange(n)
    out["vehicle"][:] = "host0"
    out["role"][:] = "host"
    return out


# ------------------------------------------------------------------------------- cosim.outdir


def test_prepare_refuses_bad_folders_and_writes_nothing(tmp_path):
    (tmp_path / "file").write_text("mine")
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "log.csv").write_text("my own log")
    before = tree(tmp_path)
    cases = {
        tmp_path / "file": "is a file",
        tmp_path / "file" / "below": "is a file",
        tmp_path / "mine": "not a cosim results folder",
        Path("/proc/cosim-cannot-write-here/o"): "",  # /proc takes no new folders, even for root
    }
    for out, words in cases.items():
        for overwrite in (False, True):
            with pytest.raises(OutputError) as e:
                prepare(out, overwrite=overwrite)
            assert words in str(e.value) and "\n" not in str(e.value)
            assert str(e.value).startswith(f"{out}: --out: ")
    assert tree(tmp_path) == before


def fake_results(folder: Path, files: dict[str, str], extra: dict[str, str] = {}) -> None:
    """A results folder as cosim leaves it: the files and a marker listing them, plus `extra`
    files that cosim did not write."""
    for rel, text in {**files, **extra}.items():
        (folder / rel).parent.mkdir(parents=True, exist_ok=True)
        (folder / rel).write_text(text)
    outdir.write_marker(folder, list(files))


def test_results_folder_needs_overwrite_and_only_cosim_files(tmp_path):
    old = tmp_path / "r"
    fake_results(old, {"summary.json": "{}", "log.csv": "old", "sumo/gone/cosim.add.xml": "x"})
    before = tree(tmp_path)
    with pytest.raises(OutputError, match="--overwrite"):
        prepare(old, overwrite=False)
    assert tree(tmp_path) == before
    (old / "notes.txt").write_text("my notes")  # a file of the user's in the old results
    before = tree(tmp_path)
    with pytest.raises(OutputError, match=r"cosim did not write \(notes.txt\)"):
        prepare(old, overwrite=True)
    assert tree(tmp_path) == before


def test_overwrite_replaces_the_whole_folder_on_success(tmp_path):
    old = tmp_path / "r"
    fake_results(old, {"summary.json": "{}", "log.csv": "old", "sumo/gone/cosim.add.xml": "x"})
    out = prepare(old, overwrite=True)
    assert out.replace and out.work.parent == tmp_path and out.work.name.startswith(".r.cosim-run-")
    (out.work / "log.parquet").write_text("new")
    outdir.write_marker(out.work, ["log.parquet"])
    assert out.commit(success=True) == old.resolve()
    assert sorted(tree(tmp_path)) == ["r", "r/.cosim", "r/log.parquet"]  # stale variant folder gone too
    assert out.kept_old is None


def test_a_file_that_appears_during_the_run_is_never_deleted(tmp_path):
    old = tmp_path / "r"
    fake_results(old, {"summary.json": "{}"})
    out = prepare(old, overwrite=True)
    (old / "late.txt").write_text("written while the run ran")
    outdir.write_marker(out.work, [])
    out.commit(success=True)
    assert out.kept_old is not None and (out.kept_old / "late.txt").read_text() == "written while the run ran"
    assert not (out.kept_old / "summary.json").exists()


def test_unsuccessful_overwrite_keeps_the_old_run(tmp_path):
    old = tmp_path / "r"
    fake_results(old, {"summary.json": "{}", "log.csv": "old"})
    before = tree(old)
    out = prepare(old, overwrite=True)
    (out.work / "log.csv").write_text("partial")
    outdir.write_marker(out.work, ["log.csv"])
    assert out.commit(success=False) == tmp_path / "r.incomplete"
    assert tree(old) == before and (tmp_path / "r.incomplete" / "log.csv").read_text() == "partial"


def test_overwrite_refused_when_the_incomplete_sibling_is_not_cosims(tmp_path, monkeypatch):
    # an unsuccessful run would have to replace r.incomplete/: refused up front, and nothing
    # anywhere deleted (the current folder included)
    old = tmp_path / "r"
    fake_results(old, {"summary.json": "{}"})
    (tmp_path / "r.incomplete").mkdir()
    (tmp_path / "r.incomplete" / "mine.txt").write_text("not cosim's")
    (tmp_path / "cwd").mkdir()
    (tmp_path / "cwd" / "keep.txt").write_text("keep")
    monkeypatch.chdir(tmp_path / "cwd")
    before = tree(tmp_path)
    with pytest.raises(OutputError, match="r.incomplete.*not a cosim results folder"):
        prepare(old, overwrite=True)
    assert tree(tmp_path) == before
    fake_results(tmp_path / "r.incomplete", {"summary.json": "{}"}, extra={"notes.txt": "mine"})
    before = tree(tmp_path)
    with pytest.raises(OutputError, match="cosim did not write"):
        prepare(old, overwrite=True)
    assert tree(tmp_path) == before


def test_into_an_empty_folder_the_folder_itself_is_kept(tmp_path):
    d = tmp_path / "empty"
    d.mkdir()
    ino = d.stat().st_ino
    out = prepare(d, overwrite=False)
    assert not out.replace and out.created == []
    (out.work / "log.csv").write_text("x")
    outdir.write_marker(out.work, ["log.csv"])
    out.commit(success=False)  # a partial run goes into an empty folder all the same
    assert d.stat().st_ino == ino and sorted(tree(tmp_path)) == ["empty", "empty/.cosim", "empty/log.csv"]


def test_one_run_at_a_time_per_folder(tmp_path):
    first = prepare(tmp_path / "a" / "b", overwrite=False)
    assert first.created == [tmp_path / "a", tmp_path / "a" / "b"]
    with pytest.raises(OutputError, match="another cosim run"):
        prepare(tmp_path / "a" / "b", overwrite=True)
    first.abort()  # releases the lock and removes what this run created
    assert list(tmp_path.iterdir()) == []
    second = prepare(tmp_path / "a" / "b", overwrite=False)
    second.abort()


def test_a_stale_work_folder_of_a_dead_run_is_removed(tmp_path):
    stale = tmp_path / ".r.cosim-run-abcd1234.tmp"
    (stale / ".parts" / "v").mkdir(parents=True)
    (stale / ".parts" / "v" / ".log.parquet.tmp").write_text("half")
    mine = tmp_path / ".r.notes"
    mine.write_text("not cosim's")
    out = prepare(tmp_path / "r", overwrite=False)
    assert not stale.exists() and mine.exists()
    out.abort()


def test_legacy_results_folder_is_recognised(tmp_path):
    # written by cosim before the marker: summary.json with cosim_version and its file list
    (tmp_path / "sumo" / "edacc").mkdir(parents=True)
    (tmp_path / "sumo" / "edacc" / "cosim.add.xml").write_text("<a/>")
    (tmp_path / "log.parquet").write_text("x")
    (tmp_path / "summary.json").write_text(json.dumps(
        {"cosim_version": "0.1.0", "variants": {"edacc": {}}, "files": ["log.parquet", "summary.json"]}))
    assert outdir.is_results_folder(tmp_path)
    assert outdir._foreign_files(tmp_path, outdir.results_manifest(tmp_path)) == []
    (tmp_path / "summary.json").write_text(json.dumps({"something": "else"}))
    assert not outdir.is_results_folder(tmp_path)


# --------------------------------------------------------------------------------- the merge


def part(folder: Path, variant: str, rows: int, complete: bool = True) -> Path:
    with LogWriter(folder, rows_per_group=1000) as w:
        for i in range(0, rows, 700):
            w.append(columns(min(700, rows - i), variant, t0=0.1 * i))
        w.close(complete=complete)
    return folder / "log.parquet"


def test_merge_streams_parts_in_order(tmp_path):
    a = part(tmp_path / "a", "a", 2500)
    b = part(tmp_path / "b", "b", 1300)
    paths = merge_parts([a, tmp_path / "missing" / "log.parquet", b], tmp_path / "out", ("parquet", "csv"),
                        complete=False, rows_per_group=1000)
    assert [p.name for p in paths] == ["log.parquet", "log.csv"]
    for p in paths:
        df = read_log(p)
        assert list(df.columns) == list(COLUMN_NAMES)
        assert list(df.variant) == ["a"] * 2500 + ["b"] * 1300
        np.testing.assert_allclose(df.t[:2500], 0.1 * np.arange(2500))
    assert read_log(tmp_path / "out").attrs["complete"] is False
    assert pq.ParquetFile(paths[0]).metadata.num_rows == 3800
    assert a.exists() and b.exists()  # parts are the caller's to delete
    assert sorted(os.listdir(tmp_path / "out")) == ["log.csv", "log.parquet"]


def test_merge_of_one_part_renames_it(tmp_path):
    a = part(tmp_path / "a", "a", 10)
    ino = a.stat().st_ino
    (tmp_path / "out").mkdir()
    [p] = merge_parts([a], tmp_path / "out", ("parquet",), complete=True)
    assert p.stat().st_ino == ino and not a.exists()


class FullDisk(LogWriter):
    """A writer whose disk fills after the first batch."""

    def append_arrow(self, data):
        if self.rows:
            raise OSError(errno.ENOSPC, "No space left on device")
        super().append_arrow(data)
        self.flush()


def test_merge_on_a_full_disk_leaves_no_temporary_file(tmp_path):
    a = part(tmp_path / "a", "a", 3000)
    b = part(tmp_path / "b", "b", 10)
    (tmp_path / "out").mkdir()
    with pytest.raises(OSError) as e:
        merge_parts([a, b], tmp_path / "out", ("parquet", "csv"), complete=True, writer_factory=FullDisk)
    assert e.value.errno == errno.ENOSPC
    assert os.listdir(tmp_path / "out") == []


# -------------------------------------------------------------------------------- the CLI


def test_cli_refuses_bad_out_and_writes_nothing(tmp_path):
    f = scenario(tmp_path)
    (tmp_path / "afile").write_text("x")
    mine = tmp_path / "mine"
    mine.mkdir()
    for name in ("log.csv", "gap.png", "speed.png", "summary.json"):  # named like cosim's, but the user's
        (mine / name).write_text("my own")
    before = tree(tmp_path)
    for out, words in [(tmp_path / "afile", "is a file"), (tmp_path / "afile" / "x", "is a file"),
                       (mine, "not a cosim results folder"), ("/proc/cosim-nowhere", "")]:
        for extra in ([], ["--overwrite"]):
            refused(cosim("run", f, "--out", out, "--quiet", *extra, cwd=tmp_path), str(out), "--out", words)
    assert tree(tmp_path) == before


def test_unsafe_scenario_names_are_bad_input(tmp_path):
    for name in ("..", ".", "/abs", "", "a/b", "a\\\\b", "x\\u0001y", " lead"):
        f = tmp_path / "n.toml"
        f.write_text(SHORT.format(duration=2.0, name=name))
        before = tree(tmp_path)
        refused(cosim("validate", f, cwd=tmp_path), "scenario.name")
        refused(cosim("run", f, "--quiet", cwd=tmp_path), "scenario.name")
        assert tree(tmp_path) == before


@pytest.mark.sumo
def test_rerun_needs_overwrite_and_replaces_stale_variants(tmp_path):
    f = scenario(tmp_path)
    out = tmp_path / "res"
    assert cosim("run", f, "--out", out, "--quiet", "--no-plot", cwd=tmp_path).returncode == 0
    assert (out / "sumo" / "sumo-acc").is_dir()
    marker = json.loads((out / MARKER).read_text())
    assert "cosim" in marker and "log.parquet" in marker["files"] and "sumo/edacc/cosim.add.xml" in marker["files"]
    before = tree(tmp_path)
    refused(cosim("run", f, "--out", out, "--quiet", cwd=tmp_path), "--overwrite")
    assert tree(tmp_path) == before
    p = cosim("run", f, "--out", out, "--quiet", "--no-plot", "--overwrite", "--variant", "edacc", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    assert not (out / "sumo" / "sumo-acc").exists()  # the old run's variant went with it
    assert set(read_log(out).variant) == {"edacc"}
    assert sorted(os.listdir(tmp_path)) == ["res", "short.toml"]


@pytest.mark.sumo
def test_plot_refuses_what_is_not_a_results_folder(tmp_path):
    mine = tmp_path / "mine"
    mine.mkdir()
    shutil.copy(part(tmp_path / "p", "v", 10), mine / "log.parquet")  # a valid log, but not in a results folder
    before = tree(mine)
    refused(cosim("plot", mine, cwd=tmp_path), "not a cosim results folder")
    refused(cosim("plot", tmp_path / "nowhere", cwd=tmp_path), "not a folder")
    assert tree(mine) == before
    f = scenario(tmp_path)
    out = tmp_path / "res"
    assert cosim("run", f, "--out", out, "--quiet", "--no-plot", cwd=tmp_path).returncode == 0
    p = cosim("plot", out, cwd=tmp_path)
    assert p.returncode == 0 and (out / "speed.png").is_file()
    assert "speed.png" in json.loads((out / MARKER).read_text())["files"]  # cosim's now, replaceable
    (out / "log.parquet").write_bytes(b"PAR1 not really parquet PAR1")
    refused(cosim("plot", out, cwd=tmp_path), "cannot be read")


def test_shipped_scenarios_by_name(tmp_path):
    p = cosim("scenarios", cwd=tmp_path)
    assert p.returncode == 0
    scenarios = p.stdout.split("\n\nSweeps (cosim sweep NAME):\n")[0]  # the sweeps follow in their own section
    lines = dict(line.split(None, 1) for line in scenarios.strip().splitlines())
    assert {"paper_fig5", "paper_fig4", "a10_traffic"} <= set(lines)
    assert "EDACC" in lines["paper_fig5"]
    p = cosim("validate", "paper_fig5", cwd=tmp_path)
    assert p.returncode == 0 and "paper_fig5" in p.stdout
    refused(cosim("run", "no_such_scenario", cwd=tmp_path), "no shipped scenario", "paper_fig5")
    assert os.listdir(tmp_path) == []
    (tmp_path / "ring").mkdir()  # a folder named like a shipped scenario (its results, say) does not hide it
    p = cosim("validate", "ring", cwd=tmp_path)
    assert p.returncode == 0 and "scenario 'ring'" in p.stdout, p.stderr
    (tmp_path / "mine").mkdir()  # a folder that is no shipped name: the loader's one line
    refused(cosim("validate", "mine", cwd=tmp_path), "cannot read: is a folder")


@pytest.fixture
def small_disk(tmp_path):
    """A 1 MiB tmpfs (needs root and mount; skipped otherwise)."""
    d = tmp_path / "disk"
    d.mkdir()
    if os.geteuid() != 0 or not shutil.which("mount"):
        pytest.skip("needs root to mount a tmpfs")
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=1m", "tmpfs", str(d)], capture_output=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs: {r.stderr.decode().strip()}")
    try:
        yield d
    finally:
        subprocess.run(["umount", str(d)], check=True)


@pytest.mark.sumo
@pytest.mark.slow
def test_full_disk_during_the_merge(tmp_path, small_disk):
    # the variant's part (~0.1 MB of parquet) fits, the merged CSV (~2 MB) does not; the cheap
    # sumo-acc variant alone keeps the test short
    old = small_disk / "o"
    assert cosim("run", scenario(tmp_path, duration=2.0), "--out", old, "--quiet", "--no-plot",
                 cwd=tmp_path).returncode == 0
    before = tree(small_disk)
    f = tmp_path / "big.toml"
    f.write_text(SHORT.format(duration=400.0, name="big").replace('network = "motorway"',
                                                                 'network = "motorway"\nlog_every = 1'))
    p = cosim("run", f, "--out", old, "--overwrite", "--format", "both", "--quiet", "--no-plot",
              "--variant", "sumo-acc", cwd=tmp_path)
    assert p.returncode == 1, p.stderr
    assert p.stderr.count("\n") == 1 and "Traceback" not in p.stderr
    assert "cannot write the results: No space left on device" in p.stderr  # the merge's error, not a part's
    assert tree(small_disk) == before  # the old results untouched, no temporary file left
    p = cosim("run", f, "--out", small_disk / "new", "--format", "both", "--quiet", "--no-plot",
              "--variant", "sumo-acc", cwd=tmp_path)
    assert p.returncode == 1 and "No space left on device" in p.stderr
    assert tree(small_disk) == before  # nothing of the new folder either


def test_only_cosims_temporary_files_count_as_its_own():
    manifest = {"log.parquet", "summary.json", "sumo/v/cosim.add.xml", MARKER}
    ours = [".log.parquet.tmp", ".log.csv.tmp", ".summary.json.ab12_x9Z.tmp", ".speed.png.q1w2e3r4.tmp",
            "sumo/v/.cosim.add.xml.abcdefgh.tmp"]
    theirs = [".notes.tmp", ".x.tmp", "notes.txt", "sumo/v/other.xml", "sumo/w/cosim.add.xml"]
    for rel in ours:
        assert outdir._ours(rel, manifest), rel
    for rel in theirs:
        assert not outdir._ours(rel, manifest), rel


def test_stale_work_folders_are_matched_exactly(tmp_path):
    (tmp_path / ".r.cosim-run-a1b2c3d4.tmp").mkdir()  # a dead run into r
    other = tmp_path / ".r.cosim-run-abc.cosim-run-a1b2c3d4.tmp"  # a run into "r.cosim-run-abc"
    other.mkdir()
    out = prepare(tmp_path / "r", overwrite=False)
    assert not (tmp_path / ".r.cosim-run-a1b2c3d4.tmp").exists() and other.exists()
    out.abort()


def test_a_file_that_appears_in_an_empty_folder_is_not_overwritten(tmp_path):
    d = tmp_path / "o"
    out = prepare(d, overwrite=False)
    (out.work / "log.csv").write_text("cosim's")
    (out.work / "a.png").write_text("cosim's, moved first, then taken back")
    outdir.write_marker(out.work, ["log.csv", "a.png"])
    (d / "log.csv").write_text("the user's, written during the run")
    with pytest.raises(FileExistsError):
        out.commit(success=True)
    assert (d / "log.csv").read_text() == "the user's, written during the run"
    assert sorted(tree(tmp_path)) == ["o", "o/log.csv"]  # the run dropped, nothing else changed

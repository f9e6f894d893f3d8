"""The command line's usage edges a new user meets: `--gui` without a display, shipped sweeps by
name, the help texts.  Real subprocesses of `python -m cosim` where the behaviour is the CLI's."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from cosim.cli import gui_problem


def cosim(*args, env=None, cwd=None, timeout=300):
    return subprocess.run([sys.executable, "-m", "cosim", *map(str, args)], capture_output=True, text=True,
                          env=env, cwd=cwd, timeout=timeout)


def test_gui_without_display_is_one_line_exit_2_nothing_written(tmp_path):
    env = {**os.environ, "DISPLAY": ""}
    out = tmp_path / "o"
    p = cosim("run", "paper_fig5", "--gui", "--variant", "edacc", "--out", out, env=env)
    assert p.returncode == 2, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and "--gui" in lines[0] and "DISPLAY" in lines[0]
    assert p.stdout == "" and not out.exists()


def test_gui_problem_names_each_missing_piece(tmp_path):
    home = tmp_path / "sumo"
    assert "sumo-gui is not in" in gui_problem({"DISPLAY": ":0"}, "linux", home)
    (home / "bin").mkdir(parents=True)
    (home / "bin" / "sumo-gui").write_text("")
    assert gui_problem({"DISPLAY": ":0"}, "linux", home) is None
    assert "DISPLAY is not set" in gui_problem({}, "linux", home)
    assert "DISPLAY is not set" in gui_problem({"DISPLAY": ""}, "darwin", home)
    (home / "bin" / "sumo-gui.exe").write_text("")
    assert gui_problem({}, "win32", home) is None  # no X display on Windows

"""`sumo.extra_args` checked before a run: option names, options cosim sets itself, and a dry start of SUMO.

1. The names come from SUMO's own option template (`sumo --save-template stdout`): an unknown
   option is refused with a "did you mean" hint.
2. An option that cosim's bridge sets itself (RESERVED) would make SUMO stop with "a value for
   the option was already set"; it is refused with the scenario key that sets it.
3. A dry start, `sumo -n NET EXTRA...`, with no vehicles, ends at once (about 0.1 s) and
   catches bad values and missing input files.  Output files named in the options are
   replaced by the null device for the dry start, so that it writes nothing.

Errors are ScenarioError on `sumo.extra_args[i]` (or `sumo.extra_args` for what only the dry start
finds), with SUMO's first error line only (a warning is never quoted as the refusal: SUMO's warnings
do not stop a run, and `cosim validate` and `cosim run` both accept them).  The sumo binary is the
eclipse-sumo wheel's.

An output file named in the options (SUMO writes it: `--summary-output`, `--fcd-output`, a log, ...)
must be writable: its folder must exist and be writable, its path must encode as UTF-8.  Relative
paths are resolved against the working directory, as SUMO does for the command line (SUMO's docs,
"Basics/Using the Command Line Applications": relative paths in a configuration file are relative
to that file, on the command line to the working directory; cosim gives SUMO the options on its
command line, cosim/sumo/bridge.py, and does not change the working directory).

The dry start is a child process that dies with cosim (Linux PR_SET_PDEATHSIG, as cosim/procs.py
does for the workers, so a SIGKILL of cosim leaves no `sumo` behind), is killed at once when cosim
is interrupted (Ctrl-C: exit 130 from the CLI; SIGTERM ends cosim, and the child with it), and has
DRY_START_TIMEOUT to end.
"""

from __future__ import annotations

import ctypes
import os
import signal
import subprocess
import sys
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

from .schema import EXCERPT, ScenarioError, did_you_mean, excerpt

# s: a dry start takes 0.1-0.4 s (measured on this project's 2-core machine, idle and loaded); 10 s
# is 25 times that, so a loaded machine does not trip it, yet an option that makes SUMO hang or
# crawl (`--threads 100000` took 55-65 s to be refused) is refused in seconds, the same way by
# `cosim validate` and `cosim run` (both give up at the same bound instead of one quoting what SUMO
# said after a minute and the other timing out)
DRY_START_TIMEOUT = 10.0
_PR_SET_PDEATHSIG = 1  # <linux/prctl.h>
DID_NOT_END = (f"a dry start of sumo with these options did not end (it was killed, or took more than "
               f"{DRY_START_TIMEOUT:g} s): an option that makes SUMO hang, crawl or run out of resources?")
# SUMO's --threads (parallel routing and simulation threads): each thread is an OS thread with its own
# stack; 100,000 made the dry start crawl for 55-65 s (7 s of system time) before SUMO or the kernel
# gave up.  1024 is far above any machine's useful core count for SUMO's parallel parts.
MAX_THREADS = 1024

# The options cosim's bridge gives SUMO itself (cosim/sumo/bridge.py, sumo_args; a test checks that
# this covers them), or that would stop SUMO from running: option -> what to use instead.
RESERVED: dict[str, str] = {
    "net-file": "use scenario.network",
    "additional-files": "cosim writes its own additional file (vehicle types, speed signs)",
    "route-files": "use traffic.route_files",
    "step-length": "use scenario.step",
    "seed": "use scenario.seed",
    # cosim steps SUMO to scenario.duration itself; SUMO's --end was silently ignored (a run of 10 s
    # with --end 5 logged all 10 s)
    "end": "use scenario.duration (cosim steps SUMO to the end of the run itself)",
    "step-method.ballistic": "use scenario.step_method",
    "lanechange.duration": "use sumo.lanechange_duration",
    "collision.action": "cosim counts collisions with 'warn'",
    "collision.check-junctions": "cosim checks collisions on junctions",
    "time-to-teleport": "cosim turns teleports off (-1)",
    "no-step-log": "cosim sets it",
    "duration-log.disable": "cosim sets it",
    "default.speeddev": "cosim sets it to 0 (no random speed factors)",
    "configuration-file": "give the options in sumo.extra_args",
    "save-configuration": "it makes SUMO save its configuration instead of running",
    "save-template": "it makes SUMO save a template instead of running",
    "save-schema": "it makes SUMO save a schema instead of running",
    "help": "it makes SUMO print its help instead of running",
    "version": "it makes SUMO print its version instead of running",
    "remote-port": "cosim runs SUMO in-process (libsumo)",
    "error-log": "cosim keeps SUMO's warnings in sumo/<variant>/sumo.log",
    "no-warnings": "cosim keeps SUMO's warnings in sumo/<variant>/sumo.log and off the terminal",
}


@dataclass(frozen=True)
class Option:
    name: str  # canonical name, without dashes
    category: str  # the template's section: input, output, processing, report, ...
    type: str  # BOOL, INT, FLOAT, TIME, STR, FILE, STR[], ...
    help: str

    @property
    def writes(self) -> bool:
        """A file this option names is written by SUMO (an output or a log)."""
        if self.type != "FILE" or "input" in self.name:
            return False
        return ("output" in self.name or self.name.startswith("save-state")
                or self.help.lower().startswith(("save", "write", "record")))


def sumo_binary() -> Path:
    from ..road import sumo_home

    return sumo_home() / "bin" / ("sumo.exe" if sys.platform == "win32" else "sumo")


def _env() -> dict[str, str]:
    from ..road import sumo_home

    return {**os.environ, "SUMO_HOME": str(sumo_home())}


def _die_with_parent() -> None:  # pragma: no cover - runs in the child between fork and exec
    """preexec_fn of the dry start: SIGKILL when cosim dies (Linux; elsewhere nothing)."""
    if sys.platform.startswith("linux"):
        try:
            ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
        except (OSError, AttributeError):
            pass


def _run(args: list[str], key: str, file: str | Path) -> subprocess.CompletedProcess:
    """Run sumo with `args` (see the module doc: dies with cosim, killed on an interrupt, timeout)."""
    try:
        proc = subprocess.Popen([str(sumo_binary()), *args], env=_env(), stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, stdin=subprocess.DEVNULL, text=True, errors="replace",
                                preexec_fn=_die_with_parent if sys.platform.startswith("linux") else None)
    except OSError as e:
        raise ScenarioError(file, key, f"cannot start sumo for a dry start: {e.strerror or e}") from None
    try:
        out, err = proc.communicate(timeout=DRY_START_TIMEOUT)
    except subprocess.TimeoutExpired:
        _kill(proc)
        raise ScenarioError(file, key, DID_NOT_END) from None
    except BaseException:  # KeyboardInterrupt (Ctrl-C): kill it and go, without waiting for it to end
        _kill(proc)
        raise
    return subprocess.CompletedProcess(proc.args, proc.returncode, out, err)


def _kill(proc: subprocess.Popen) -> None:
    """SIGKILL, without waiting: a SUMO with 100,000 threads takes seconds to be torn down by the
    kernel; it is reaped when cosim exits (or by init)."""
    try:
        proc.kill()
    except OSError:
        pass


def options(file: str | Path = "") -> tuple[dict[str, Option], dict[str, str]]:
    """SUMO's options (canonical name -> Option) and every name or synonym -> canonical name."""
    proc = _run(["--save-template", "stdout"], "sumo.extra_args", file)
    try:
        root = ET.fromstring(proc.stdout[proc.stdout.find("<"):])
    except ET.ParseError:
        raise ScenarioError(file, "sumo.extra_args", "cannot read sumo's option template") from None
    opts, names = {}, {}
    for cat in root:
        for o in cat:
            opt = Option(o.tag, cat.tag, o.get("type", ""), o.get("help", ""))
            opts[o.tag] = opt
            names[o.tag] = o.tag
            for syn in (o.get("synonymes") or "").split():
                names[syn] = o.tag
    return opts, names


def first_error(text: str) -> str:
    """SUMO's first error, its continuation lines joined: 'Error: A\\n B' -> 'A B'.  Without an
    error line, the last line that is not a warning (a warning never explains a refusal)."""
    lines = text.splitlines()
    for i, ln in enumerate(lines):
        if ln.startswith("Error:"):
            parts = [ln.removeprefix("Error:").strip()]
            for nxt in lines[i + 1:]:
                if not nxt.startswith(" ") or nxt.strip().startswith("Possible synonymes"):
                    break
                parts.append(nxt.strip())
            return " ".join(p for p in parts if p)
    tail = [ln.strip() for ln in lines if ln.strip() and not ln.startswith("Warning:") and not ln.startswith(" ")]
    return tail[-1] if tail else "sumo failed without a message"


def refusal(proc: subprocess.CompletedProcess) -> str | None:
    """Why the dry start refused the options, or None when it ran: a non-zero exit (SUMO's first
    error), or death by a signal.  SUMO's warnings alone are no refusal."""
    if proc.returncode == 0:
        return None
    if proc.returncode < 0:  # killed (by the kernel or a resource limit): the same words as a timeout, as
        return DID_NOT_END  # which of the two comes first depends on the machine's load
    return first_error(proc.stderr + "\n" + proc.stdout)


def output_problem(value: str, cwd: Path | None = None) -> str | None:
    """Why SUMO could not write the output file `value` (relative to `cwd`, default the working
    directory, as SUMO resolves the command line), or None."""
    if value in ("", os.devnull, "stdout", "stderr", "-") or value.startswith(("tcp:", "udp:")):
        return None  # SUMO's special names for the terminal, and sockets
    try:
        os.fsencode(value).decode("utf-8")
        value.encode("utf-8")
    except UnicodeError:
        return f"{excerpt(value)} is not a UTF-8 path (SUMO could not open it)"
    p = Path(value)
    if not p.is_absolute():
        p = (cwd or Path.cwd()) / p
    if p.is_dir():
        return f"{excerpt(value)} is a folder, not a file"
    folder = p.parent
    if not folder.is_dir():
        return f"{excerpt(value)}: the folder {excerpt(str(folder))} does not exist"
    if not os.access(folder, os.W_OK | os.X_OK):
        return f"{excerpt(value)}: the folder {excerpt(str(folder))} is not writable"
    if p.exists() and not os.access(p, os.W_OK):
        return f"{excerpt(value)} exists and is not writable"
    return None


def check_extra_args(extra: tuple[str, ...] | list[str], net_file: Path, file: str | Path) -> None:
    """Raise ScenarioError unless SUMO starts on `net_file` with the options `extra`."""
    if not extra:
        return
    opts, names = options(file)
    dry: list[str] = []
    i = 0
    while i < len(extra):
        tok = extra[i]
        key = f"sumo.extra_args[{i}]"
        if tok.startswith("-") and not _is_number(tok):
            name, eq, inline = tok.lstrip("-").partition("=")
            canon = names.get(name)
            if canon is None:
                raise ScenarioError(file, key, f"{excerpt(tok)} is not an option of sumo"
                                               f"{did_you_mean(name, list(opts))}")
            if canon in RESERVED:
                raise ScenarioError(file, key, f"--{canon} is set by cosim: {RESERVED[canon]}")
            opt = opts[canon]
            takes_value = not eq and i + 1 < len(extra) and (
                opt.type != "BOOL" or not extra[i + 1].startswith("-"))
            value = inline if eq else (extra[i + 1] if takes_value else None)
            if canon == "threads" and value is not None and value.strip().lstrip("+").isdigit() \
                    and int(value) > MAX_THREADS:
                raise ScenarioError(file, key if eq else f"sumo.extra_args[{i + 1}]",
                                    f"--threads {excerpt(value)}: at most {MAX_THREADS} (each is an OS thread)")
            if opt.writes and value is not None:
                problem = output_problem(value)
                if problem is not None:
                    vkey = key if eq else f"sumo.extra_args[{i + 1}]"
                    raise ScenarioError(file, vkey, f"--{canon}: {problem}")
                value = os.devnull
            dry.append(f"--{canon}")
            if value is not None:
                dry.append(value)
            i += 2 if takes_value else 1
            continue
        dry.append(tok)
        i += 1
    proc = _run(["-n", str(net_file), *dry], "sumo.extra_args", file)
    msg = refusal(proc)
    if msg is not None:
        raise ScenarioError(file, "sumo.extra_args", f"sumo refuses them: {msg[:4 * EXCERPT]}")


def _is_number(tok: str) -> bool:
    try:
        float(tok)
    except ValueError:
        return False
    return True

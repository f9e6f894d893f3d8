"""What the parent loads for its forked workers (cosim.prewarm.warm_parent): the very kernels the
workers call (cosim.prewarm.warm_kernels), and libsumo's shared library (cosim.sumo.session.preload_library).

With fork, the parent steps the SUMO-free harness once so that every worker inherits the compiled
kernels.  numba compiles (or loads from its disk cache) one overload per argument *type*, and an
array's type includes its layout and whether it is read-only: a harness that hands out a writable
array where the bridge hands out a read-only one makes every worker load another overload (about
0.05-0.1 s each, measured on the 2-core machine in the fifth session).  So: after the warm-up, a
whole variant run through the real libsumo adds no overload to any kernel.  Run in a fresh process,
where no other test has loaded kernels already."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pyarrow.parquet as pq
import pytest

pytestmark = [pytest.mark.sumo, pytest.mark.slow]

ROOT = Path(__file__).resolve().parents[1]

SCRIPT = r"""
import gc, json, sys, tempfile
import numba
from cosim.scenario.model import load
from cosim import prewarm, runner

def overloads():
    out = {}
    for o in gc.get_objects():
        if isinstance(o, numba.core.registry.CPUDispatcher):
            out[o.py_func.__module__ + "." + o.py_func.__qualname__] = {str(s) for s in o.overloads}
    return out

sc = load(sys.argv[1])
names = [v.name for v in sc.variants]
prewarm.warm_kernels(sc, names)
before = overloads()
for v in names:
    with tempfile.TemporaryDirectory() as d:
        r = runner.run_variant_to_parquet(sc, v, d + "/part")
        assert r["complete"], r
after = overloads()
new = {k: sorted(s - before.get(k, set())) for k, s in after.items() if s - before.get(k, set())}
print(json.dumps({"kernels": len(before), "new": new}))
"""


@pytest.mark.parametrize("scenario", ["paper_fig5", "paper_fig4"])
def test_a_variant_after_the_warm_up_loads_no_kernel(scenario, tmp_path):
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    env.pop("COSIM_NO_NUMBA", None)
    out = subprocess.run([sys.executable, "-c", SCRIPT, str(ROOT / "scenarios" / f"{scenario}.toml")],
                         capture_output=True, text=True, env=env, cwd=tmp_path, timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    got = json.loads(out.stdout.strip().splitlines()[-1])
    assert got["kernels"] > 0  # the warm-up did load kernels (numba is installed with cosim)
    assert got["new"] == {}, "kernels the warm-up did not load, with their new argument types:\n" + "\n".join(
        f"{k}: {s}" for k, ss in got["new"].items() for s in ss)



SAME = r"""
import contextlib, json, sys
from cosim.scenario.model import load
from cosim import prewarm, runner

full = sys.argv[2] == "full"
if full:  # the warm-up loads its kernels after numba's full registry refresh, as numba does by itself
    prewarm._cache_loads_without_refresh = contextlib.nullcontext
sc = load(sys.argv[1])
names = [v.name for v in sc.variants]
prewarm.warm_kernels(sc, names)
refreshed = "numba.np.arraymath" in sys.modules  # one of the registries a refresh imports
import gc, numba
mine = [o for o in gc.get_objects() if isinstance(o, numba.core.registry.CPUDispatcher)
        and o.py_func.__module__.startswith("cosim.")]
hits, misses = (sum(sum(getattr(d, c).values()) for d in mine) for c in ("_cache_hits", "_cache_misses"))
for v in names:
    r = runner.run_variant_to_parquet(sc, v, sys.argv[3] + "/" + v)
    assert r["complete"], r
# numba still compiles as before afterwards: the compiler refreshes what the load skipped
import numpy as np
got = numba.njit(lambda a: np.sort(a)[::-1].cumsum()[-1] + np.linalg.norm(a))(np.array([3.0, 4.0]))
print(json.dumps({"refreshed": refreshed, "compiled": got, "hits": hits > 0, "misses": misses}))
"""


def test_the_light_cache_load_gives_the_full_refresh_log_bit_for_bit(tmp_path):
    # cosim.prewarm._cache_loads_without_refresh: kernels loaded without numba's registry refresh run the
    # same machine code; Fig. 5's two variants (the fused EDACC on both plants, the sensor suite) log the
    # same numbers as after a full refresh, to the bit, each in a fresh process
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    env.pop("COSIM_NO_NUMBA", None)
    out = {}
    for how in ("full", "light"):  # the full run first: it fills numba's cache where it is empty (a fresh
        # checkout, an edited kernel module), so that the light run loads every kernel from it
        (tmp_path / how).mkdir()
        p = subprocess.run([sys.executable, "-c", SAME, str(ROOT / "scenarios" / "paper_fig5.toml"), how,
                            str(tmp_path / how)], capture_output=True, text=True, env=env, cwd=tmp_path, timeout=300)
        assert p.returncode == 0, p.stderr[-3000:]
        out[how] = json.loads(p.stdout.strip().splitlines()[-1])
    # the light load was taken, for cached kernels (hits, no compile), and compiling works afterwards
    assert out["light"] == {"refreshed": False, "compiled": 12.0, "hits": True, "misses": 0}
    assert out["full"]["refreshed"] and out["full"]["compiled"] == 12.0
    for v in ("acc", "edacc"):  # the same file, byte for byte (the writer adds no time stamp)
        light, full = ((tmp_path / how / v / "log.parquet").read_bytes() for how in ("light", "full"))
        assert pq.read_metadata(tmp_path / "light" / v / "log.parquet").num_rows > 10_000
        assert light == full, v

PRELOAD = r"""
import sys, threading
from cosim.procs import _clean_for_fork
from cosim.sumo.session import preload_library
join = preload_library()
join()
mapped = any("_libsumo" in line for line in open("/proc/self/maps"))
print("libsumo" in sys.modules, threading.active_count(), mapped, "traci" in sys.modules, _clean_for_fork())
import libsumo  # the import still works, on the library already loaded
print(libsumo.getVersion()[1].startswith("SUMO"))
"""


def test_the_parent_preloads_libsumo_without_importing_it(tmp_path):
    # cosim.prewarm.warm_parent: the shared library is mapped once the thread is joined, while
    # `libsumo` stays out of sys.modules and no thread is left (cosim.procs then still forks)
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    out = subprocess.run([sys.executable, "-c", PRELOAD], capture_output=True, text=True, env=env, cwd=tmp_path,
                         timeout=120)
    assert out.returncode == 0, out.stderr[-3000:]
    # and traci's Python, which the worker's `import libsumo` needs, is imported beside it: no connection,
    # so the parent still forks
    assert out.stdout.split() == ["False", "1", "True", "True", "True", "True"], out.stdout + out.stderr


def test_with_libsumo_as_traci_the_preload_leaves_traci_to_the_worker(tmp_path):
    # LIBSUMO_AS_TRACI makes `import traci` import libsumo itself: the parent would no longer be clean for fork
    env = {**os.environ, "PYTHONPATH": str(ROOT), "LIBSUMO_AS_TRACI": "quiet"}
    out = subprocess.run([sys.executable, "-c", PRELOAD], capture_output=True, text=True, env=env, cwd=tmp_path,
                         timeout=120)
    assert out.returncode == 0, out.stderr[-3000:]
    assert out.stdout.split()[:5] == ["False", "1", "True", "False", "True"], out.stdout + out.stderr


def test_a_traci_connection_and_only_a_connection_stops_the_fork(monkeypatch):
    # cosim.procs._clean_for_fork: a socket the workers would share, not the traci package itself
    import types

    from cosim import procs

    fake = types.ModuleType("traci")
    conn = types.ModuleType("traci.connection")
    monkeypatch.setitem(sys.modules, "traci", fake)
    monkeypatch.setitem(sys.modules, "traci.connection", conn)
    monkeypatch.delitem(sys.modules, "libsumo", raising=False)
    conn._connections = {}
    assert not procs._traci_connected()
    conn._connections = {"": object()}
    assert procs._traci_connected()
    del conn._connections  # another traci, without that registry: assumed connected
    assert procs._traci_connected()
    monkeypatch.delitem(sys.modules, "traci")
    assert not procs._traci_connected()


MASKED = r"""
import sys
import numpy as np
from cosim.prewarm import _no_masked_arrays_yet

with _no_masked_arrays_yet():
    held = np.ma  # the stand-in, as a module doing `from numpy import ma` here would keep it
    plain = isinstance(np.zeros(2), held.MaskedArray)  # numba's question: no masked array exists yet
    before = "numpy.ma" in sys.modules
    m = held.masked_array([1.0, 2.0], mask=[False, True])  # anything else of np.ma: the real module
    after = "numpy.ma" in sys.modules
    masked = isinstance(m, held.MaskedArray)  # and from then on its real class
print(plain, before, after, masked, np.ma is sys.modules["numpy.ma"])
"""

AFTER_WARM = r"""
import sys
import numba
import numpy as np
from numba.core.errors import NumbaTypeError
from cosim.scenario.model import load
from cosim import prewarm

sc = load(sys.argv[1])
prewarm.warm_kernels(sc, [v.name for v in sc.variants])
print("numpy.ma" in sys.modules, "ma" in vars(np))
first = numba.njit(lambda x: x[0])
try:  # numba still refuses a masked array, as without the warm-up
    first(np.ma.masked_array([1.0, 2.0]))
    print("accepted")
except NumbaTypeError as e:
    print("MaskedArray" in str(e), np.ma is sys.modules["numpy.ma"])
"""


def test_np_ma_is_a_stand_in_only_while_numpy_ma_is_not_imported(tmp_path):
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    out = subprocess.run([sys.executable, "-c", MASKED], capture_output=True, text=True, env=env, cwd=tmp_path,
                         timeout=120)
    assert out.returncode == 0, out.stderr[-3000:]
    assert out.stdout.split() == ["False", "False", "True", "True", "True"], out.stdout


def test_the_warm_up_leaves_numpy_ma_unimported_and_np_ma_numpy_s_own(tmp_path):
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    out = subprocess.run([sys.executable, "-c", AFTER_WARM, str(ROOT / "scenarios" / "paper_fig5.toml")],
                         capture_output=True, text=True, env=env, cwd=tmp_path, timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    assert out.stdout.split() == ["False", "False", "True", "True"], out.stdout

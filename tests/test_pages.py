"""cosim.pages: numpy's huge-page advice is off inside a run, as it was afterwards, and a user's
NUMPY_MADVISE_HUGEPAGE is left alone."""

from pathlib import Path

import pytest

from cosim import hosts
from cosim.harness import StringRun, simulate
from cosim.pages import _switch, small_pages
from cosim.profiles import Piecewise

switch = _switch()
pytestmark = pytest.mark.skipif(switch is None, reason="this numpy has no huge-page switch")


def advice() -> bool:
    """numpy's setting now."""
    from numpy._core import multiarray

    return bool(multiarray._get_madvise_hugepage())


@pytest.fixture
def advice_on(monkeypatch):
    monkeypatch.delenv("NUMPY_MADVISE_HUGEPAGE", raising=False)
    before = switch(True)
    yield
    switch(before)


def test_off_inside_and_restored(advice_on):
    with small_pages():
        assert advice() is False
    assert advice() is True
    with pytest.raises(KeyError):  # restored when the block ends with an error too
        with small_pages():
            raise KeyError("x")
    assert advice() is True


def test_a_users_choice_is_kept(advice_on, monkeypatch):
    monkeypatch.setenv("NUMPY_MADVISE_HUGEPAGE", "1")
    with small_pages():
        assert advice() is True


def _seen_during_steps(monkeypatch, go) -> set[bool]:
    seen: set[bool] = set()
    step = hosts.HostGroup.step

    def spy(self, m, dt):
        seen.add(advice())
        return step(self, m, dt)

    monkeypatch.setattr(hosts.HostGroup, "step", spy)
    go()
    return seen


def test_the_harness_steps_without_it(advice_on, monkeypatch):
    seen = _seen_during_steps(monkeypatch, lambda: simulate(StringRun(lead=Piecewise(20.0), duration=1.0, n_hosts=2)))
    assert seen == {False}
    assert advice() is True


TOML = ('[scenario]\nname = "p"\nnetwork = "motorway"\nduration = 2.0\n[hosts]\ncount = 1\nspeed_kmh = 60\n'
        'set_speed_kmh = 60\n[lead]\nspeed_kmh = 60\ngap = 40.0\n[variants.v]\ncontroller = "edacc"\n')


@pytest.mark.sumo
def test_a_variant_steps_without_it(advice_on, monkeypatch, tmp_path: Path):
    """run_variant_to_parquet (a worker's variant: its steps and its part log's read-backs)."""
    from cosim.runner import run_variant_to_parquet
    from cosim.scenario.model import load

    f = tmp_path / "s.toml"
    f.write_text(TOML)
    sc = load(f)
    res: dict = {}
    seen = _seen_during_steps(monkeypatch, lambda: res.update(run_variant_to_parquet(sc, "v", str(tmp_path / "part"))))
    assert not res["error"], res["error"]
    assert seen == {False}
    assert advice() is True


@pytest.mark.sumo
def test_the_parent_merges_without_it(advice_on, monkeypatch, tmp_path: Path):
    """run_scenario: the parent's merge and summary (and the forked workers inherit the setting)."""
    from cosim import runner
    from cosim.scenario.model import load

    f = tmp_path / "s.toml"
    f.write_text(TOML)
    seen: set[bool] = set()
    write = runner._write_results

    def spy(*a, **k):
        seen.add(advice())
        return write(*a, **k)

    monkeypatch.setattr(runner, "_write_results", spy)
    runner.run_scenario(load(f), tmp_path / "out", plot=False, quiet=True)
    assert seen == {False}
    assert advice() is True

"""Shared pytest configuration: the Hypothesis profiles.

Every property test in the suite runs under the "ci" profile unless told otherwise, so
that a green run means the same on every machine (issue 9, "Deterministic CI"):

* ``derandomize=True``: Hypothesis seeds its generator from a hash of each test
  function, so every run draws the same examples (for a given Hypothesis version,
  which pyproject.toml pins for this reason) and a failure reproduces everywhere;
* ``database=None``: no example database, so a failure seen on one machine cannot make
  another machine's run differ (the fixed regression tests hold every counter-example);
* ``deadline=None``: a harness example takes 0.1-3 s and its wall time depends on the
  machine's load; a timing-dependent verdict would break determinism (speed targets
  live in benchmarks/, never in tests);
* ``HealthCheck.too_slow`` suppressed: the same reason, data generation is cheap but the
  health check times whole examples, which are slow by design (a closed-loop run each).

The "fuzz" profile is the wide random search (fresh randomness, many examples, the
local example database so that a found failure is replayed first next time).  It is
what ``python -m cosim.fuzz`` uses; ``pytest --hypothesis-profile=fuzz`` or
``HYPOTHESIS_PROFILE=fuzz`` runs the suite's property tests with it.

The "mutation" profile is "ci" without shrinking (``HYPOTHESIS_PROFILE=mutation``, set by the
mutation run's command in docs/testing.md): the same examples, and a failure ends the test at once.
"""

from __future__ import annotations

import os

import pytest
from hypothesis import HealthCheck, Phase, settings

settings.register_profile(
    "ci",
    derandomize=True,
    database=None,
    deadline=None,
    print_blob=True,
    suppress_health_check=[HealthCheck.too_slow],
)
settings.register_profile(
    "fuzz",
    derandomize=False,
    deadline=None,
    max_examples=1000,
    print_blob=True,
    suppress_health_check=[HealthCheck.too_slow],
)
# The mutation run (docs/testing.md): the "ci" draws, without shrinking a failure.  A mutant is
# decided by whether a test fails, not by the smallest example that fails; shrinking a failure of
# a closed-loop property test took up to 40 CPU-s per mutant, three quarters of the first hour of
# a mutation run (every such mutant then hit mutmut's CPU limit and counted as a timeout).
settings.register_profile(
    "mutation",
    parent=settings.get_profile("ci"),
    phases=(Phase.explicit, Phase.reuse, Phase.generate),
    report_multiple_bugs=False,
)
# `pytest --hypothesis-profile NAME` (the hypothesis pytest plugin) loads a profile after
# this; without it the environment variable, then "ci", decides.
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))


@pytest.hookimpl(tryfirst=True)  # before any plugin's hook: pytest-xdist reads the groups from the marks
def pytest_collection_modifyitems(config, items):
    """Keep on one xdist worker the tests of a file that share a module-scoped fixture; then, under a
    derandomised profile, refuse a property test that opts out of it (its own
    @settings(derandomize=False) or a database that replays old failures)."""
    _group_module_fixtures(items)
    if not settings.default.derandomize:
        return
    bad = []
    for item in items:
        fn = getattr(item, "obj", None)
        if getattr(fn, "is_hypothesis_test", False):
            s = getattr(fn, "_hypothesis_internal_use_settings", settings.default)
            if not s.derandomize or s.database is not None:
                bad.append(item.nodeid)
    if bad:
        raise pytest.UsageError("property tests that are not derandomised under the CI profile: " + ", ".join(bad))


def _group_module_fixtures(items) -> None:
    """pyproject.toml runs the suite with pytest-xdist's ``--dist loadgroup``: single tests go to
    whichever worker is free, except those marked ``xdist_group(name)``, which one worker runs together.
    A test that uses a module-scoped fixture (a Fig. 5 run, every bad input through the command) gets
    its file's group, so that the fixture is computed once and not once per worker."""
    for item in items:
        defs = getattr(getattr(item, "_fixtureinfo", None), "name2fixturedefs", {})
        if any(str(getattr(d, "scope", "function")) == "module" for ds in defs.values() for d in ds):
            item.add_marker(pytest.mark.xdist_group(item.module.__name__))

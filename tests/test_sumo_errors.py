"""SUMO's errors are told from cosim's by their classes, not their names (cosim.sumo.session.api_errors).

The bridge turns an error that SUMO reports (a TraCIException or FatalTraCIError of the API in
use) into a BridgeError, the one line a user reads; any other exception is a bug of cosim's and
keeps its class and traceback.  Before, run_variant matched the class *name*, and the insertion
turned every exception into "cannot add ..."."""

from pathlib import Path

import libsumo
import pytest
import traci

from cosim.scenario.model import load
from cosim.sumo import bridge
from cosim.sumo.bridge import (
    BridgeError,
    CoSimulation,
    SumoSession,
    run_variant,
    sumo_args,
)
from cosim.sumo.session import api_errors

pytestmark = pytest.mark.sumo

SCENARIO = """
[scenario]
name = "errors"
network = "motorway"
duration = 2.0

[hosts]
count = 1
speed_kmh = 60
set_speed_kmh = 60

[lead]
speed_kmh = 60
gap = 40.0

[variants.v]
controller = "edacc"
"""


class TraCIException(Exception):  # noqa: N818 - named as SUMO's, but not SUMO's: cosim's own bug
    """An exception of another module that happens to carry the name of SUMO's."""


def scenario(tmp_path: Path):
    f = tmp_path / "s.toml"
    f.write_text(SCENARIO)
    return load(f)


def test_api_errors_are_the_classes_each_api_raises():
    assert api_errors(libsumo) == (libsumo.TraCIException, libsumo.FatalTraCIError)
    assert api_errors(traci) == (traci.TraCIException, traci.FatalTraCIError)  # (sumo-gui's API)
    with pytest.raises(api_errors(libsumo)):  # what libsumo itself raises for a call it cannot answer
        libsumo.vehicle.getSpeed("no such vehicle")  # (no simulation loaded here: a FatalTraCIError)


@pytest.mark.parametrize("error, converted", [
    (libsumo.TraCIException("vehicle 'x' is not known"), True),
    (libsumo.FatalTraCIError("connection closed by SUMO"), True),
    (TraCIException("a look-alike"), False),  # the name alone converted it before
    (RuntimeError("a bug of cosim's"), False),
])
def test_run_variant_turns_sumo_errors_alone_into_a_bridge_error(tmp_path, monkeypatch, error, converted):
    sc = scenario(tmp_path)

    def fail(self, session, writer, progress=None):
        raise error

    monkeypatch.setattr(CoSimulation, "run", fail)
    expected = BridgeError if converted else type(error)
    with pytest.raises(expected) as e:
        run_variant(sc, sc.variant("v"), tmp_path / "w", writer=None)
    assert type(e.value) is expected
    if converted:
        assert str(e.value) == f"SUMO: {error}"


def test_a_failed_start_of_sumo_is_a_bridge_error(tmp_path, monkeypatch):
    """SUMO refuses its command line: the error it reports, as one line, from the session's first moment."""
    sc = scenario(tmp_path)
    monkeypatch.setattr(bridge, "sumo_args", lambda *a, **k: ["-n", str(tmp_path / "missing.net.xml")])
    with pytest.raises(BridgeError, match=r"^SUMO: "):  # (SUMO writes the details to stderr)
        run_variant(sc, sc.variant("v"), tmp_path / "w", writer=None)


def insert_with(tmp_path, sc, obj: str, method: str, error: Exception, converted: bool, message: str) -> None:
    """CoSimulation.insert with the SUMO API's `obj`.`method` (vehicle.add, lane.setAllowed) raising
    `error`: a BridgeError `message` when `converted`, else the error itself."""
    cs = CoSimulation(sc, sc.variant("v"), tmp_path / "w")
    with SumoSession(sumo_args(sc, cs.net, cs.additional_file())) as s:
        target = getattr(s.api, obj)
        real = getattr(target, method)

        def fail(*a, **k):
            raise error

        setattr(target, method, fail)
        try:
            expected = BridgeError if converted else type(error)
            with pytest.raises(expected) as e:
                cs.insert(s.api)
            assert type(e.value) is expected
            if converted:
                assert str(e.value) == message
        finally:
            setattr(target, method, real)


@pytest.mark.parametrize("error, converted", [
    (libsumo.TraCIException("invalid departLane"), True),
    (TraCIException("a look-alike"), False),
    (ValueError("a bug of cosim's"), False),
])
def test_an_insertion_turns_sumo_errors_alone_into_a_bridge_error(tmp_path, error, converted):
    insert_with(tmp_path, scenario(tmp_path), "vehicle", "add", error, converted, f"cannot add host0: {error}")


@pytest.mark.parametrize("error, converted", [
    (libsumo.TraCIException("Lane 'mw0_1' is not known"), True),
    (TraCIException("a look-alike"), False),
    (KeyError("a bug of cosim's"), False),
])
def test_a_lane_closure_turns_sumo_errors_alone_into_a_bridge_error(tmp_path, error, converted):
    f = tmp_path / "s.toml"
    f.write_text(SCENARIO.replace("[variants.v]", '[sumo]\nclosed_lanes = ["mw0_1"]\n\n[variants.v]'))
    insert_with(tmp_path, load(f), "lane", "setAllowed", error, converted,
                f"sumo.closed_lanes: cannot close 'mw0_1': {error}")

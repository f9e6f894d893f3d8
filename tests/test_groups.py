"""The group registry (cosim.hosts.GROUPS): every controller a scenario accepts builds its group there."""

from __future__ import annotations

import numpy as np
import pytest

from cosim.control.edacc import EDACC, Measurements
from cosim.control.params import ControllerParams
from cosim.control.plants import DrivelineVehicle, LagVehicle
from cosim.hosts import (
    GROUPS,
    HostBlock,
    HostGroup,
    SumoDriven,
    build_group,
    build_groups,
    group_slices,
)
from cosim.kinds import CONTROLLERS
from cosim.scenario import model


def test_the_scenario_accepts_exactly_the_registered_controllers():
    from cosim.hosts import BUILDERS
    from cosim.kinds import KINDS

    assert set(model.CONTROLLERS) == set(CONTROLLERS) == set(GROUPS) == set(KINDS)
    assert set(BUILDERS) == set(KINDS)  # a builder without a name would be left out of GROUPS unseen


def test_each_controller_builds_its_group():
    sumo = {"sumo-acc": "ACC", "sumo-cacc": "CACC", "krauss": "Krauss", "idm": "IDM"}
    assert set(CONTROLLERS) == {"edacc", "acc", "cc", "cacc"} | set(sumo)
    for name in CONTROLLERS:
        params = ControllerParams.for_controller(name) if name in ("edacc", "acc", "cc") else ControllerParams()
        g = build_group(HostBlock(3, name, "paper-car", "lag", params=params, set_speed=25.0), 20.0)
        assert g.n == 3 and g.label == name and (g.v_set == 25.0).all()
        if name in sumo:
            assert isinstance(g, SumoDriven) and not g.driven and g.sumo_model == sumo[name]
            assert GROUPS[name].sumo_model == sumo[name]
        elif name == "cacc":
            from cosim.control.cacc import CACC, CACCParams
            from cosim.hosts import CACCGroup

            assert isinstance(g, CACCGroup) and g.driven and GROUPS[name].v2v and GROUPS[name].sumo_model == ""
            assert isinstance(g.controller, CACC) and g.controller.p == CACCParams.from_controller(params)
            assert isinstance(g.plant, LagVehicle) and np.allclose(g.v, 20.0)
            hs = g.step(Measurements.free_road(3, 20.0, 25.0), 0.1)
            assert hs.v_next.shape == (3,) and hs.decision.v2v_degraded.shape == (3,)
        else:  # one upper controller in three configurations
            assert isinstance(g, HostGroup) and g.driven and GROUPS[name].sumo_model == ""
            # the block's params, with d_min's actuator lag taken from the lag plant's tau (0.5 s)
            assert isinstance(g.controller, EDACC) and g.controller.p == params.with_(actuator_lag=0.5)
            assert isinstance(g.plant, LagVehicle) and np.allclose(g.v, 20.0)
            hs = g.step(Measurements.free_road(3, 20.0, 25.0), 0.1)
            assert hs.v_next.shape == (3,)
    with pytest.raises(ValueError, match="controller must be one of"):
        build_group(HostBlock(1, "nobody"), 20.0)


def test_a_string_is_consecutive_groups():
    blocks = (HostBlock(2, "edacc", plant="driveline"), HostBlock(3, "acc", plant="lag",
              params=ControllerParams.for_controller("acc")), HostBlock(1, "sumo-acc"))
    groups = build_groups(blocks, 15.0)
    assert [type(g) for g in groups] == [HostGroup, HostGroup, SumoDriven]
    assert isinstance(groups[0].plant, DrivelineVehicle) and isinstance(groups[1].plant, LagVehicle)
    assert group_slices(groups) == [slice(0, 2), slice(2, 5), slice(5, 6)]


def test_the_plants_are_exactly_the_scenario_s_and_count_the_lag_the_kinds_say():
    """cosim.kinds names the plants and their lag rule for the scenario's checks, before anything
    is built; the built plant's actuator_lag is the same number (the driveline's lag is its own)."""
    from cosim.control.plants import PLANT_TYPES, make_plant
    from cosim.kinds import PLANTS, plant_lag
    from cosim.vehicle.params import paper_car

    assert tuple(PLANT_TYPES) == PLANTS == model.PLANTS == ("driveline", "lag")
    for tau in (0.05, 0.5, 1.7):
        assert plant_lag("lag", tau) == make_plant("lag", paper_car(), [20.0], tau=tau).actuator_lag == tau
        assert plant_lag("driveline", tau) == make_plant("driveline", paper_car(), [20.0], tau=tau).actuator_lag == 0.0
    with pytest.raises(KeyError):
        plant_lag("bicycle", 0.5)


def test_reading_a_scenario_builds_no_controller_and_compiles_nothing():
    """The scenario takes the names from cosim.kinds and the parameters from their data modules: loading
    and checking one imports no host group, controller law, plant, sensor suite or numba (cosim
    validate stays quick; tests/test_layers.py)."""
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    code = ("import sys; from cosim.scenario.check import validate_all; validate_all(sys.argv[1]); "
            "print(sorted(m for m in ('numba', 'cosim.hosts', 'cosim.control.plants', "
            "'cosim.control.edacc', 'cosim.control.cacc', 'cosim.sensors.suite', 'cosim.vehicle.kernels') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code, str(root / "scenarios" / "paper_fig5.toml")],
                         capture_output=True, text=True, cwd=root, check=True)
    assert out.stdout.strip() == "[]", out.stdout + out.stderr

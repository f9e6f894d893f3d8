"""The controller, plant and host-start names a scenario may use, and what each one is: data.

The scenario validates with these, cosim.hosts builds a group for each controller name
(cosim.hosts.GROUPS, made from KINDS: a name without a builder fails its import) and
cosim.control.plants builds each plant (PLANT_TYPES; tests/test_groups.py checks that both
cover exactly these names, and that a built plant counts the lag `plant_lag` says).  Held here, below the scenario and the hosts alike,
so that reading a scenario imports no controller, plant or compiled kernel (tests/test_layers.py).

* a controller name is one of the EDACC's configurations (edacc, acc, cc:
  ControllerParams.for_controller), Ploeg's CACC over V2V, or one of SUMO's own car-following
  models, which SUMO drives while cosim only observes (docs/sumo_models.md);
* a plant is the driveline (its lag is its own model's: the engine, the brake) or the paper's
  first-order lag plant (Eq. 12), whose time constant tau the controller's d_min counts as the
  actuator lag (docs/controller.md, Sec. 1).
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class ControllerKind:
    """What a controller name is."""

    sumo_model: str = ""  # SUMO's carFollowModel that drives these hosts; "" when cosim drives them
    v2v: bool = False  # the hosts beacon their a_des to the vehicle behind (Ploeg's CACC, cosim.v2v)
    edacc: bool = False  # a configuration of the one EDACC upper controller (ControllerParams.for_controller)


KINDS: dict[str, ControllerKind] = {
    "edacc": ControllerKind(edacc=True),
    "acc": ControllerKind(edacc=True),
    "cc": ControllerKind(edacc=True),
    "cacc": ControllerKind(v2v=True),
    "sumo-acc": ControllerKind(sumo_model="ACC"),
    "sumo-cacc": ControllerKind(sumo_model="CACC"),
    "krauss": ControllerKind(sumo_model="Krauss"),
    "idm": ControllerKind(sumo_model="IDM"),
}
CONTROLLERS: tuple[str, ...] = tuple(KINDS)  # the scenario's `controller` choices
EDACC_CONFIGS: tuple[str, ...] = tuple(k for k, c in KINDS.items() if c.edacc)
V2V_CONTROLLERS: tuple[str, ...] = tuple(k for k, c in KINDS.items() if c.v2v)
HOST_STARTS: tuple[str, ...] = ("standby", "engaged")  # the scenario's hosts.start


def controller_kind(controller: str) -> ControllerKind:
    try:
        return KINDS[controller]
    except KeyError:
        raise ValueError(f"controller must be one of {CONTROLLERS}, not {controller!r}") from None


@dataclass(frozen=True)
class PlantKind:
    """What a plant name is."""

    counts_tau: bool  # d_min counts the block's tau as the actuator lag (the lag plant, Eq. 12)

    def lag_for(self, tau: float) -> float:
        """s: the actuator lag d_min counts on this plant for a block whose lag time constant is tau."""
        return float(tau) if self.counts_tau else 0.0


PLANT_KINDS: dict[str, PlantKind] = {
    "driveline": PlantKind(counts_tau=False),  # no lag beyond reaction_time: the block's tau is the lag plant's only
    "lag": PlantKind(counts_tau=True),
}
PLANTS: tuple[str, ...] = tuple(PLANT_KINDS)  # the scenario's `plant` choices


def plant_lag(plant: str, tau: float) -> float:
    """s: the actuator lag d_min counts for hosts on plant `plant` with lag time constant `tau`
    (what the built plant's `actuator_lag` will be; for checks before anything is built)."""
    return PLANT_KINDS[plant].lag_for(tau)


__all__ = ["CONTROLLERS", "ControllerKind", "EDACC_CONFIGS", "HOST_STARTS", "KINDS", "PLANTS", "PLANT_KINDS",
           "PlantKind", "V2V_CONTROLLERS", "controller_kind", "plant_lag"]

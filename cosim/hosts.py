"""Host groups, and the one registry that maps a controller name to the group it builds.

Pure numpy.  Both worlds use it: the SUMO bridge and the SUMO-free harness.  A string of
hosts is a list of groups, each a block of consecutive string positions (front first):

* `HostGroup`: hosts that cosim drives.  It holds one `Controller` instance and one `Plant`
  instance (cosim.control.base), each vectorised over the group's hosts, and steps them
  together (a loop over groups, never over vehicles);
* `CACCGroup`: a HostGroup whose controller is Ploeg's CACC (cosim.control.cacc), with the
  simulated V2V channel (cosim.v2v) that brings each host its predecessor's desired
  acceleration.  A host's predecessor is the vehicle in front of it in the string: the host
  ahead in the same group, the last host of the group ahead when that group is a CACCGroup
  too, or the scripted lead when it beacons (`build_groups(lead_accel=...)`).  Any other
  predecessor (a lead without V2V, an EDACC, ACC, CC or SUMO-driven host) sends nothing: that
  host runs degraded, i.e. Ploeg's ACC (docs/strings.md, "CACC");
* `SumoDriven`: hosts that SUMO drives with one of its own car-following models (ACC, CACC,
  Krauss, IDM); cosim only observes and logs them.

`GROUPS` maps every controller name a scenario may use (cosim.kinds, where what each name is
is data) to its `GroupKind`, which builds the group; a new law is a new name there, a new
Controller class and a builder here, not a new branch in shared code.

Where the controller and plant kernels compose (an EDACC on either plant, compiled path),
`HostGroup.step` makes one compiled call for the checks, the EDACC and the LLC + plant
(cosim.control.fused); it gives what `controller.step` then `plant.actuate` give (tests/test_fused.py).

Timing of one controller step of length dt, starting at t:
  sense at t -> controller (mode, a_des) -> LLC (throttle, brake) -> plant integrates
  [t, t+dt] in dt/dt_plant substeps -> the world is told the speed at t+dt.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Protocol, Sequence

import numpy as np

from .control.base import Actuation, Controller, Plant
from .control.cacc import CACC, CACCParams
from .control.edacc import EDACC, Decision, Measurements
from .control.fused import fuse
from .control.params import ControllerParams
from .control.plants import make_plant
from .kinds import HOST_STARTS, KINDS, ControllerKind, controller_kind
from .v2v import ChannelParams, V2VChannel
from .vehicle.params import VehicleParams, preset

# a throttle at or above this is wide open (the lower-level controller clips it to 1,
# cosim.vehicle.engine.throttle_for): the powertrain can give no more acceleration
FULL_THROTTLE = 1.0 - 1e-9

__all__ = ["GROUPS", "Block", "CACCGroup", "Group", "HostBlock", "radar_partners",
           "HostGroup", "HostStep", "SumoDriven",
           "BUILDERS", "GroupKind", "build_group", "build_groups", "cosim_driven", "group_kind", "group_slices",
           "sumo_driven"]


class Block(Protocol):
    """What a group is built from: one block of consecutive string positions (the scenario's Block)."""

    count: int  # hosts in the block
    controller: str  # a key of GROUPS
    vehicle: str | VehicleParams  # a vehicle preset name (cosim.vehicle.params.PRESETS) or the parameters
    plant: str  # a key of cosim.control.plants.PLANT_TYPES
    tau: float  # s, time constant of the lag plant
    params: ControllerParams  # the controller's parameters, configured for `controller`
    set_speed: float  # m/s, the drivers' set speed
    # optional (read with getattr, defaults below): SUMO vType attributes of a SUMO-driven block,
    # ((name, value), ...); the CACC's parameters; the V2V channel of a CACC block
    # sumo: tuple[tuple[str, float], ...] = ()
    # cacc: CACCParams | None = None  (None: CACCParams.from_controller(params))
    # v2v: ChannelParams = ChannelParams()


@dataclass(frozen=True)
class HostBlock:
    """A Block (above) as a plain dataclass: for the harness, tests and callers without a scenario."""

    count: int
    controller: str = "edacc"
    vehicle: str | VehicleParams = "paper-car"
    plant: str = "driveline"
    tau: float = 0.5  # s, paper Sec. 3.2 (Eq. 12)
    params: ControllerParams = ControllerParams()
    set_speed: float = 60 / 3.6  # m/s, the paper's 60 km/h (Sec. 5)
    sumo: tuple[tuple[str, float], ...] = ()  # SUMO vType attributes (SUMO-driven blocks; SUMO_MODELS tunables)
    cacc: CACCParams | None = None  # a cacc block's CACC (None: CACCParams.from_controller(params))
    v2v: ChannelParams = ChannelParams()  # a cacc block's V2V channel


@dataclass
class HostStep:
    """What one step produced for a cosim-driven group (arrays of length n), the log's host columns."""

    decision: Decision
    actuation: Actuation

    @property
    def v_next(self) -> np.ndarray:
        return self.actuation.v_next


class HostGroup:
    """N hosts that cosim drives: one controller instance and one plant instance (both vectorised over N)."""

    driven = True  # cosim commands their speed
    sumo_model = ""  # SUMO car-following model of their vType: none, SUMO only executes setSpeed

    def __init__(self, controller: Controller, plant: Plant, *, label: str = "edacc", set_speed: float = np.inf):
        if controller.n != plant.n:
            raise ValueError(f"controller has {controller.n} hosts, plant {plant.n}")
        self.controller = controller
        self.plant = plant
        self.label = label  # the log's `controller` column
        self.n = plant.n
        self.v_set = np.full(self.n, float(set_speed))  # m/s, the drivers' set speed
        # one compiled call per step where the controller and plant kernels compose (an EDACC on
        # either plant, compiled path: cosim.control.fused), else the two calls below
        self._fused = fuse(controller, plant)
        self._full_load: np.ndarray | None = None  # bool per host: the plant was at full throttle last step

    @classmethod
    def build(cls, vehicle: VehicleParams, params: ControllerParams, v0, *, plant: str = "driveline",
              dt_plant: float = 0.01, tau: float = 0.5, label: str = "edacc",
              set_speed: float = np.inf) -> "HostGroup":
        """The usual group: an EDACC configured by `params` on the plant named `plant`."""
        v0 = np.atleast_1d(np.asarray(v0, float))
        p = make_plant(plant, vehicle, v0, dt_plant=dt_plant, tau=tau)
        return cls(EDACC(params.for_plant(p.actuator_lag), v0.size), p, label=label, set_speed=set_speed)

    @property
    def v(self) -> np.ndarray:
        return self.plant.v

    def step(self, m: Measurements, dt: float) -> HostStep:
        m.full_load = self._full_load  # the last step's: the controller's anti-windup (cosim.control.edacc)
        f = self._fused
        if f is not None and f.controller is self.controller and f.plant is self.plant:  # (not replaced since)
            decision, act = f.step(m, dt)
        else:
            decision = self.controller.step(m, dt)
            act = self.plant.actuate(decision.a_des, decision.engaged, m.grade, m.flat, dt)
        # NaN throttle (no engine): never at full load (a comparison with NaN is False and sets no
        # floating-point flag, so it needs no np.errstate)
        self._full_load = act.throttle >= FULL_THROTTLE
        return HostStep(decision, act)

    def engage(self) -> None:
        """Start engaged (cosim.control.edacc.EDACC.engage): in Cruise or Trail from the first step."""
        engage = getattr(self.controller, "engage", None)
        if engage is None:
            raise TypeError(f"{type(self.controller).__name__} cannot start engaged (it has no engage())")
        engage()


class CACCGroup(HostGroup):
    """N hosts with Ploeg's CACC (cosim.control.cacc) and their V2V links (cosim.v2v), link i
    carrying host i's predecessor's a_des.

    The channel is made at the first step (it needs the controller step dt) from the scenario
    seed and the block's index (`stream`), so that the loss draws of two CACC blocks differ.
    `upstream` (set by build_groups): where link 0's sender is -- the CACCGroup ahead (its last
    host's a_des of this step), the lead's acceleration per step, or None (no V2V: host 0 runs
    degraded).  Groups step front first (the bridge and the harness), so the group ahead has
    decided step k when this one sends its beacons of step k."""

    def __init__(self, controller: CACC, plant: Plant, channel: ChannelParams, *, seed: int = 42, stream: int = 0,
                 label: str = "cacc", set_speed: float = np.inf):
        super().__init__(controller, plant, label=label, set_speed=set_speed)
        self.channel_params = channel
        self.seed = int(seed)
        self.stream = int(stream)
        self.channel: V2VChannel | None = None
        self.upstream: "CACCGroup | np.ndarray | None" = None
        self.a_des = np.full(self.n, np.nan)  # m/s^2, this step's decision (what the group behind receives)
        self.k = 0  # controller steps taken
        # V2V partners by the radar instead of the string (traffic.penetration): per host, the index in
        # this group of the host whose beacons it receives, -1 for none; None: host i-1 (the string)
        self.partner: np.ndarray | None = None
        self._partner_before: np.ndarray | None = None

    def _sender0(self, k: int) -> float:
        up = self.upstream
        if up is None:
            return np.nan
        if isinstance(up, CACCGroup):
            return float(up.a_des[-1])
        return float(up[k]) if k < up.size else np.nan

    def step(self, m: Measurements, dt: float) -> HostStep:
        if self.channel is None:
            self.channel = V2VChannel.from_seed(self.channel_params, self.n, dt, self.seed, self.stream)
        k = self.k
        rx = self.channel.receive(k)
        decision = self.controller.step(m, dt, rx)
        self.a_des = decision.a_des
        if self.partner is None:
            sent = np.concatenate([[self._sender0(k)], decision.a_des[:-1]])
        else:
            sent = self._partner_beacons(decision.a_des)
        self.channel.send(k, np.nan_to_num(sent), present=np.isfinite(sent))  # a disengaged sender is silent
        self.k = k + 1
        act = self.plant.actuate(decision.a_des, decision.engaged, m.grade, m.flat, dt)
        return HostStep(decision, act)


    def set_partners(self, partner: np.ndarray) -> None:
        """This step's V2V partner of each host (index in the group, -1: none), e.g. its radar leader
        when that is a host of this group.  A link whose partner changes drops what it holds
        (V2VChannel.forget), so a beacon is never taken for another car's."""
        partner = np.asarray(partner, dtype=np.int64)
        if partner.shape != (self.n,) or (partner >= self.n).any() or (partner < -1).any():
            raise ValueError(f"partners must be {self.n} indices in [-1, {self.n}), not {partner!r}")
        if self.channel is not None and self._partner_before is not None:
            self.channel.forget(partner != self._partner_before)
        self._partner_before = partner
        self.partner = partner

    def _partner_beacons(self, a_des: np.ndarray) -> np.ndarray:
        """Link i carries its partner's a_des of this step, NaN (nothing sent) without a partner."""
        p = self.partner
        return np.where(p >= 0, a_des[np.maximum(p, 0)], np.nan)


class SumoDriven:
    """N hosts driven by SUMO's own car-following model `sumo_model` ("ACC", "CACC", "Krauss",
    "IDM"); cosim only observes them.

    The bridge gives them a vType with that model (cosim.sumo.additional.SUMO_MODELS): the
    block's time gap (SUMO's `tau`), set speed (maxSpeed), acceleration limits, and the SUMO
    attributes the block sets (`sumo_params`, ((name, value), ...)); SUMO's defaults otherwise."""

    driven = False

    def __init__(self, n: int, *, sumo_model: str, label: str, set_speed: float,
                 sumo_params: tuple[tuple[str, float], ...] = ()):
        self.n = int(n)
        self.sumo_model = sumo_model
        self.label = label  # the log's `controller` column
        self.v_set = np.full(self.n, float(set_speed))  # m/s
        self.sumo_params = tuple(sumo_params)


Group = HostGroup | SumoDriven
GroupFactory = Callable[..., Group]  # (block, vehicle, v0, dt_plant, *, seed, stream) -> Group


@dataclass(frozen=True)
class GroupKind:
    """How a controller name becomes a group: `build(block, vehicle, v0, dt_plant, seed=, stream=)`,
    and what the name is (`kind`, cosim.kinds: SUMO's model that drives the hosts, V2V)."""

    kind: ControllerKind
    build: GroupFactory

    @property
    def sumo_model(self) -> str:
        """SUMO's car-following model that drives the hosts (their vType's carFollowModel), "" when cosim drives them."""
        return self.kind.sumo_model

    @property
    def v2v(self) -> bool:
        """The hosts beacon their a_des to the vehicle behind (a CACCGroup)."""
        return self.kind.v2v


def cosim_driven(controller: type) -> GroupFactory:
    """Hosts that cosim drives: `controller(params, n)` (a Controller class) on the block's plant."""

    def build(block: Block, vehicle: VehicleParams, v0: np.ndarray, dt_plant: float, **_) -> HostGroup:
        plant = make_plant(block.plant, vehicle, v0, dt_plant=dt_plant, tau=block.tau)
        # d_min counts the plant's actuator lag (the lag plant's tau) unless the block's
        # params set ControllerParams.actuator_lag (docs/controller.md, Sec. 1)
        return HostGroup(controller(block.params.for_plant(plant.actuator_lag), v0.size), plant,
                         label=block.controller, set_speed=block.set_speed)

    return build


def sumo_driven(block: Block, vehicle: VehicleParams, v0: np.ndarray, dt_plant: float, **_) -> SumoDriven:
    """Hosts that SUMO drives with the car-following model of their controller name (cosim.kinds); cosim observes them."""
    return SumoDriven(v0.size, sumo_model=controller_kind(block.controller).sumo_model, label=block.controller,
                      set_speed=block.set_speed, sumo_params=tuple(getattr(block, "sumo", ())))


def cacc_driven(block: Block, vehicle: VehicleParams, v0: np.ndarray, dt_plant: float, *, seed: int = 42,
                stream: int = 0) -> CACCGroup:
    """Hosts with Ploeg's CACC over the block's V2V channel, on the block's plant."""
    plant = make_plant(block.plant, vehicle, v0, dt_plant=dt_plant, tau=block.tau)
    params = getattr(block, "cacc", None) or CACCParams.from_controller(block.params)
    return CACCGroup(CACC(params, v0.size), plant, getattr(block, "v2v", ChannelParams()), seed=seed,
                     stream=stream, label=block.controller, set_speed=block.set_speed)


# controller name -> what builds its group.  The names, and what each is, are cosim.kinds.KINDS (the
# scenario's `controller` choices): edacc, acc and cc are one upper controller (EDACC) in three
# configurations (ControllerParams.for_controller, carried by block.params); cacc is Ploeg's CACC over
# V2V; the others are SUMO's own models (their vTypes: cosim.sumo.additional.SUMO_MODELS,
# docs/sumo_models.md).  A new law is a new name in KINDS, a Controller class and a line here.
BUILDERS: dict[str, GroupFactory] = {
    "edacc": cosim_driven(EDACC),
    "acc": cosim_driven(EDACC),
    "cc": cosim_driven(EDACC),
    "cacc": cacc_driven,
    "sumo-acc": sumo_driven,
    "sumo-cacc": sumo_driven,
    "krauss": sumo_driven,
    "idm": sumo_driven,
}
GROUPS: dict[str, GroupKind] = {name: GroupKind(kind, BUILDERS[name]) for name, kind in KINDS.items()}


def group_kind(controller: str) -> GroupKind:
    controller_kind(controller)  # the one message for an unknown name
    return GROUPS[controller]


def build_group(block: Block, v0, dt_plant: float = 0.01, *, seed: int = 42, stream: int = 0) -> Group:
    """The group of one block, its hosts starting at speeds v0 (m/s, one per host).  `seed` and
    `stream` feed a CACC block's V2V loss draws (cosim.v2v.V2VChannel.from_seed)."""
    kind = group_kind(block.controller)
    v0 = np.broadcast_to(np.asarray(v0, float), (block.count,)).copy()
    vehicle = preset(block.vehicle) if isinstance(block.vehicle, str) else block.vehicle
    return kind.build(block, vehicle, v0, dt_plant, seed=seed, stream=stream)


def build_groups(blocks: Sequence[Block], v0: float, dt_plant: float = 0.01, start: str = "standby", *,
                 seed: int = 42, lead_accel: np.ndarray | None = None) -> list[Group]:
    """One group per block, in string order (front first), all hosts starting at v0 (m/s).

    start = "engaged": every cosim-driven group starts engaged (HostGroup.engage); SUMO-driven
    groups are SUMO's.  V2V wiring: a CACC group's first host receives the beacons of the last
    host of the group ahead when that group is a CACC group too; the first group's, those of
    the scripted lead when `lead_accel` is given (m/s^2 per controller step: the lead beacons
    its own acceleration).  Otherwise its predecessor has no V2V and it runs degraded."""
    if start not in HOST_STARTS:
        raise ValueError(f"start must be one of {HOST_STARTS}, not {start!r}")
    groups = [build_group(b, v0, dt_plant, seed=seed, stream=j) for j, b in enumerate(blocks)]
    for j, g in enumerate(groups):
        if isinstance(g, CACCGroup):
            ahead = groups[j - 1] if j else None
            if isinstance(ahead, CACCGroup):
                g.upstream = ahead
            elif j == 0 and lead_accel is not None:
                g.upstream = np.asarray(lead_accel, float)
    if start == "engaged":
        for g in groups:
            if g.driven:
                g.engage()
    return groups


def radar_partners(leaders: Sequence[str], ids: Sequence[str]) -> np.ndarray:
    """Per host, the index in `ids` of its radar leader (`leaders`: the leader's vehicle ID, "" for
    none), -1 when the leader is not one of `ids`: the V2V partners of CACC hosts drawn from the
    traffic (traffic.penetration), which follow whoever is ahead, not the string."""
    where = {v: i for i, v in enumerate(ids)}
    return np.fromiter((where.get(v, -1) for v in leaders), dtype=np.int64, count=len(ids))


def group_slices(groups: Sequence[Group]) -> list[slice]:
    """The string positions of each group: consecutive slices, front first."""
    out, lo = [], 0
    for g in groups:
        out.append(slice(lo, lo + g.n))
        lo += g.n
    return out

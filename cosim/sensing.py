"""One sensing path: a snapshot of what the hosts' sensors read at one step, and the groups' Measurements.

The SUMO bridge builds a `Snapshot` from libsumo (cosim.sumo.sensing), the SUMO-free harness
from its own state: the truth.  Both pass it through their `cosim.sensors.SensorSuite`
(`sense`: the nominal radar and the scenario's sensor faults), which returns the Snapshot the
sensors report; that one goes to `measurements` (each group's Measurements), the truth to
cosim.logrows (the log rows).  Nothing of a step travels anywhere else.

Every host array has one entry per host, in string order (position 0 first, behind the lead);
a group's hosts are a slice of them.  SI units.  Pure numpy.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .control.edacc import Measurements


class Labels:
    """A column of strings held as int32 codes into a list of words: ``words[codes[i]]`` is row i.

    What a string column travels as from the sensors (leader, edge) through cosim.logrows to the
    log writer (cosim.results.writer builds an arrow dictionary array from it), so that no step
    touches a Python string per vehicle.  `words` may be a list that its owner only appends to
    (codes stay valid).  ``np.asarray(labels)`` gives the object array of the strings, and
    indexing a row gives its string, so it reads like the object array it stands for."""

    __slots__ = ("codes", "words")

    def __init__(self, codes: np.ndarray, words):
        self.codes = codes
        self.words = words

    def __len__(self) -> int:
        return len(self.codes)

    @property
    def size(self) -> int:
        return len(self.codes)

    def __array__(self, dtype=None, copy=None):
        codes, n = self.codes, len(self.codes)
        if len(self.words) <= 8:  # few words (role, state, variant, ...): a masked fill per word, no gather
            out = np.empty(n, dtype=object)
            if n:
                lo, hi = int(codes.min()), int(codes.max())
                if lo == hi:
                    out.fill(self.words[lo])
                else:
                    for c in range(lo, hi + 1):
                        out[codes == c] = self.words[c]
        else:
            out = np.array(self.words, dtype=object)[codes]
        return out if dtype is None or dtype == object else out.astype(dtype)

    def __getitem__(self, i):
        if isinstance(i, (int, np.integer)):
            return self.words[self.codes[i]]
        return Labels(self.codes[i], self.words)

    def __eq__(self, other):  # elementwise, as an object array's ==
        if type(other) is Labels and other.words is self.words:  # one word list: the codes decide
            return self.codes == other.codes
        return np.asarray(self) == other

    def __ne__(self, other):  # elementwise, as an object array's != (not `not ==`, which is ambiguous)
        if type(other) is Labels and other.words is self.words:
            return self.codes != other.codes
        return np.asarray(self) != other

    __hash__ = None

    def __repr__(self) -> str:
        return f"Labels({np.asarray(self)!r})"


class Vocabulary(dict):
    """word -> code, for building Labels: new words get the next code; `words` lists them in code order."""

    def __init__(self, words=()):
        super().__init__()
        self.words: list[str] = []
        for w in words:
            self[w]

    def __missing__(self, word: str) -> int:
        code = len(self.words)
        self.words.append(word)
        self[word] = code
        return code

    def codes(self, values) -> np.ndarray:
        """The int32 codes of a sequence of strings (a Python lookup per value: for short columns)."""
        return np.fromiter(map(self.__getitem__, values), dtype=np.int32, count=len(values))


@dataclass
class Others:
    """The non-host vehicles logged at one step (lead, cut-ins, traffic), arrays of length m."""

    vehicle: np.ndarray  # object: IDs
    role: np.ndarray  # object: "lead" | "cut_in" | "traffic"
    v: np.ndarray  # m/s
    x: np.ndarray  # m, distance driven since insertion
    edge: np.ndarray  # object: edge ID
    lane: np.ndarray  # int: lane index on that edge
    gap: np.ndarray  # m, bumper-to-bumper gap to its leader, NaN when none
    leader: np.ndarray  # object: the leader's ID, "" when none
    v_leader: np.ndarray  # m/s, NaN when none
    v_limit: np.ndarray  # m/s, legal limit of its lane

    @classmethod
    def empty(cls) -> "Others":
        o, f = np.empty(0, dtype=object), np.empty(0)
        return cls(o, o, f, f, o, np.empty(0, dtype=np.int64), f, o, f, f)

    @property
    def m(self) -> int:
        return self.vehicle.size


@dataclass
class Snapshot:
    """What the sensors of the n hosts read at time t, and where the hosts are (arrays of length n)."""

    t: float  # s, scenario time
    # --- sensors (the Measurements) -------------------------------------------------------
    v: np.ndarray  # m/s, own speed (wheel speed sensor)
    gap: np.ndarray  # m, radar: bumper-to-bumper gap to the leader within range, inf when none
    leader: np.ndarray | Labels  # radar: the leader's ID, "" when none in range
    v_leader: np.ndarray  # m/s, radar: the leader's speed, NaN when none
    v_limit: np.ndarray  # m/s, GPS: legal limit here (inf when unknown)
    next_limit: np.ndarray  # m/s, GPS: the next different limit ahead (inf when none)
    next_limit_dist: np.ndarray  # m, GPS: distance to it (inf when none)
    grade: np.ndarray  # rad, road slope, positive uphill
    flat: np.ndarray  # bool, tyre-pressure sensor
    set: np.ndarray  # bool, SET button
    fault: np.ndarray  # bool, Fault flag
    # --- position (the log) ---------------------------------------------------------------
    x: np.ndarray  # m, distance driven since insertion
    edge: np.ndarray | Labels  # edge ID
    lane: np.ndarray  # int: lane index on that edge
    # --- the other vehicles to log (only on steps that need them) ---------------------------
    others: Others | None = None
    # --- set by the sensor models (cosim.sensors.SensorSuite.read), None in the world's own ------
    new_target: np.ndarray | None = None  # bool: the radar's track is a new object this step

    @property
    def n(self) -> int:
        return self.v.size


def sense(suite, snap: Snapshot) -> Snapshot:
    """What the hosts' sensors report of the true `snap`: `suite.read(snap)` (a cosim.sensors.SensorSuite),
    or `snap` itself when `suite` is None (ideal sensors, no target IDs for the plausibility checks)."""
    return snap if suite is None else suite.read(snap)


def measurements(snap: Snapshot, hosts: slice, v_set: np.ndarray) -> Measurements:
    """The Measurements of the hosts `hosts` (a slice of string positions), with their set speeds (m/s)."""
    if hosts.start == 0 and hosts.stop == snap.v.size and hosts.step is None:  # every host: no views needed
        return Measurements(
            v=snap.v, gap=snap.gap, v_leader=snap.v_leader, v_set=v_set, v_limit=snap.v_limit,
            next_limit=snap.next_limit, next_limit_dist=snap.next_limit_dist, grade=snap.grade,
            flat=snap.flat, set=snap.set, fault=snap.fault, new_target=snap.new_target,
        )
    return Measurements(
        v=snap.v[hosts], gap=snap.gap[hosts], v_leader=snap.v_leader[hosts], v_set=v_set,
        v_limit=snap.v_limit[hosts], next_limit=snap.next_limit[hosts],
        next_limit_dist=snap.next_limit_dist[hosts], grade=snap.grade[hosts],
        flat=snap.flat[hosts], set=snap.set[hosts], fault=snap.fault[hosts],
        new_target=None if snap.new_target is None else snap.new_target[hosts],
    )


__all__ = ["Labels", "Others", "Snapshot", "Vocabulary", "measurements", "sense"]

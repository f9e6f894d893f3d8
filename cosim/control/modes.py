"""The EDACC modes (paper Sec. 4, Fig. 2-3, Table 2).

OFF, and ON = {Standby, Active}, Active = {Cruise, Trail, Brake, Speed_Limit, Flat}.
The paper numbers its states in Table 2's row IDs: 0 Standby, 1 Cruise, 2 Trail,
3 Brake, 4 Speed_Limit ("12" is Cruise -> Trail).  `Mode.label` is the paper's name,
which the log writes in its `state` column.
"""

from __future__ import annotations

from enum import IntEnum


class Mode(IntEnum):
    OFF = 0
    STANDBY = 1
    CRUISE = 2
    TRAIL = 3
    BRAKE = 4
    SPEED_LIMIT = 5
    FLAT = 6

    @property
    def label(self) -> str:
        return LABELS[self]

    @property
    def paper_id(self) -> str:
        """The digit Table 2 uses for this state in its row IDs ('' where it has none)."""
        return PAPER_IDS.get(self, "")


LABELS = {
    Mode.OFF: "OFF",
    Mode.STANDBY: "Standby",
    Mode.CRUISE: "Cruise",
    Mode.TRAIL: "Trail",
    Mode.BRAKE: "Brake",
    Mode.SPEED_LIMIT: "Speed_Limit",
    Mode.FLAT: "Flat",
}
PAPER_IDS = {Mode.STANDBY: "0", Mode.CRUISE: "1", Mode.TRAIL: "2", Mode.BRAKE: "3", Mode.SPEED_LIMIT: "4"}

ACTIVE = frozenset({Mode.CRUISE, Mode.TRAIL, Mode.BRAKE, Mode.SPEED_LIMIT, Mode.FLAT})
ON = ACTIVE | {Mode.STANDBY}
SPEED_CONTROL = frozenset({Mode.CRUISE, Mode.SPEED_LIMIT})  # modes whose law is the PI cruise controller
ALL = frozenset(Mode)

# numpy-friendly lookup: label of each mode value
LABEL_ARRAY = tuple(LABELS[Mode(i)] for i in range(len(Mode)))

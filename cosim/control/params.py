"""Controller parameters, frozen, with units and sources.

`ControllerParams()` is cosim's default EDACC.  `ControllerParams.paper()` keeps the
paper's printed PI gains, which do not work (see `docs/controller.md` and
tests/test_controller.py): with the tau = 0.5 s lag in the loop the cruise loop
tau s^3 + s^2 + k_p s + k_I fails Routh-Hurwitz (k_p < tau k_I).

Default PI gains: pole placement on the paper's own design model (Eq. 12, tau = 0.5 s).
With u = k_p e + k_I int(e) and a = u / (tau s + 1), the closed loop is
    tau s^3 + s^2 + k_p s + k_I = 0.
Placing all three poles at s = -p needs 3 p = 1 / tau, so p = 2/3 1/s, and then
k_p = 3 tau p^2 = 2/3 1/s and k_I = tau p^3 = 4/27 1/s^2.  The PI's zero at
-k_I/k_p would make the response overshoot; a reference prefilter 1/(T_f s + 1) with
T_f = k_p/k_I cancels it (`reference_filter`), so that the closed loop from v_ref to v
is k_I / (tau s^3 + s^2 + k_p s + k_I): three poles at -2/3 1/s, no zero, no overshoot.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, fields, replace

TAU_DESIGN = 0.5  # s, paper Sec. 3.2: the first-order lag of Eq. 12
EXCERPT = 40  # characters of an offending value quoted in a message (a value can be huge)


def _excerpt(x) -> str:
    r = repr(x)
    return r if len(r) <= EXCERPT else r[:EXCERPT - 3] + "..."


def check_field_types(obj, label: str) -> None:
    """ValueError, naming the field, unless every field of the frozen dataclass `obj` has the type
    its annotation says: `bool` a bool; `float` (or int) a finite real number, not a bool; `str` a
    string; `X | None` also None.  Run first in __post_init__, so that a range check never
    compares a string (which raised a bare TypeError: `CACCParams(kd="0.7")`, issue 9)."""
    for f in fields(obj):
        ann, x = str(f.type), getattr(obj, f.name)
        if x is None and "None" in ann:
            continue
        if "bool" in ann:
            what, ok = "true or false", isinstance(x, bool)
        elif "float" in ann or "int" in ann:
            what = "a number"
            ok = isinstance(x, numbers.Real) and not isinstance(x, bool)
            if ok and not math.isfinite(x):
                what, ok = "a finite number", False
        elif "str" in ann:
            what, ok = "a string", isinstance(x, str)
        else:
            continue
        if not ok:
            raise ValueError(f"{label} {f.name} = {_excerpt(x)}: expected {what}")
_P = 1.0 / (3.0 * TAU_DESIGN)  # 1/s, triple pole of the cruise loop


@dataclass(frozen=True)
class ControllerParams:
    # --- which functions the controller has (variants of the paper's comparisons) ---
    use_leader: bool = True  # False: conventional cruise control (cc), ignores the radar
    use_speed_limit: bool = True  # False: plain ACC, no Speed_Limit mode
    use_flat: bool = True  # False: plain ACC, no Flat mode

    # --- spacing policy (paper Eq. 11 and Sec. 3.1) ---
    time_headway: float = 1.5  # s, h (t_h in Eq. 11); ACC norm ISO 15622 allows >= 0.8 s
    standstill_gap: float = 5.0  # m, d0, bumper-to-bumper gap at standstill
    max_decel: float = 4.9  # m/s^2, maximum braking of both cars for d_min (paper Sec. 3.1)
    reaction_time: float = 0.3  # s, radar + actuator delay in d_min (brake lag 0.1 s + sampling)
    actuator_lag: float | None = None  # s, first-order lag tau between a_des and a, added to reaction_time
    # in d_min (a lag tau brakes, after its transient, like a dead time tau: v -> v0 - b (t - tau)).
    # None: taken from the plant where the host group is built (cosim.hosts: the lag plant's tau,
    # paper Eq. 12, 0.5 s; 0 for the driveline, whose brake lag is in reaction_time); 0 elsewhere
    min_gap_floor: float = 2.0  # m, d_min at standstill
    max_headway: float = 3.0  # s, d_max >= d0 + max_headway * v
    max_gap_margin: float = 10.0  # m, d_max >= d_des + this
    comfort_decel: float = 1.5  # m/s^2, d_max leaves room to match a slower leader at this decel;
    # also the strongest deceleration Trail's speed cap (never above v_ref) asks for
    radar_range: float = 150.0  # m, leaders farther away are not seen (long-range ACC radar)

    # --- cruise PI (paper Eq. 13) ---
    kp: float = 3.0 * TAU_DESIGN * _P * _P  # 1/s, k_p (pole placement, see module doc) = 0.667
    ki: float = TAU_DESIGN * _P ** 3  # 1/s^2, k_I = 0.148
    reference_filter: bool = True  # prefilter v_ref by 1/(T_f s + 1), T_f = k_p / k_I (cancels the PI zero)

    # --- trail (Rajamani, Vehicle Dynamics and Control, Sec. 6.x, constant time gap) ---
    trail_law: str = "rajamani"  # "rajamani" or "pid" (the paper's PID-on-spacing option)
    lam: float = 0.4  # 1/s, lambda of a_des = -(1/h)(eps_dot + lambda delta)
    pid_kp: float = 0.23  # 1/s^2, on the spacing error gap - d_des (SUMO's ACC gapControlGainSpace, 0.23)
    pid_kd: float = 0.8  # 1/s, on its derivative v_l - v - h a (SUMO's ACC gapClosingControlGainSpeed, 0.8)
    pid_ki: float = 0.0  # 1/s^3, on its integral

    # --- limits (paper Sec. 3.1) ---
    a_min: float = -4.9  # m/s^2
    a_max: float = 2.45  # m/s^2
    jerk_limit: float | None = 2.5  # m/s^3, rate limit on a_des outside Brake and Flat (None: off);
    # ISO 15622's 1-s average jerk limit above 20 m/s (2.5 m/s^3, cosim.analysis.comfort), so
    # that normal ACC operation meets it at every speed (Fig. 5's cut-in reached 3.19 without it)

    # --- speed-limit look-ahead (GPS pre-entered data, paper Sec. 4) ---
    limit_lookahead: bool = True  # slow down before a lower limit so as to reach it at the sign
    limit_decel: float = 1.0  # m/s^2, deceleration planned for a coming lower limit

    # --- cut-in handling (issue 10; docs/controller.md "Cut-in handling") ---
    # A new leader inside d_des that is not closing in: the spacing reference is re-initialised to the
    # measured gap and recovers d_des at cutin_recovery_rate, as production ACCs tolerate a short gap
    # after a cut-in while it opens (Winner et al., Handbook of Driver Assistance Systems, 2016, ch. on
    # ACC: cut-in situations; Moon, Moon & Yi, Control Eng. Practice 17 (2009) 442-455, whose ACC brakes
    # only when the closing speed and gap call for it).  A closing intruder gets the unchanged laws
    # (and Brake below d_min).  These values are cosim's choice, checked against the comfort limits.
    cut_in_handling: bool = True  # False: the paper's CTH law at full gain on every cut-in
    cutin_recovery_rate: float = 1.0  # m/s, rate at which the reference returns to d_des; the host then
    # runs about this much slower than the intruder, well inside ISO 15622's comfort decel (the
    # measured peak on A10 is far below the 2 m/s^2 of Winner et al.'s comfortable ACC braking)
    cutin_gap_jump: float = 2.0  # m, a drop of the gap this much below what the last gap and closing
    # speed predict means a new radar target (a cut-in); the same leader moves (v_l - v) dt per step
    cutin_closing_tol: float = 0.2  # m/s, an intruder at most this much slower counts as not closing
    # (radar range-rate accuracy of an automotive long-range radar is about 0.1-0.3 m/s, Winner et al.)

    # --- state machine ---
    dwell: float = 0.5  # s, minimum time in a mode before a non-urgent transition
    gap_hysteresis: float = 2.0  # m
    speed_hysteresis: float = 0.5  # m/s
    standstill_speed: float = 0.05  # m/s, "stopped"

    # --- Flat (paper Sec. 4 and its ref. [16]) ---
    flat_hold: float = 2.0  # s, hold the acceleration command ("maintain the throttle momentarily")
    flat_jerk: float = 0.3  # m/s^3, then reduce it gradually
    flat_decel: float = 1.5  # m/s^2, to a gentle stop (no hard braking, |a| < 2 m/s^2)
    flat_emergency_decel: float = 3.0  # m/s^2, at most, even with a leader closer than d_min

    # --- the leader's deceleration in the Brake law (docs/controller.md, Brake) ---
    leader_accel_filter: float = 0.2  # s, time constant of the first-order low-pass on the leader's
    # acceleration (v_l(k) - v_l(k-1)) / dt; cosim's choice: 2 controller steps, so that a leader braking
    # at 4.9 m/s^2 reads 4.9 * (1 - exp(-t / 0.2 s)) (63 % after 0.2 s), far inside the host's own lag
    leader_accel_bound: float = 9.81  # m/s^2, |dv_l/dt| beyond 1 g (tyre friction, mu = 1) is no car's
    # motion: a new radar target (cut-in, cut-out), the estimate restarts from 0

    # --- plausibility checks (cosim.control.plausibility, docs/controller.md): a failure raises Fault ---
    plausibility: bool = True  # run the checks (a failed one latches Fault until SET is pressed again)
    check_range_jump: float = 3.0  # m, one-step range residual against the range rates (same object);
    # physics allows |relative accel| * dt^2 / 2 < 0.1 m at dt = 0.1 s; the rest is noise headroom
    check_rate_drift: float = 3.0  # m, leaky (1 s) sum of those residuals: range and range rate disagree
    check_stuck_motion: float = 1.0  # m, bit-identical readings while the host moved this far relative to them
    check_stuck_time: float | None = None  # s, bit-identical readings this long while the host drives
    # (> 1 m/s); None: off.  Only for a radar with a noise floor (a noise-free one repeats its values
    # at equilibrium): scenarios with the nominal radar set it to NOISY_STUCK_TIME (cosim.scenario.model)
    check_losses: float = 3.0  # -, target losses within about 2 s (a flickering radar; one is a cut-out)
    check_limit_legal: bool = False  # the map's limit must be a legal value (multiples of 5 km/h or 5 mph);
    # off: any limit of 5-150 km/h is plausible (scenarios and the fuzz use limits like 18 km/h)
    check_limit_jump: float | None = None  # m/s, an unannounced change of the map's limit by more than
    # this; None: off (SUMO's variable speed signs change limits that the map never announced)

    def __post_init__(self) -> None:
        check_field_types(self, "controller parameter")
        checks = {
            "time_headway": self.time_headway > 0,
            "standstill_gap": self.standstill_gap >= 0,
            "max_decel": self.max_decel > 0,
            "kp": self.kp >= 0,
            "ki": self.ki >= 0,
            "lam": self.lam > 0,
            "a_min": self.a_min < 0,
            "a_max": self.a_max > 0,
            "dwell": self.dwell >= 0,
            "flat_decel": 0 < self.flat_decel <= self.flat_emergency_decel,
            "leader_accel_filter": self.leader_accel_filter >= 0,
            "leader_accel_bound": self.leader_accel_bound > 0,
            "min_gap_floor": 0 <= self.min_gap_floor < max(self.standstill_gap, 1e-9) or self.standstill_gap == 0,
            "radar_range": self.radar_range > 0,
            "actuator_lag": self.actuator_lag is None or self.actuator_lag >= 0,
            "cutin_recovery_rate": self.cutin_recovery_rate > 0,
            "cutin_gap_jump": self.cutin_gap_jump > 0,
            "cutin_closing_tol": self.cutin_closing_tol >= 0,
        }
        for name, ok in checks.items():
            if not ok:
                raise ValueError(f"controller parameter {name} = {getattr(self, name)!r} is out of range")
        if self.trail_law not in ("rajamani", "pid"):
            raise ValueError(f"trail_law must be 'rajamani' or 'pid', not {self.trail_law!r}")
        if self.jerk_limit is not None and self.jerk_limit <= 0:
            raise ValueError("jerk_limit must be positive")

    @classmethod
    def paper(cls, **kw) -> "ControllerParams":
        """The paper's printed PI gains (Eq. 13): k_p = 0.473, k_I = 6.782, on the raw set-point."""
        return cls(kp=0.473, ki=6.782, reference_filter=False, **kw)

    @classmethod
    def for_controller(cls, name: str, **kw) -> "ControllerParams":
        """edacc: everything; acc: no Speed_Limit, no Flat, no cut-in handling (the paper's ACC); cc: conventional cruise, ignores the leader."""
        if name == "edacc":
            return cls(**kw)
        if name == "acc":
            return cls(**{"use_speed_limit": False, "use_flat": False, "cut_in_handling": False, **kw})
        if name == "cc":
            return cls(**{"use_leader": False, "use_speed_limit": False, "use_flat": False, "cut_in_handling": False,
                          **kw})
        raise ValueError(f"unknown controller {name!r}; cosim's own are edacc, acc, cc")

    @property
    def lag(self) -> float:
        """s: the actuator lag d_min counts (actuator_lag, 0 when None)."""
        return 0.0 if self.actuator_lag is None else float(self.actuator_lag)

    def for_plant(self, lag: float) -> "ControllerParams":
        """These parameters with actuator_lag = `lag` (s, the plant's) unless it was set explicitly."""
        return self if self.actuator_lag is not None else replace(self, actuator_lag=float(lag))

    def with_(self, **kw) -> "ControllerParams":
        return replace(self, **kw)


# ------------------------------------------------------------------ the CACC's (cosim.control.cacc)
# beside the EDACC's, so that the scenario reads them without the law (tests/test_layers.py)
@dataclass(frozen=True)
class CACCParams:
    time_headway: float = 0.5  # s, h (the CACC study); Ploeg 2011 drove h = 0.7 s
    standstill_gap: float = 5.0  # m, d0 (as cosim's EDACC, ControllerParams.standstill_gap)
    kp: float = 0.2  # 1/s^2, k_p, Ploeg et al. 2011
    kd: float = 0.7  # 1/s, k_d, Ploeg et al. 2011
    timeout: float = 0.3  # s: degraded when the last beacon is older (3 beacon periods at 10 Hz; cosim's choice)
    degraded_time_headway: float | None = None  # s, h while degraded; None: keep h (the issue: "unless configured")
    headway_rate: float = 0.2  # s/s, how fast the effective h moves to a new target (cosim's choice)
    speed_gain: float = 2.0 / 3.0  # 1/s, k_v of the cruise term (cosim's EDACC k_p, ControllerParams.kp)
    comfort_decel: float = 1.5  # m/s^2, the cruise term never asks for more braking (as the EDACC)
    radar_range: float = 150.0  # m (as the EDACC)
    # safety brake, d_min as the EDACC's (paper Sec. 3.1): floor + t_r v + closing^2 / (2 b_max)
    min_gap_floor: float = 2.0  # m
    reaction_time: float = 0.3  # s
    max_decel: float = 4.9  # m/s^2
    a_min: float = -4.9  # m/s^2 (paper Sec. 3.1)
    a_max: float = 2.45  # m/s^2 (paper Sec. 3.1)

    def __post_init__(self) -> None:
        check_field_types(self, "CACCParams:")  # first: the ranges below compare numbers
        checks = {
            "time_headway": self.time_headway > 0,
            "standstill_gap": self.standstill_gap >= 0,
            "kp": self.kp > 0,
            "kd": self.kd > 0,
            "timeout": self.timeout > 0,
            "degraded_time_headway": self.degraded_time_headway is None or self.degraded_time_headway > 0,
            "headway_rate": self.headway_rate > 0,
            "speed_gain": self.speed_gain > 0,
            "comfort_decel": self.comfort_decel > 0,
            "radar_range": self.radar_range > 0,
            "min_gap_floor": self.min_gap_floor >= 0,
            "reaction_time": self.reaction_time >= 0,
            "max_decel": self.max_decel > 0,
            "a_min": self.a_min < 0,
            "a_max": self.a_max > 0,
        }
        for name, ok in checks.items():
            if not ok:
                raise ValueError(f"CACCParams: {name} = {getattr(self, name)!r} is out of range")

    def with_(self, **kw) -> "CACCParams":
        return replace(self, **kw)

    @classmethod
    def from_controller(cls, p: "ControllerParams", **kw) -> "CACCParams":
        """The CACC of a scenario block: the spacing, sensing and limits of the block's
        ControllerParams `p` (the same as an EDACC host's), Ploeg's gains and the V2V timeout
        from `kw` (CACC_SETTABLE fields).  `p.kp`, the EDACC's cruise gain, is the cruise term's k_v."""
        shared = dict(time_headway=p.time_headway, standstill_gap=p.standstill_gap, speed_gain=p.kp,
                      comfort_decel=p.comfort_decel, radar_range=p.radar_range, min_gap_floor=p.min_gap_floor,
                      reaction_time=p.reaction_time, max_decel=p.max_decel, a_min=p.a_min, a_max=p.a_max)
        return cls(**{**shared, **kw})


# the CACCParams fields a scenario sets in a block's `cacc` table (the others come from `params`,
# CACCParams.from_controller; `timeout` from the `v2v` table)
CACC_SETTABLE: dict[str, str] = {
    "kp": "1/s^2, k_p on the spacing error (Ploeg et al. 2011: 0.2)",
    "kd": "1/s, k_d on its rate (Ploeg et al. 2011: 0.7)",
    "degraded_time_headway": "s, h while degraded (default: keep h)",
    "headway_rate": "s/s, how fast the effective h moves to a new target (0.2)",
}

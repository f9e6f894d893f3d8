"""numba kernel of the EDACC's plausibility checks: one call runs `Plausibility.apply` (or `detect`) for N hosts.

`plausibility_step` is the numpy code of cosim/control/plausibility.py (the reference) written
per host, operation by operation in the same order, so that both give the same numbers
(tests/test_plausibility_kernel.py).  The decay factors exp(-dt / CHECK_DRIFT_TAU) and
exp(-dt / CHECK_LOSS_TAU) and the thresholds are computed once in Python (`Plausibility`) and
passed in (`decay_drift`, `decay_loss`), so both paths use the identical numbers; no exp is evaluated here.

The check order (rows of `out`) is cosim.control.plausibility.CHECKS.
"""

from __future__ import annotations

import math

import numpy as np

from ..vehicle.jit import njit

# rows of `out`, in cosim.control.plausibility.CHECKS order
RANGE_JUMP, RATE_DRIFT, STUCK, DROPOUTS, LIMIT_VALUE, LIMIT_JUMP = range(6)

CHECK_RECORD = np.dtype([
    ("radar", "b1"),  # the radar checks run: use_leader and the radar reports object IDs
    ("limits", "b1"),  # the limit checks run: use_speed_limit
    ("strict", "b1"),  # check_limit_legal: compare with the table of legal limits
    ("has_stuck_time", "b1"), ("has_limit_jump", "b1"),
    ("range_jump", "f8"),  # m, check_range_jump
    ("rate_drift", "f8"),  # m, check_rate_drift
    ("stuck_motion", "f8"),  # m, check_stuck_motion
    ("stuck_time", "f8"),  # s, check_stuck_time - 1e-9 (as the numpy code compares)
    ("losses", "f8"),  # -, check_losses - 0.5
    ("moving", "f8"),  # m/s, CHECK_MOVING
    ("limit_lo", "f8"), ("limit_hi", "f8"),  # m/s, LIMIT_MIN - tol, LIMIT_MAX + tol
    ("limit_tol", "f8"),  # m/s, LIMIT_TOLERANCE in m/s
    ("announced_tol", "f8"),  # m/s, ANNOUNCED_TOLERANCE
    ("limit_jump", "f8"),  # m/s, check_limit_jump
], align=True)


@njit
def plausibility_step(rec, dt, decay_drift, decay_loss, legal, latch, s_gap, s_vl, s_v, s_drift, s_still, s_still_t, s_losses, s_limit,
                      s_next, set_prev, latched, failed, v, gap, vl, new_target, v_limit, next_limit, set_, out):
    """Plausibility.apply for all hosts (`latch`), or only Plausibility.detect (not `latch`); writes
    out (len(CHECKS), N) and returns the number of latched hosts (0 when not `latch`)."""
    r = rec[0]
    n_latched = 0
    for i in range(v.size):
        if latch:
            pressed = set_[i] and not set_prev[i]
            set_prev[i] = set_[i]
            if pressed:  # Plausibility._reset
                latched[i] = False
                for c in range(failed.shape[0]):
                    failed[c, i] = False
                s_gap[i] = np.inf
                s_vl[i] = np.nan
                s_drift[i] = 0.0
                s_still[i] = 0.0
                s_still_t[i] = 0.0
                s_losses[i] = 0.0
                s_limit[i] = np.nan
                s_next[i] = np.nan
        # --- Plausibility.detect for host i: out[:, i] and the host's state (written into this loop, not
        # a helper called per host: numba counts references of a helper's array arguments at every call,
        # about 0.17 us per host and step, even inlined)
        for c in range(out.shape[0]):
            out[c, i] = False
        if r.radar:
            has = math.isfinite(gap[i])
            same = has and math.isfinite(s_gap[i]) and not new_target[i]
            pred = s_gap[i] + 0.5 * ((s_vl[i] - s_v[i]) + (vl[i] - v[i])) * dt
            e = gap[i] - pred if same else 0.0
            out[RANGE_JUMP, i] = same and abs(e) > r.range_jump
            s_drift[i] = decay_drift * s_drift[i] + e if same else 0.0
            out[RATE_DRIFT, i] = abs(s_drift[i]) > r.rate_drift
            ident = same and gap[i] == s_gap[i] and vl[i] == s_vl[i]
            s_still[i] = s_still[i] + abs(vl[i] - v[i]) * dt if ident else 0.0
            s_still_t[i] = s_still_t[i] + dt if (ident and v[i] > r.moving) else 0.0
            stuck = s_still[i] > r.stuck_motion
            if r.has_stuck_time:
                stuck = stuck or s_still_t[i] >= r.stuck_time
            out[STUCK, i] = stuck
            lost = math.isfinite(s_gap[i]) and not has
            s_losses[i] = decay_loss * s_losses[i] + (1.0 if lost else 0.0)
            out[DROPOUTS, i] = s_losses[i] > r.losses
            s_gap[i] = gap[i] if has else np.inf
            s_vl[i] = vl[i] if has else np.nan
            s_v[i] = v[i]
        if r.limits:
            lim = v_limit[i]
            if math.isinf(lim):
                ok = True
            elif r.strict:
                ok = False
                for k in range(legal.size):
                    if abs(lim - legal[k]) <= r.limit_tol:
                        ok = True
            else:
                ok = lim >= r.limit_lo and lim <= r.limit_hi
            out[LIMIT_VALUE, i] = not ok
            d = abs(lim - s_limit[i])
            changed = math.isfinite(s_limit[i]) and math.isfinite(lim) and d > 1e-6
            announced = abs(lim - s_next[i]) <= r.announced_tol
            if r.has_limit_jump:
                out[LIMIT_JUMP, i] = changed and not announced and d > r.limit_jump
            s_limit[i] = lim
            s_next[i] = next_limit[i]
        if latch:
            if not latched[i]:
                new = False
                for c in range(out.shape[0]):
                    if out[c, i]:
                        new = True
                if new:
                    for c in range(out.shape[0]):
                        failed[c, i] = failed[c, i] or out[c, i]
                    latched[i] = True
            if latched[i]:
                n_latched += 1
    return n_latched

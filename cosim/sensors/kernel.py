"""numba kernel of the sensor suite: one call runs the radar chain of `SensorSuite.read` for N hosts.

`radar_step` is steps 1-5 of cosim/sensors/suite.py (the numpy reference, `SensorSuite._read_numpy`)
written per host, operation by operation in the same order, so that both give the same numbers
(tests/test_sensor_kernel.py):

1. ghosts (in fault order): where a ghost is closer than the present target, its distance, its
   speed minus the host's, its ID;
2. the delay line: this step's scene stored in slot k % depth, the scene of step max(k - lag, 0)
   read back (lag per host, clipped to depth - 1);
3. dropouts (in fault order), the nominal radar's noise floor, noise faults (in fault order);
4. the new-object flag (the ID differs from the last step's), the alpha-beta tracker;
5. the leader speed v + rate, the stuck output (frozen at its value when the fault began).

The random draws are not made here: the suite draws them from its numpy Generator in the order the
numpy path does and passes them in, so both paths read the same numbers.  IDs are integer codes
(the suite's vocabulary: equal codes are equal strings; 0 is "", no target).
"""

from __future__ import annotations

import math

import numpy as np

from ..vehicle.jit import njit, source_salt
from ..vehicle.kernels import fmax


def _kernels(salt: str):
    # `salt`: the hash of the modules whose kernels this calls (cosim.vehicle.jit.source_salt)

    @njit
    def radar_step(k, v, gap_in, vl_in, id_in,
                   g_mask, g_dist, g_speed, g_code,
                   h_gap, h_rate, h_id, lag,
                   d_mask, d_prob, d_draw,
                   noisy, sigma_gap, sigma_rate, e_nom,
                   q_mask, q_sg, q_sr, q_draw,
                   prev_id, filtered, alpha, beta, dt, r, rd,
                   stuck, frozen, frozen_gap, frozen_vl,
                   gap_out, vl_out, new_out):
        """SensorSuite.read's radar for all hosts (steps 1-5): state arrays in place, outputs filled.

        g_*: the active ghosts (mask (G, n), distance m, speed m/s, ID code); h_*: the delay line
        (depth, n); d_*: the active dropouts (mask (D, n), probability, draws (D, n) uniform);
        e_nom (2, n): the noise floor's standard normal draws; q_*: the active noise faults (mask
        (Q, n), sigma_gap m, sigma_rate m/s, draws (Q, 2, n)); r, rd: the tracker's state (m,
        m/s); stuck: the hosts with an active stuck fault."""
        salt  # noqa: B018 - part of numba's cache key
        n = v.size
        depth = h_gap.shape[0]
        slot = k % depth
        nan, inf = np.nan, np.inf
        for i in range(n):
            # 1. the scene and ghosts
            g = gap_in[i]
            rate = vl_in[i] - v[i] if math.isfinite(g) else nan
            code = id_in[i]
            for j in range(g_dist.size):
                if g_mask[j, i] and g_dist[j] < g:
                    g = g_dist[j]
                    rate = g_speed[j] - v[i]
                    code = g_code[j]
            # 2. latency
            if k == 0:  # before step 0 the world looked like step 0
                for s in range(depth):
                    h_gap[s, i] = g
                    h_rate[s, i] = rate
                    h_id[s, i] = code
            h_gap[slot, i] = g
            h_rate[slot, i] = rate
            h_id[slot, i] = code
            L = lag[i]
            if L > k:
                L = k
            if L > depth - 1:
                L = depth - 1
            row = (k - L) % depth
            g = h_gap[row, i]
            rate = h_rate[row, i]
            code = h_id[row, i]
            # 3. dropouts, noise floor, noise faults
            for j in range(d_prob.size):
                if d_mask[j, i] and d_draw[j, i] < d_prob[j]:
                    g = inf
                    rate = nan
                    code = 0
            if noisy:
                g = fmax(g + sigma_gap * e_nom[0, i], 0.0)
                rate = rate + sigma_rate * e_nom[1, i]
            for j in range(q_sg.size):
                if q_mask[j, i]:
                    g = fmax(g + q_sg[j] * q_draw[j, 0, i], 0.0)
                    rate = rate + q_sr[j] * q_draw[j, 1, i]
            new = code != prev_id[i]
            prev_id[i] = code
            # 4. tracking (AlphaBeta.step)
            if filtered:
                has = math.isfinite(g)
                start = has and (new or not math.isfinite(r[i]))
                r_p = r[i] + dt * rd[i]
                res = g - r_p
                r_f = r_p + alpha * res
                rd_f = rd[i] + beta * (rate - rd[i])
                if has:
                    r[i] = g if start else r_f
                    rd[i] = rate if start else rd_f
                else:
                    r[i] = inf
                    rd[i] = nan
                g = r[i]
                rate = rd[i]
            vl = v[i] + rate if math.isfinite(g) else nan
            # 5. stuck output
            st = stuck[i]
            if st and not frozen[i]:
                frozen_gap[i] = g
                frozen_vl[i] = vl
            frozen[i] = st
            if st:
                g = frozen_gap[i]
                vl = frozen_vl[i]
                new = False
            gap_out[i] = g
            vl_out[i] = vl
            new_out[i] = new

    return radar_step


radar_step = _kernels(source_salt("cosim.vehicle.kernels", "cosim.vehicle.jit"))

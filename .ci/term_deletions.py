#!/usr/bin/env python3
"""Prove that the suite kills the five term deletions of issue 9 ("Tests"); not run by CI.

For each deletion: copy cosim/ to a scratch folder, apply the deletion to
cosim/control/edacc.py there, run tests/test_control_terms.py against the copy, and
expect it to FAIL.  The worktree itself is never modified.

    python .ci/term_deletions.py            # all deletions
    python .ci/term_deletions.py b_brake_kin

The patterns are source lines of the numpy reference in edacc.py (updated on the laws
branch: d_min with the actuator lag, the Flat law's single emergency floor).  The copy runs
with COSIM_NO_NUMBA=1, so that the numpy code, which the deletion edits, is the code under
test (the numba kernel is checked equal to it by tests/test_kernels.py).  When edacc.py is
rewritten, a deletion whose pattern is not found is reported as "pattern not found" and must
be updated to the new text (the tests themselves need no change).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TARGET = "cosim/control/edacc.py"
DELETIONS: dict[str, tuple[str | None, str | None]] = {
    "control": (None, None),
    "a_dmin_closing": ("d_min = p.min_gap_floor + (p.reaction_time + p.lag) * v + closing2 / (2.0 * p.max_decel)",
                       "d_min = p.min_gap_floor + (p.reaction_time + p.lag) * v"),
    "b_brake_kin": ("a_brake = np.minimum(np.minimum(a_gap, np.nan_to_num(a_fol)), 0.0)",
                    "a_brake = np.minimum(a_gap, 0.0)"),
    "c_sat_both": ("integrate = pi_acts & ~(sat_hi & (e > 0)) & ~(sat_lo & (e < 0))", "integrate = pi_acts"),
    "c_sat_hi": ("integrate = pi_acts & ~(sat_hi & (e > 0)) & ~(sat_lo & (e < 0))",
                 "integrate = pi_acts & ~(sat_lo & (e < 0))"),
    "c_sat_lo": ("integrate = pi_acts & ~(sat_hi & (e > 0)) & ~(sat_lo & (e < 0))",
                 "integrate = pi_acts & ~(sat_hi & (e > 0))"),
    "d_dmax_margin": ("d_des + p.max_gap_margin,", "d_des,"),
    # the Flat law's floor as a whole, and its emergency level (the floor at the gentle
    # flat_decel instead: the pre-laws-branch law away from d_min)
    "e_flat_floor": ("a_flat = np.maximum(np.minimum(ramp, a_need), -p.flat_emergency_decel)",
                     "a_flat = np.minimum(ramp, a_need)"),
    "e_flat_emergency": ("a_flat = np.maximum(np.minimum(ramp, a_need), -p.flat_emergency_decel)",
                         "a_flat = np.maximum(np.minimum(ramp, a_need), -p.flat_decel)"),
    # safety branch (issue 9): the host's delay in the Brake law's kinematic term, and the Flat
    # law's emergency beyond flat_emergency_decel
    # (brakefix branch: the delay is in both conditions of following_decel; the leader's measured
    # deceleration replaces full braking, deleting it brakes as if the leader held its speed)
    "f_brake_kin_delay": ("T = p.reaction_time + p.lag  # s", "T = 0.0  # s"),
    "h_brake_leader_decel": ("b_lead = np.maximum(-self.a_lead, 0.0)", "b_lead = np.zeros(self.n)"),
    "g_flat_emergency": ("a_flat = flat_emergency(a_flat, a_fol, p)", "pass"),
}


def main(names: list[str]) -> int:
    bad = 0
    for name in names or list(DELETIONS):
        old, new = DELETIONS[name]
        with tempfile.TemporaryDirectory(prefix=f"cosim-{name}-") as tmp:
            copy = Path(tmp)
            shutil.copytree(ROOT / "cosim", copy / "cosim", ignore=shutil.ignore_patterns("__pycache__"))
            f = copy / TARGET
            text = f.read_text()
            if old is None:  # the control: the unmodified copy must pass
                pass
            elif text.count(old) != 1:
                print(f"{name}: pattern not found (code changed): update .ci/term_deletions.py")
                bad += 1
                continue
            else:
                f.write_text(text.replace(old, new))
            env = dict(os.environ, PYTHONPATH=str(copy), COSIM_NO_NUMBA="1")
            p = subprocess.run([sys.executable, "-m", "pytest", "-q", "-n", "0", "-p", "no:cacheprovider", "-x",
                                "--rootdir", str(ROOT), str(ROOT / "tests" / "test_control_terms.py")],
                               cwd=copy, env=env, capture_output=True, text=True)
            failed = [ln.split(" - ")[0] for ln in p.stdout.splitlines() if ln.startswith("FAILED")]
            if old is None:
                print(f"{name}: {'passes' if p.returncode == 0 else 'FAILS unmodified'}")
                bad += p.returncode != 0
            elif p.returncode == 0:
                print(f"{name}: SURVIVED")
                bad += 1
            else:
                print(f"{name}: killed by {failed[0].split('::')[-1] if failed else '(error) ' + p.stdout[-200:]}")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

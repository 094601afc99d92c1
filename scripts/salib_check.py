#!/usr/bin/env python3
"""Checks a [sensitivity] study's indices against SALib itself.

    python3 scripts/salib_check.py [RESULTS_FOLDER]   # default results/reference/sensitivity

Reads the folder's instances.csv (every run's draws, metrics and role in the Saltelli
design) and study.toml (the resolved study), rebuilds each output as mc-study apportions it
(a diverged run's output at the most a bounded run can have: ub = e_fail, ISE = e_fail² T,
the end-effector bound e_fail √((l1 + l2)² + l2²) + |l1 − l̂1| + |l2 − l̂2|), lays every
replicate out in SALib's order (per base row: A, A_B^1 … A_B^k, B) and runs
SALib.analyze.sobol.analyze(calc_second_order=False) on it. The mean over replicates of
SALib's S1 and ST must equal sensitivity.csv's `first` and `total` to 1e-12 (absolute, or
relative to indices above 1). Exits 1 on any difference, 2 if SALib is missing.

CI runs it (.ci/run) in a virtual environment with SALib from PyPI.
"""

import csv
import math
import sys
import tomllib
import warnings
from collections import defaultdict
from importlib.metadata import version

try:
    import numpy as np
    from SALib.analyze import sobol
except ImportError as e:  # pragma: no cover
    print(f"salib_check: SALib or numpy is not installed ({e})", file=sys.stderr)
    sys.exit(2)

OUTPUTS = ["ub", "diverged", "ise_1", "ise_2", "ee_ub"]
TOL = 1e-12


def main(folder: str) -> int:
    with open(f"{folder}/study.toml", "rb") as f:
        study = tomllib.load(f)
    keys = list(study["random"].keys())
    k = len(keys)
    design = study["sensitivity"]
    n, reps = int(design["base"]), int(design["replicates"])
    e_fail = float(study["sim"]["e_fail"])
    duration = float(study["sim"]["duration"])
    nominal = study["plant"]

    def output(o, r):
        if r["diverged"] == "true":
            if o == "ub":
                return e_fail
            if o == "diverged":
                return 1.0
            if o in ("ise_1", "ise_2"):
                return e_fail * e_fail * duration
            l1 = float(r.get("plant.l1") or nominal["l1"])
            l2 = float(r.get("plant.l2") or nominal["l2"])
            return (
                e_fail * math.sqrt((l1 + l2) ** 2 + l2 * l2)
                + abs(l1 - nominal["l1"])
                + abs(l2 - nominal["l2"])
            )
        return 0.0 if o == "diverged" else float(r[o])

    # (controller, cell) -> (replicate, matrix, row) -> run
    runs = defaultdict(dict)
    with open(f"{folder}/instances.csv", newline="") as f:
        for r in csv.DictReader(f):
            m = r["design_matrix"]
            if m == "AB":
                m = "AB:" + r["design_swapped"]
            runs[(r["controller"], int(r["cell"]))][
                (int(r["design_replicate"]), m, int(r["design_row"]))
            ] = r

    theirs = {}
    with open(f"{folder}/sensitivity.csv", newline="") as f:
        for r in csv.DictReader(f):
            theirs[(r["controller"], int(r["cell"]), r["output"], r["key"])] = r

    problem = {"num_vars": k, "names": keys, "bounds": [[0.0, 1.0]] * k}
    order = ["A"] + [f"AB:{key}" for key in keys] + ["B"]
    worst, compared, failures = 0.0, 0, []
    for (controller, cell), table in sorted(runs.items()):
        for o in OUTPUTS:
            s1 = np.zeros(k)
            st = np.zeros(k)
            used = 0
            for rep in range(reps):
                y = np.array(
                    [output(o, table[(rep, m, j)]) for j in range(n) for m in order]
                )
                a_b = np.r_[y[0 :: k + 2], y[k + 1 :: k + 2]]
                if np.ptp(a_b) <= np.finfo(float).eps:
                    continue  # mc-study skips a replicate without variance, as SALib zeroes it
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    si = sobol.analyze(
                        problem, y, calc_second_order=False, num_resamples=2, seed=1
                    )
                s1 += si["S1"]
                st += si["ST"]
                used += 1
            for i, key in enumerate(keys):
                row = theirs[(controller, cell, o, key)]
                if used < 2:
                    if row["status"] == "ok":
                        failures.append(f"{controller} {cell} {o} {key}: SALib finds no variance, mc-study does")
                    continue
                for name, mine in (("first", s1[i] / used), ("total", st[i] / used)):
                    value = float(row[name])
                    d = abs(value - mine) / max(1.0, abs(mine))
                    worst = max(worst, d)
                    compared += 1
                    if d > TOL:
                        failures.append(
                            f"{controller} cell {cell} {o} {key} {name}: SALib {mine!r}, sensitivity.csv {value!r}"
                        )
    print(
        f"salib_check {folder}: {compared} indices compared with SALib "
        f"{version('SALib')}; largest difference {worst:.2e} (tolerance {TOL:g})"
    )
    for f in failures:
        print("  " + f, file=sys.stderr)
    return 1 if failures or compared == 0 else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1] if len(sys.argv) > 1 else "results/reference/sensitivity"))

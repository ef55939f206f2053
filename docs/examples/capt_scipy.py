#!/usr/bin/env python3
"""scipy's linear_sum_assignment on the CAPT benchmark instances.

The instances are written by the coordinator benchmark:

    CAPT_INSTANCES_DIR=target/capt-instances \
        cargo bench -p swarm-coordinator --no-default-features --bench capt_families

Each file `{family}-n{N}.f64` holds N starts then N goals, x y z as
little-endian float64. This script builds the squared-distance matrix
(not timed), times `scipy.optimize.linear_sum_assignment` on it and prints
one Markdown row per instance: family, N, seconds, optimal cost (m²).

    python3 docs/examples/capt_scipy.py target/capt-instances --max-n 5000

Needs numpy and scipy (`pip install numpy scipy`).
"""

import argparse
import pathlib
import re
import time

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.spatial.distance import cdist


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dir", type=pathlib.Path, help="folder of {family}-n{N}.f64 files")
    ap.add_argument("--max-n", type=int, default=5000, help="skip instances larger than this")
    args = ap.parse_args()
    print("| family | N | scipy linear_sum_assignment (s) | cost (m²) |")
    print("|---|---:|---:|---:|")
    for path in sorted(args.dir.glob("*-n*.f64")):
        m = re.fullmatch(r"(.+)-n(\d+)\.f64", path.name)
        if not m:
            continue
        family, n = m.group(1), int(m.group(2))
        if n > args.max_n:
            continue
        pts = np.fromfile(path, dtype="<f8")
        if pts.size != 6 * n:
            raise SystemExit(f"{path}: {pts.size} numbers, expected {6 * n}")
        pts = pts.reshape(2 * n, 3)
        cost = cdist(pts[:n], pts[n:], "sqeuclidean")
        t0 = time.perf_counter()
        rows, cols = linear_sum_assignment(cost)
        dt = time.perf_counter() - t0
        print(f"| {family} | {n} | {dt:.2f} | {cost[rows, cols].sum():.6e} |", flush=True)


if __name__ == "__main__":
    main()

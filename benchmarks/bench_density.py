"""Benchmark of ``robacc plan --design density`` (:mod:`robacc.estimation.density`) on the UR10.

A 400 mm TCP box in front of the UR10 (x 404.6..804.6, y -200..200, z 61.7..461.7 mm: the
generic ISO cube's centre (604.6, 0, 261.7) mm of ``robacc plan --robot ur10``), tool down (RPY
180, 0, 0 deg), default metric. Rows: the grid of about 10^4 samples (step 19.0 mm) at coverage
0.5, 1 and 2, and the automatic step (what the CLI does by default). Timed per stage (IK of the
grid, cover, off-grid check of 1000 random points) in wall-clock and process CPU seconds (on a
shared machine the CPU time is the honest one), with the load average beside; one run each after
a warm-up. Also checks that every sample is covered, so the time is of a correct answer.

    .venv/bin/python benchmarks/bench_density.py [--coverage 0.5,1,2]
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from robacc.estimation.density import (
    CoverageMetric,
    box_samples,
    design_for_box,
    solve_in_branch,
)
from robacc.estimation.density import _frames as frames
from robacc.geometry.frames import matrix_from_rpy
from robacc.io.model_file import load_model

CENTRE = np.array([604.6, 0.0, 261.7]) * 1e-3
RPY = np.deg2rad([180.0, 0.0, 0.0])


def timed(f):  # type: ignore[no-untyped-def]
    w, c = time.perf_counter(), time.process_time()
    out = f()
    return out, time.perf_counter() - w, time.process_time() - c


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--coverage", default="0.5,1,2")
    args = ap.parse_args()
    model = load_model("ur10")
    lo, hi = CENTRE - 0.2, CENTRE + 0.2
    step = 0.4 / 21  # 22^3 = 10 648 samples
    p = box_samples(lo, hi, step)
    solve_in_branch(model, frames(p[:100], matrix_from_rpy(RPY)))  # warm-up (imports, caches)
    (_, ok, _), w, c = timed(lambda: solve_in_branch(model, frames(p, matrix_from_rpy(RPY))))
    print(
        f"UR10, 400 mm box, {p.shape[0]} samples (step {step * 1e3:.1f} mm): IK of the grid "
        f"{w:.2f} s wall, {c:.2f} s CPU ({ok.sum()} reachable); load {os.getloadavg()[0]:.1f}"
    )
    for r in (float(v) for v in args.coverage.split(",")):
        for label, st in (("fixed step", step), ("auto step", None)):
            d, w, c = timed(
                lambda st=st, r=r: design_for_box(
                    model, lo, hi, rpy=RPY, step=st, radius=r, metric=CoverageMetric()
                )
            )
            z = d.metric.embed(d.samples_q)
            assert d.max_distance <= r * (1 + 1e-9) and z.shape[0] == d.samples_q.shape[0]
            cd = d.check_distance
            assert cd is not None
            print(
                f"  coverage {r:g}, {label} ({d.step * 1e3:.1f} mm, {d.n_region} samples): "
                f"{d.n_poses} poses ({d.method}), max {d.max_distance:.3f}, p95 "
                f"{d.p95_distance:.3f}; off-grid max {cd.max():.3f}, p95 "
                f"{np.percentile(cd, 95):.3f}, {100 * np.mean(cd <= r):.1f} % within; "
                f"{w:.2f} s wall, {c:.2f} s CPU (IK + cover + check); load "
                f"{os.getloadavg()[0]:.1f}",
                flush=True,
            )


if __name__ == "__main__":
    main()

"""How the residual model's held-out gain depends on the *scaled* distance to the training poses:
the basis of ``robacc plan --design density``'s default coverage distance (an experiment).

Run from the repository root: ``.venv/bin/python benchmarks/experiments/density_coverage.py
[--seed 0] [--centres 2000] [--likelihood 1000]``.

Protocol: the within-series hold-out of ``residual_protocols.py`` (same seed, same split, same
physics and residual model): in each IPA series a random 20 % of the pose groups is held out, the
physics (``calibrate --compliance``: DH + probe + per-series bases + gravity compliance + tilt) is
calibrated on the other 80 % of all four series, and the residual model is fitted on the training
residuals. Each held-out row is binned by its nearest-neighbour distance to the training rows in
the scaled metric of :mod:`robacc.estimation.density` -- once with the default length scales
(:data:`robacc.estimation.density.DEFAULT_LENGTH_SCALES`), once with the fitted model's (per joint
the shortest of the three axis kernels, :func:`metric_from_residual_model`) -- and the 3-D RMS of
the physics and of physics + residual is given per bin. No setting looks at a test row.

Results (seed 0, defaults, 2026-12-16, residual model of the working tree at 18:50 UTC; 48 s CPU,
337 s wall at a load average of 12-17): 13442 training rows, 3369 test rows; physics 0.436 mm,
hybrid 0.195 mm.

  scaled NN distance (default scales)  n     physics  hybrid   cumulative hybrid [mm]
    [0.00, 0.25)                     2013    0.424    0.107    0.107
    [0.25, 0.50)                       97    0.441    0.154    0.110
    [0.50, 0.75)                      443    0.470    0.214    0.134
    [0.75, 1.00)                      242    0.454    0.288    0.154
    [1.00, 1.50)                      225    0.454    0.271    0.165
    [1.50, 2.00)                      159    0.429    0.332    0.177
    [2.00, 3.00)                      158    0.432    0.370    0.191
    [3.00,  inf)                       32    0.464    0.434    0.195
  fitted scales (0.066, 0.038, 0.171, 0.139, 2.116): [0.25, 0.5) 253 rows 0.147 mm,
    [0.5, 0.75) 184 rows 0.220 mm, [0.75, 1) 348 rows 0.276 mm (the other bins alike).
"""

from __future__ import annotations

import argparse
import itertools
import sys
import time
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

sys.path.insert(0, str(Path(__file__).resolve().parent))

import residual_protocols as rp

from robacc.estimation.density import CoverageMetric, metric_from_residual_model
from robacc.estimation.residual_model import fit_residual_model, pose_groups
from robacc.io import ipa_series_dir, read_ipa_series
from robacc.io.model_file import load_model

BINS = (0.0, 0.25, 0.5, 0.75, 1.0, 1.5, 2.0, 3.0, np.inf)


def split(series: dict, seed: int) -> tuple[dict, dict, list]:
    """The within-series split of residual_protocols.within_series (same rng use)."""
    rng = np.random.default_rng(seed)
    train, test, groups = {}, {}, []
    for k in rp.SERIES:
        s = series[k]
        g = pose_groups(s.q)
        held = rng.permutation(int(g.max()) + 1)[: round(0.2 * (int(g.max()) + 1))]
        is_test = np.isin(g, held)
        train[k] = (s.q[~is_test], s.p_tracker[~is_test])
        test[k] = (s.q[is_test], s.p_tracker[is_test])
        groups.append(np.char.add(f"{k}:", g[~is_test].astype(str)))
    return train, test, groups


def table(metric: CoverageMetric, q_tr, q_te, e_p, e_h) -> list[str]:
    d = cKDTree(metric.embed(q_tr)).query(metric.embed(q_te))[0]
    lines = [
        f"  metric: length scales {np.round(metric.length_scales, 3).tolist()} ({metric.source})",
        "    scaled NN distance      n   physics  hybrid [mm RMS 3-D]   cumulative: n  hybrid",
    ]
    for lo, hi in itertools.pairwise(BINS):
        m = (d >= lo) & (d < hi)
        c = d < hi
        if m.any():
            lines.append(
                f"    [{lo:4.2f}, {hi:4.2f})  {m.sum():7d}  {rp.rms_mm(e_p[m]):7.3f}  "
                f"{rp.rms_mm(e_h[m]):7.3f}            {c.sum():7d}  {rp.rms_mm(e_h[c]):.3f}"
            )
    return lines


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--centres", type=int, default=2000)
    ap.add_argument("--likelihood", type=int, default=1000)
    args = ap.parse_args()
    series = {k: read_ipa_series(ipa_series_dir(rp.ROOT, k)) for k in rp.SERIES}
    model = load_model("ur10")
    train, test, groups = split(series, args.seed)
    t0, c0 = time.perf_counter(), time.process_time()
    res = rp.physics(model, train, series["A"].T_flange_probe_init[:3, 3])
    q_tr = np.vstack([train[k][0] for k in rp.SERIES])
    r_tr = np.vstack([rp.base_residual(res, k, *train[k]) for k in rp.SERIES])
    hm = fit_residual_model(
        q_tr,
        r_tr,
        groups=np.concatenate(groups),
        n_centres=args.centres,
        n_likelihood=args.likelihood,
        rng=np.random.default_rng(args.seed + 1),
    )
    q_te = np.vstack([test[k][0] for k in rp.SERIES])
    e_p = np.vstack([rp.base_residual(res, k, *test[k]) for k in rp.SERIES])
    e_h = e_p - hm.predict(q_te).correction
    print(
        f"within-series hold-out, seed {args.seed}: {len(q_tr)} training rows, {len(q_te)} test "
        f"rows; physics {rp.rms_mm(e_p):.3f} mm, hybrid {rp.rms_mm(e_h):.3f} mm "
        f"(wall {time.perf_counter() - t0:.0f} s, CPU {time.process_time() - c0:.0f} s)"
    )
    for line in table(CoverageMetric(), q_tr, q_te, e_p, e_h):
        print(line)
    for line in table(metric_from_residual_model(hm), q_tr, q_te, e_p, e_h):
        print(line)


if __name__ == "__main__":
    main()

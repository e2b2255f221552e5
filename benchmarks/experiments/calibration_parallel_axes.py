"""Both protocols on the IPA data with and without Hayati's parallel-axis beta (issue 17).

Run from the repository root: ``.venv/bin/python benchmarks/experiments/calibration_parallel_axes.py
[--seed 0] [--fraction 0.2]``.

Physics = ``robacc calibrate --compliance --no-parallel-axes`` (DH + probe + per-series bases +
gravity compliance of joints 2, 3 + mounting tilt); ``parallel_axes=True`` (``calibrate``'s
default since beta lowered every fold here) adds beta_2, beta_3 (the UR10 rows whose axes are
nominally parallel). The start probe is the first training series'
``Trafo_TM_F_init`` translation that has one, as in the CLI.

- Leave one series out: every fold trains on three series (all their rows) and re-fits only the
  rigid base of the fourth (Kabsch); the held-out statistics [mm] and the fitted beta [mrad] with
  standard errors. Each fold is also written to the calibration files and read back
  (``load_calibration``): the held-out RMS of the loaded predictor is printed beside it.
- Within-series hold-out (:func:`robacc.estimation.protocols.within_series_holdout`): a random
  ``--fraction`` of the pose groups of every series held out (seed ``--seed``), the physics
  calibrated on the rest of all four; = ``robacc calibrate --ipa ... --train A,B,C,D --compliance
  [--no-parallel-axes] --holdout-groups 0.2 --seed 0``.
- The repeatability floor of every series from its revisited poses.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from robacc.estimation.calibration import calibrate, validate
from robacc.estimation.protocols import format_floor, repeatability_floors, within_series_holdout
from robacc.geometry.registration import fit_rigid_transform
from robacc.io import ipa_series_dir, read_ipa_series
from robacc.io.calibration_file import load_calibration, write_calibration
from robacc.io.model_file import load_model

ROOT = Path(
    os.environ.get(
        "ROBACC_IPA_DATA", Path(__file__).resolve().parents[2] / "data" / "ipa-robot-accuracy"
    )
)
SERIES = "ABCD"


def _probe0(series: dict[str, Any], names: list[str]) -> np.ndarray:
    return next(
        t for k in names if np.linalg.norm(t := series[k].T_flange_probe_init[:3, 3]) > 1e-3
    )


def _loaded_rms_mm(res: Any, q: np.ndarray, p: np.ndarray) -> float:
    """Held-out RMS [mm] of the predictor written to the files and read back (Kabsch base)."""
    with tempfile.TemporaryDirectory() as tmp:
        write_calibration(res, {}, Path(tmp) / "cal")
        pred = load_calibration(Path(tmp) / "cal")
    return float(fit_rigid_transform(p_from=pred.predict_base(q), p_to=p).rms * 1e3)


def leave_one_series_out(series: dict[str, Any], model: Any) -> list[str]:
    lines = []
    for beta in (False, True):
        lines.append(
            "leave one series out, DH + compliance + tilt"
            + (" + parallel-axis beta" if beta else "")
            + ":  test  n  mean  rms  p95  max [mm]  (loaded from the files)  beta [mrad]"
        )
        for test in SERIES:
            names = [k for k in SERIES if k != test]
            res = calibrate(
                model,
                [(k, series[k].q, series[k].p_tracker) for k in names],
                compliance=True,
                base_tilt=True,
                parallel_axes=beta,
                probe0=_probe0(series, names),
            )
            s = series[test]
            v = validate(res, (test, s.q, s.p_tracker))
            line = (
                f"  {test} {v['n']:6d} {v['mean_mm']:.4f} {v['rms_mm']:.4f} {v['p95_mm']:.4f} "
                f"{v['max_mm']:.4f}  ({_loaded_rms_mm(res, s.q, s.p_tracker):.4f}; "
                f"{res.iterations} it)"
            )
            if res.beta:
                line += "  " + "  ".join(
                    f"beta{i} {b * 1e3:+.3f} +- {res.std_errors[f'beta{i}'] * 1e3:.3f}"
                    for i, b in res.beta.items()
                )
            lines.append(line)
    return lines


def within_series(series: dict[str, Any], model: Any, args: Any) -> list[str]:
    lines = [
        f"within-series hold-out ({100 * args.fraction:g} % of the pose groups per series, seed "
        f"{args.seed}) [mm]:  " + "  ".join(f"{k:>6s}" for k in SERIES) + "     all"
    ]
    for beta in (False, True):
        hold = within_series_holdout(
            model,
            [(k, series[k].q, series[k].p_tracker) for k in SERIES],
            fraction=args.fraction,
            rng=np.random.default_rng(args.seed),
            compliance=True,
            base_tilt=True,
            parallel_axes=beta,
            probe0=_probe0(series, list(SERIES)),
        )
        label = "physics + beta" if beta else "physics"
        lines.append(
            f"  {label:16s}"
            + "  ".join(f"{hold.test[k]['rms_mm']:6.3f}" for k in SERIES)
            + f"  {hold.pooled['rms_mm']:6.3f}"
        )
    return lines


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--fraction", type=float, default=0.2)
    args = ap.parse_args()
    t0, c0 = time.perf_counter(), time.process_time()
    series = {k: read_ipa_series(ipa_series_dir(ROOT, k)) for k in SERIES}
    model = load_model("ur10")
    floors = repeatability_floors([(k, series[k].q, series[k].p_tracker) for k in SERIES])
    print(
        "repeatability floor: " + ", ".join(f"{k} {format_floor(v)}" for k, v in floors.items()),
        flush=True,
    )
    for line in leave_one_series_out(series, model):
        print(line, flush=True)
    for line in within_series(series, model, args):
        print(line, flush=True)
    print(
        f"{time.perf_counter() - t0:.1f} s wall, {time.process_time() - c0:.1f} s CPU, load "
        + " ".join(f"{v:.1f}" for v in os.getloadavg()),
        flush=True,
    )


if __name__ == "__main__":
    main()

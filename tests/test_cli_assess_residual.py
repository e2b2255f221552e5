"""``robacc assess --calibration DIR`` with a residual model in DIR (the hybrid predictor).

A true KR 6 carries a smooth pose-dependent TCP offset the physics cannot express; its calibration
directory holds the physics and the residual model fitted on a dense region (as ``robacc calibrate
--residual kernel`` writes them). A CSV campaign with poses inside that region and poses far from
it is assessed with the hybrid predictor and with the physics alone (``--no-residual``): inside,
the commanded positions are corrected (AP falls) and the predicted std is small; outside, nothing
changes and the std is the model's prior. One calibration per module; the CLI runs in-process.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from robacc.cli.main import main
from robacc.datasets import Measurements, PoseSet
from robacc.estimation.calibration import calibrate
from robacc.estimation.design import candidate_poses, d_optimal_design
from robacc.estimation.residual_model import fit_on_calibration
from robacc.geometry.frames import rot_x, rot_z, rpy_from_matrix
from robacc.io import write_measurements, write_poses
from robacc.io.calibration_file import load_calibration, write_calibration
from robacc.io.residual_file import RESIDUAL_FILE, save_residual_model
from robacc.kinematics.chain import fk_tool

NOISE_M = 5e-6
CENTRE = np.array([0.2, -1.2, 1.9, 0.1, 0.9, 0.3])
HALF = np.array([0.25, 0.2, 0.2, 0.15, 0.15, 0.15])


def field(q: np.ndarray) -> np.ndarray:
    """Base-frame TCP offset of the true robot [m] (not a DH effect), ~0.2 mm RMS in the region
    and fading away from it (so that the poses outside leave the registration alone)."""
    bump = np.exp(-0.5 * np.sum(((q[:, :3] - CENTRE[:3]) / 0.5) ** 2, axis=1))[:, None]
    return (
        bump
        * 3e-4
        * np.stack(
            [
                np.sin(5 * q[:, 0]) * np.cos(4 * q[:, 1]),
                np.cos(6 * q[:, 1] + 2 * q[:, 2]),
                np.sin(4 * q[:, 2] - 5 * q[:, 0]),
            ],
            axis=1,
        )
    )


def _region(rng: np.random.Generator, n: int) -> np.ndarray:
    return CENTRE + HALF * (2 * rng.random((n, 6)) - 1)


def _placement(angle: float, shift: tuple[float, float, float]) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = rot_z(angle) @ rot_x(0.03)
    T[:3, 3] = shift
    return T


@pytest.fixture(scope="module")
def campaign(kuka, tmp_path_factory):
    from robacc.kinematics.predictor import Predictor

    rng = np.random.default_rng(21)
    rows = kuka.rows.copy()
    rows[1:4, 2] += [0.3e-3, -0.2e-3, 0.1e-3]
    truth = Predictor(model=kuka.with_rows(rows), nominal=kuka)

    def true_base(q: np.ndarray) -> np.ndarray:
        return truth.predict_base(q) + field(q)

    design = d_optimal_design(kuka, candidate_poses(kuka, n_candidates=150, rng=rng), 40, rng=rng)
    q = np.vstack([design.poses.q, _region(rng, 500)])
    T = _placement(0.4, (2.1, -0.6, 0.3))
    meas = true_base(q) @ T[:3, :3].T + T[:3, 3] + rng.normal(scale=NOISE_M, size=(len(q), 3))
    res = calibrate(kuka, [("S1", q, meas)], probe0=fk_tool(kuka)[:3, 3])
    hm = fit_on_calibration(
        res, [("S1", q, meas)], n_centres=400, n_likelihood=300, rng=np.random.default_rng(2)
    )
    root = tmp_path_factory.mktemp("assess_hybrid")
    write_calibration(res, {}, root / "cal")
    save_residual_model(root / "cal", hm)
    # another calibration of the same robot (fewer poses) with this residual model beside it
    res2 = calibrate(kuka, [("S1", q[:300], meas[:300])], probe0=fk_tool(kuka)[:3, 3])
    write_calibration(res2, {}, root / "other")
    save_residual_model(root / "other", hm)
    # the campaign: 8 poses in the region, 8 far from it (joint 1 turned by 1.4 rad)
    q_in = _region(rng, 8)
    q_out = q_in.copy()
    q_out[:, 0] += 1.4
    pred = load_calibration(root / "cal")
    # "mixed": both; "inside": the region's alone (a registration the far poses do not pull on)
    for label, qc in (("mixed", np.vstack([q_in, q_out])), ("inside", q_in)):
        Tp = pred.predict_pose(qc)
        names = [f"P{i + 1}" for i in range(len(qc))]
        poses = PoseSet(
            points=tuple(names), p_base=Tp[:, :3, 3], rpy=rpy_from_matrix(Tp[:, :3, :3]), q=qc
        )
        write_poses(root / f"{label}_poses.csv", poses)
        cycles = 3
        T2 = _placement(-0.7, (1.5, -2.0, 0.3))
        p = np.repeat(true_base(qc), cycles, axis=0)
        shots = Measurements(
            point=tuple(np.repeat(names, cycles)),
            cycle=np.tile(np.arange(1, cycles + 1), len(qc)),
            p_tracker=p @ T2[:3, :3].T + T2[:3, 3] + rng.normal(scale=NOISE_M, size=p.shape),
        )
        write_measurements(root / f"{label}_meas.csv", shots)
    return {"root": root, "hm": hm}


def _assess(capsys, root, out: str, cal, *extra: str, data: str = "mixed") -> tuple[int, str]:
    code = main(
        [
            "assess",
            "--calibration",
            str(cal),
            "--poses",
            str(root / f"{data}_poses.csv"),
            "--measurements",
            str(root / f"{data}_meas.csv"),
            "--no-html",
            "-o",
            str(root / out),
            *extra,
        ]
    )
    return code, capsys.readouterr().err


def test_assess_reports_the_predicted_std_per_pose(campaign, capsys):
    root = campaign["root"]
    code, err = _assess(capsys, root, "hybrid", root / "cal")
    assert code == 0, err
    code, err = _assess(capsys, root, "physics", root / "cal", "--no-residual")
    assert code == 0, err
    doc = json.loads((root / "hybrid" / "report.json").read_text())
    doc0 = json.loads((root / "physics" / "report.json").read_text())
    assert "residual_model" not in doc0 and "predicted_std_mm" not in doc0["points"][0]
    assert "residual model" in doc["calibration"]["predictor"]
    covered = np.array([p["residual_covered"] for p in doc["points"]])
    std = np.array([p["predicted_std_mm"] for p in doc["points"]])
    assert covered[:8].all() and not covered[8:].any()
    assert doc["residual_model"]["covered_fraction"] == pytest.approx(0.5)
    # the predicted std is far below the prior where covered, the prior elsewhere
    prior_mm = np.sqrt(sum(k.signal_std_m**2 for k in campaign["hm"].kernels)) * 1e3
    assert np.all(std[:8] < 0.7 * prior_mm)
    np.testing.assert_allclose(std[8:], prior_mm, rtol=1e-5)
    md = (root / "hybrid" / "report.md").read_text()
    assert "## Residual model" in md and "predicted std [mm]" in md and "(physics)" in md


def test_hybrid_commanded_positions_lower_ap_where_covered(campaign, capsys):
    root = campaign["root"]
    for out, extra in (("in_hybrid", ()), ("in_physics", ("--no-residual",))):
        code, err = _assess(capsys, root, out, root / "cal", *extra, data="inside")
        assert code == 0, err
    ap, ap0 = (
        np.array([p["AP_mm"] for p in json.loads((root / o / "report.json").read_text())["points"]])
        for o in ("in_hybrid", "in_physics")
    )
    rms = lambda a: float(np.sqrt(np.mean(a**2)))  # noqa: E731
    # the physics leaves part of the field (about 0.1 mm), the hybrid much less
    assert rms(ap0) > 0.05
    assert rms(ap) < 0.5 * rms(ap0)


def test_assess_refuses_another_calibrations_residual_model(campaign, capsys):
    root = campaign["root"]
    code, err = _assess(capsys, root, "refused", root / "other")
    assert code == 2
    assert RESIDUAL_FILE in err and "another calibration" in err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert not (root / "refused").exists()

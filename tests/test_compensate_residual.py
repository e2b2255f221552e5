"""Compensation with the hybrid predictor (physics + residual model), closed in simulation.

The loop: a true KR 6 whose TCP carries, on top of DH deviations, a smooth pose-dependent offset
no DH model can express (:func:`field`); a campaign of a D-optimal design plus dense poses in one
region of joint space; ``calibrate``, then the residual model on what the physics leaves
(:func:`fit_on_calibration`), both written like ``robacc calibrate --residual kernel`` does.
``robacc compensate`` runs in-process; its joints run on the true robot. Where the residual model
covers a target the compensated TCP lands much closer than with the physics alone; where it does
not, the joints are the physics' exactly.
"""

from __future__ import annotations

import json
import shutil
from importlib.resources import files

import numpy as np
import pytest

from robacc.cli.main import main
from robacc.datasets import PoseSet
from robacc.errors import ModelFileError
from robacc.estimation.calibration import calibrate, tool_row_from_offset
from robacc.estimation.design import candidate_poses, d_optimal_design
from robacc.estimation.residual_model import fit_on_calibration
from robacc.geometry.frames import rot_x, rot_z, rpy_from_matrix
from robacc.io import write_poses
from robacc.io.calibration_file import load_calibration, write_calibration
from robacc.io.model_file import load_deviations
from robacc.io.residual_file import (
    RESIDUAL_FILE,
    load_hybrid,
    load_residual_model,
    save_residual_model,
)
from robacc.kinematics.chain import fk, fk_tool
from robacc.kinematics.compensation import compensate
from robacc.kinematics.model import apply_deviations
from robacc.kinematics.predictor import Predictor

NOISE_M = 5e-6
FIELD_M = 3e-4
"""Amplitude of the offset the physics cannot express [m]."""
CENTRE = np.array([0.2, -1.2, 1.9, 0.1, 0.9, 0.3])
"""Centre of the densely measured region [rad] (KR 6)."""
HALF = np.array([0.25, 0.2, 0.2, 0.15, 0.15, 0.15])


def field(q: np.ndarray) -> np.ndarray:
    """Base-frame offset of the true TCP [m]: smooth, ~0.2 mm RMS, not a DH effect."""
    return FIELD_M * np.stack(
        [
            np.sin(5 * q[:, 0]) * np.cos(4 * q[:, 1]),
            np.cos(6 * q[:, 1] + 2 * q[:, 2]),
            np.sin(4 * q[:, 2] - 5 * q[:, 0]),
        ],
        axis=1,
    )


def _T_tracker_base() -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = rot_z(0.4) @ rot_x(0.02)
    T[:3, 3] = (2.1, -0.6, 0.3)
    return T


def _region(rng: np.random.Generator, n: int) -> np.ndarray:
    return CENTRE + HALF * (2 * rng.random((n, 6)) - 1)


@pytest.fixture(scope="module")
def loop(kuka, tmp_path_factory):
    rng = np.random.default_rng(5)
    dev = load_deviations(
        files("robacc.kinematics") / "deviations" / "paper-tab-3-3-corrected.toml", n_rows=7
    )
    nominal = kuka.with_rows(np.vstack([kuka.dh, tool_row_from_offset(fk_tool(kuka)[:3, 3])]))
    physics_truth = Predictor(model=apply_deviations(kuka, dev), nominal=nominal)
    design = d_optimal_design(kuka, candidate_poses(kuka, n_candidates=150, rng=rng), 40, rng=rng)
    q = np.vstack([design.poses.q, _region(rng, 500)])
    T = _T_tracker_base()

    def true_base(qq: np.ndarray) -> np.ndarray:
        return physics_truth.predict_base(qq) + field(qq)

    meas = true_base(q) @ T[:3, :3].T + T[:3, 3] + rng.normal(scale=NOISE_M, size=(len(q), 3))
    res = calibrate(kuka, [("S1", q, meas)], probe0=fk_tool(kuka)[:3, 3])
    hm = fit_on_calibration(
        res, [("S1", q, meas)], n_centres=400, n_likelihood=300, rng=np.random.default_rng(2)
    )
    root = tmp_path_factory.mktemp("hybrid")
    write_calibration(res, {}, root / "cal")
    save_residual_model(root / "cal", hm)
    # another calibration of the same robot (fewer poses): the residual model is not its own
    res2 = calibrate(kuka, [("S1", q[:300], meas[:300])], probe0=fk_tool(kuka)[:3, 3])
    write_calibration(res2, {}, root / "other")
    save_residual_model(root / "other", hm)
    return {"res": res, "hm": hm, "true_base": true_base, "root": root, "T": T, "kuka": kuka}


def _targets(kuka, q: np.ndarray, names: str) -> PoseSet:
    Tn = fk(kuka, q)
    return PoseSet(
        points=tuple(f"{names}{i}" for i in range(len(q))),
        p_base=Tn[:, :3, 3],
        rpy=rpy_from_matrix(Tn[:, :3, :3]),
        q=q,
    )


def _attained_error_mm(loop, q: np.ndarray, target: np.ndarray) -> np.ndarray:
    """|true TCP - target| [mm], the true TCP brought into the calibration's base frame."""
    T, Tb = loop["T"], np.asarray(loop["res"].T_tracker_base["S1"])
    p_tracker = loop["true_base"](q) @ T[:3, :3].T + T[:3, 3]
    p_base = (p_tracker - Tb[:3, 3]) @ Tb[:3, :3]
    return np.asarray(np.linalg.norm(p_base - target, axis=1) * 1e3)


def _compensate_cli(loop, capsys, poses: PoseSet, out: str, *extra: str):
    csv = loop["root"] / f"{out}.csv"
    write_poses(csv, poses)
    code = main(
        [
            "compensate",
            "--calibration",
            str(loop["root"] / "cal"),
            "--poses",
            str(csv),
            "-o",
            str(loop["root"] / out),
            *extra,
        ]
    )
    captured = capsys.readouterr()
    assert code == 0, captured.err
    return json.loads((loop["root"] / out / "compensation.json").read_text()), captured.out


def test_hybrid_compensation_improves_covered_targets_only(loop, capsys):
    rng = np.random.default_rng(11)
    q_in = _region(rng, 12)
    q_out = q_in.copy()
    q_out[:, 0] += 1.4  # far from every training pose in joint 1
    poses = _targets(loop["kuka"], np.vstack([q_in, q_out]), "T")
    doc, out = _compensate_cli(loop, capsys, poses, "hybrid")
    doc0, _ = _compensate_cli(loop, capsys, poses, "physics", "--no-residual")
    assert "residual model:" in out and "residual_model" not in doc0

    def joints(d):
        return np.radians(
            [np.add(p["q_nominal_deg"], p["joint_correction_deg"]) for p in d["points"]]
        )

    q_h, q_p = joints(doc), joints(doc0)
    covered = np.array([p["covered"] for p in doc["points"]])
    std_mm = np.array([p["predicted_std_mm"] for p in doc["points"]])
    assert covered[:12].all() and not covered[12:].any()
    e_h = _attained_error_mm(loop, q_h, poses.p_base)
    e_p = _attained_error_mm(loop, q_p, poses.p_base)
    # covered: the physics leaves a good part of the field; the hybrid removes most of it
    rms = lambda e: float(np.sqrt(np.mean(e**2)))  # noqa: E731
    assert rms(e_p[:12]) > 0.05
    assert rms(e_h[:12]) < 0.4 * rms(e_p[:12])
    # ...and says so: its predicted std there is below the prior, and of the error's size
    assert np.all(std_mm[:12] < std_mm[12:].min())
    assert rms(e_h[:12]) < 3 * rms(std_mm[:12]) + 0.02
    # not covered: the physics' joints exactly, the prior as the std
    np.testing.assert_allclose(q_h[12:], q_p[12:], atol=1e-12)
    np.testing.assert_allclose(
        [p["residual_correction_mm"] for p in doc["points"][12:]], 0.0, atol=0.0
    )
    prior_mm = np.sqrt(sum(k.signal_std_m**2 for k in loop["hm"].kernels)) * 1e3
    np.testing.assert_allclose(std_mm[12:], prior_mm, rtol=1e-9)
    # the CSV carries the same per-target columns
    header = (loop["root"] / "hybrid" / "compensated.csv").read_text().splitlines()[0]
    assert "predicted_std_mm" in header and "covered" in header


def test_library_compensation_solves_the_corrected_prediction(loop):
    hybrid = load_hybrid(loop["root"] / "cal")
    rng = np.random.default_rng(3)
    q_t = _region(rng, 5)
    T = fk(loop["kuka"], q_t)
    comp = compensate(
        hybrid.physics(),
        T,
        q_nominal=q_t,
        unobservable=False,
        position_correction=lambda q: hybrid.residual_at(q).correction,
    )
    assert comp.ok.all()
    # the hybrid predictor's TCP position at the joints is the target (the probe is the TCP)
    np.testing.assert_allclose(hybrid.predict_base(comp.q), T[:, :3, 3], atol=1e-9)
    np.testing.assert_allclose(
        comp.position_correction_m, hybrid.residual_at(comp.q).correction, atol=1e-12
    )
    assert np.all(np.linalg.norm(comp.position_correction_m, axis=1) > 1e-6)


def test_round_trip_of_the_file(loop):
    hm = loop["hm"]
    back = load_residual_model(loop["root"] / "cal")
    q = _region(np.random.default_rng(4), 50)
    a, b = hm.predict(q), back.predict(q)
    np.testing.assert_array_equal(a.correction, b.correction)
    np.testing.assert_array_equal(a.std, b.std)
    np.testing.assert_array_equal(back.anchor_q, hm.anchor_q)
    assert back.min_coverage == hm.min_coverage and back.n_train == hm.n_train
    hybrid = load_hybrid(loop["root"] / "cal")
    physics = load_calibration(loop["root"] / "cal")
    np.testing.assert_allclose(
        hybrid.predict_base(q), physics.predict_base(q) + a.correction, atol=1e-15
    )
    T = hybrid.predict_pose(q)
    np.testing.assert_allclose(T[:, :3, 3], hybrid.predict_base(q), atol=1e-12)
    assert "residual model" in hybrid.describe()
    assert "residual_model" in hybrid.to_report_dict()


def test_refuses_a_residual_model_of_another_calibration(loop, capsys):
    with pytest.raises(ModelFileError, match="belongs to another calibration"):
        load_hybrid(loop["root"] / "other")
    poses = _targets(loop["kuka"], _region(np.random.default_rng(6), 2), "T")
    write_poses(loop["root"] / "two.csv", poses)
    args = ["compensate", "--calibration", str(loop["root"] / "other")]
    args += ["--poses", str(loop["root"] / "two.csv"), "-o", str(loop["root"] / "refused")]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert RESIDUAL_FILE in err and "another calibration" in err
    assert not (loop["root"] / "refused").exists()


def test_refuses_corrupt_missing_and_mismatched_files(loop, tmp_path):
    src = loop["root"] / "cal"
    bad = tmp_path / "cal"
    shutil.copytree(src, bad)
    (bad / RESIDUAL_FILE).write_bytes(b"not an npz at all")
    with pytest.raises(ModelFileError, match="unreadable"):
        load_residual_model(bad)
    # an npz that is not this format
    np.savez(bad / RESIDUAL_FILE, something=np.zeros(3))
    with pytest.raises(ModelFileError, match="arrays of a residual model"):
        load_residual_model(bad)
    # the npz without its section in calibration.json
    shutil.copy(src / RESIDUAL_FILE, bad / RESIDUAL_FILE)
    doc = json.loads((src / "calibration.json").read_text())
    doc.pop("residual_model")
    (bad / "calibration.json").write_text(json.dumps(doc))
    with pytest.raises(ModelFileError, match="residual_model section"):
        load_residual_model(bad)
    # a section that describes another model (another run's npz)
    doc = json.loads((src / "calibration.json").read_text())
    doc["residual_model"]["kernels"][1]["noise_std_m"] *= 1.5
    (bad / "calibration.json").write_text(json.dumps(doc))
    with pytest.raises(ModelFileError, match=r"kernels\[1\]\.noise_std_m"):
        load_residual_model(bad)
    (bad / RESIDUAL_FILE).unlink()
    with pytest.raises(ModelFileError, match="no such file"):
        load_residual_model(bad)

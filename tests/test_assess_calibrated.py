"""``robacc assess --calibration DIR``: assessing a robot with its full calibrated predictor.

The command line is run in-process (``robacc.cli.main.main``) to keep the module fast; one calibration
per fixture is shared by every test of the module.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import numpy as np
import pytest

from robacc.cli.main import main
from robacc.datasets import Measurements, PoseSet
from robacc.estimation.calibration import calibrate, tool_row_from_offset
from robacc.geometry.frames import rot_x, rot_z, rpy_from_matrix
from robacc.geometry.registration import fit_rigid_transform
from robacc.io import write_measurements, write_poses
from robacc.io.calibration_file import load_calibration, write_calibration

REPO_ROOT = Path(__file__).resolve().parents[1]
IPA_DATA = Path(os.environ.get("ROBACC_IPA_DATA", REPO_ROOT / "data" / "ipa-robot-accuracy"))
NOISE_M = 1e-5
"""Isotropic noise of the synthetic shots [m]."""


def _placement(angle: float, shift: tuple[float, float, float]) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = rot_z(angle) @ rot_x(0.05)
    T[:3, 3] = shift
    return T


def _joints(rng: np.random.Generator, n: int) -> np.ndarray:
    q = rng.uniform(-np.pi, np.pi, size=(n, 6))
    q[:, 1] = rng.uniform(-2.5, -0.5, n)
    return q


def run(capsys: pytest.CaptureFixture[str], *args: object) -> tuple[int, str]:
    """``robacc ARGS`` in-process: (exit code, stderr)."""
    code = main([str(a) for a in args])
    return code, capsys.readouterr().err


def assert_bad_input(result: tuple[int, str], *needles: str) -> None:
    code, err = result
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    for n in needles:
        assert n in lines[0], lines[0]


@pytest.fixture(scope="module")
def campaign(ur10, tmp_path_factory):
    """A calibration (compliance + mounting tilt) of a synthetic UR10 and a CSV campaign of it.

    The robot of the campaign *is* the calibrated predictor (read back from the files), so with
    it the registration leaves only the noise; the calibrated geometry alone (model.toml) leaves
    the deflection and tilt, about a millimetre.
    """
    from robacc.kinematics.predictor import Predictor, joint_terms

    rng = np.random.default_rng(11)
    rows = ur10.rows.copy()
    rows[1:5, 2] += [0.3e-3, -0.2e-3, 0.1e-3, 0.2e-3]
    rows[-1] = tool_row_from_offset((-0.1e-3, 0.3e-3, 93.1e-3))
    nominal = ur10.with_rows(np.vstack([ur10.dh, tool_row_from_offset((0.0, 0.0, 0.109))]))
    truth = Predictor(
        model=ur10.with_rows(rows),
        nominal=nominal,
        terms=joint_terms(compliance=True),
        coefficients=np.array([2e-6, 3e-6]),
        base_tilt=np.array([2e-5, 3e-5]),
    )
    train = []
    for name, T in (("S1", _placement(0.3, (2.0, 0.5, -0.4))), ("S2", _placement(1.0, (1, 1, 0)))):
        q = _joints(rng, 80)
        train.append((name, q, truth.predict_base(q) @ T[:3, :3].T + T[:3, 3]))
    res = calibrate(ur10, train, compliance=True, base_tilt=True, probe0=(0.0, 0.0, 0.109))
    root = tmp_path_factory.mktemp("campaign")
    cal = root / "cal"
    write_calibration(res, {}, cal)
    pred = load_calibration(cal)
    q = _joints(rng, 12)
    T_pose = pred.predict_pose(q)
    names = [f"P{i + 1}" for i in range(len(q))]
    poses = PoseSet(
        points=tuple(names), p_base=T_pose[:, :3, 3], rpy=rpy_from_matrix(T_pose[:, :3, :3]), q=q
    )
    write_poses(root / "poses.csv", poses)
    T = _placement(-0.7, (1.5, -2.0, 0.3))  # T_tracker_base
    cycles = 3
    p = np.repeat(pred.predict_base(q), cycles, axis=0)
    meas = Measurements(
        point=tuple(np.repeat(names, cycles)),
        cycle=np.tile(np.arange(1, cycles + 1), len(q)),
        p_tracker=p @ T[:3, :3].T + T[:3, 3] + rng.normal(scale=NOISE_M, size=p.shape),
    )
    write_measurements(root / "meas.csv", meas)
    return root


def _assess(capsys, root: Path, out: str, *extra: object) -> tuple[int, str]:
    return run(
        capsys,
        "assess",
        "--poses",
        root / "poses.csv",
        "--measurements",
        root / "meas.csv",
        "--no-html",
        "-o",
        root / out,
        *extra,
    )


def test_csv_campaign_with_the_calibrated_predictor(campaign, capsys):
    code, err = _assess(capsys, campaign, "with", "--calibration", campaign / "cal")
    assert code == 0, err
    doc = json.loads((campaign / "with" / "report.json").read_text())
    assert doc["method"] == "registration"
    assert doc["robot"] == "Universal Robots UR10 (CB3)"  # from model.toml
    assert doc["calibration"]["terms"] == ["c2", "c3", "tilt_x", "tilt_y"]
    assert "mounting tilt" in doc["calibration"]["predictor"]
    assert "calibrated predictor" in doc["registration"]["kind"]
    # the campaign's robot is the predictor: only the noise is left (averaged over 3 cycles)
    rms_mm = doc["registration"]["rms_residual_mm"]
    assert rms_mm < 3 * NOISE_M * 1e3
    assert max(p["positioning_error_mm"] for p in doc["points"]) < 0.05
    md = (campaign / "with" / "report.md").read_text()
    assert "calibrated predictor (DH + probe + gravity compliance of joints 2, 3" in md
    # the coefficients used, where the identified parameters would be
    assert (
        "nothing re-estimated" in md
        and "- `c2_rad_per_Nm` = " in md
        and "`tilt_y_rad_per_Nm`" in md
    )
    # the same campaign with the calibrated model file alone: the deflection terms are missing
    code, err = _assess(
        capsys,
        campaign,
        "file",
        "--robot",
        campaign / "cal" / "model.toml",
        "--method",
        "registration",
    )
    assert code == 0, err
    alone = json.loads((campaign / "file" / "report.json").read_text())
    assert alone["calibration"] is None
    assert alone["registration"]["rms_residual_mm"] > 10 * rms_mm


def test_robot_must_agree_with_the_calibration(campaign, capsys):
    cal = campaign / "cal"
    # the built-in model the calibration started from, or model.toml itself: accepted
    assert _assess(capsys, campaign, "a", "--calibration", cal, "--robot", "ur10")[0] == 0
    assert (
        _assess(capsys, campaign, "b", "--calibration", cal, "--robot", cal / "model.toml")[0] == 0
    )
    a = json.loads((campaign / "a" / "report.json").read_text())
    b = json.loads((campaign / "b" / "report.json").read_text())
    assert a["points"] == b["points"]  # --robot is only checked, never used
    assert_bad_input(
        _assess(capsys, campaign, "c", "--calibration", cal, "--robot", "kuka-kr6-r900-sixx"),
        "--robot kuka-kr6-r900-sixx",
        "does not match",
        "leave --robot out",
    )
    assert not (campaign / "c").exists()


@pytest.mark.parametrize("method", ["joint", "paper", "cpa", "full"])
def test_other_methods_are_refused(campaign, capsys, method):
    assert_bad_input(
        _assess(capsys, campaign, "m", "--calibration", campaign / "cal", "--method", method),
        "--calibration supports --method registration only",
        f"got --method {method}",
    )


def test_bad_calibration_directories(campaign, capsys, tmp_path):
    assert_bad_input(
        _assess(capsys, campaign, "x", "--calibration", tmp_path / "none"), "no such directory"
    )
    old = tmp_path / "old"
    shutil.copytree(campaign / "cal", old)
    doc = json.loads((old / "calibration.json").read_text())
    del doc["predictor"]
    (old / "calibration.json").write_text(json.dumps(doc))
    assert_bad_input(
        _assess(capsys, campaign, "x", "--calibration", old),
        "calibration.json",
        "'predictor'",
        "re-run robacc calibrate",
    )
    fid = tmp_path / "fiducials.csv"
    fid.write_text("point,x_mm,y_mm,z_mm\nF1,0,0,0\n")
    assert_bad_input(
        _assess(capsys, campaign, "x", "--calibration", campaign / "cal", "--fiducials", fid),
        "--fiducials is not used with --calibration",
    )
    assert_bad_input(_assess(capsys, campaign, "x"), "expected --robot R", "--calibration DIR")
    assert not (campaign / "x").exists()


# ------------------------------------------------------------------------------------- real data


@pytest.fixture(scope="module")
def ipa_calibration(tmp_path_factory):
    """``robacc calibrate --robot ur10 --ipa ... --train A,B,C --test D --compliance -o cal``."""
    if not (IPA_DATA / "Series_D").is_dir():
        pytest.skip(
            f"IPA robot accuracy data not found at {IPA_DATA} (set ROBACC_IPA_DATA to the folder "
            "holding Series_A..D)"
        )
    cal = tmp_path_factory.mktemp("ipa") / "cal"
    args = ["calibrate", "--robot", "ur10", "--ipa", IPA_DATA, "--train", "A,B,C", "--test", "D"]
    assert main([str(a) for a in [*args, "--compliance", "-o", cal]]) == 0
    return cal


def _rms_mm(p_base: np.ndarray, p_tracker: np.ndarray) -> float:
    return fit_rigid_transform(p_from=p_base, p_to=p_tracker).rms * 1e3


def test_real_series_d_with_the_calibrated_predictor(ipa_calibration, capsys, tmp_path):
    from robacc.assessment.cube_series import cube_dataset
    from robacc.io import ipa_series_dir, read_ipa_series

    out = tmp_path / "d"
    code, err = run(
        capsys,
        "assess",
        "--calibration",
        ipa_calibration,
        "--ipa",
        IPA_DATA,
        "--series",
        "D",
        "--no-html",
        "-o",
        out,
    )
    assert code == 0, err
    doc = json.loads((out / "report.json").read_text())
    cal = json.loads((ipa_calibration / "calibration.json").read_text())
    # calibrate fits beta of rows 2, 3 by default (cli.calibrate.PARALLEL_AXES_DEFAULT)
    assert doc["calibration"]["terms"] == ["c2", "c3", "tilt_x", "tilt_y", "beta2", "beta3"]
    assert len(doc["points"]) == 68 * 9
    rms_assess = doc["registration"]["rms_residual_mm"]
    rms_calibrate = cal["test"]["D"]["rms_mm"]
    # Both are a Kabsch re-fit of D with the same predictor, on different data: calibrate fits
    # all 632 records one by one; assess the 612 ISO poses (68 cubes x 9), each the mean of its
    # cycles at the joints of its first cycle, without the 2 records that complete no cube.
    pred = load_calibration(ipa_calibration)
    series = read_ipa_series(ipa_series_dir(IPA_DATA, "D"))
    atol_mm = 1e-6
    assert _rms_mm(pred.predict_base(series.q), series.p_tracker) == pytest.approx(
        rms_calibrate, abs=atol_mm
    )
    poses, meas, _ = cube_dataset(pred.model, series, predictor=pred)
    assert poses.q is not None
    X_M = meas.mean_positions(list(poses.points))
    assert _rms_mm(pred.predict_base(poses.q), X_M) == pytest.approx(rms_assess, abs=atol_mm)
    # README, held-out D with beta (0.4364 and 0.4388 mm without it, --no-parallel-axes)
    assert rms_calibrate == pytest.approx(0.4335, abs=0.002)
    assert rms_assess == pytest.approx(0.4360, abs=0.002)
    # against the model file alone (README: 0.56 mm through --robot cal/model.toml)
    code, err = run(
        capsys,
        "assess",
        "--robot",
        ipa_calibration / "model.toml",
        "--ipa",
        IPA_DATA,
        "--series",
        "D",
        "--no-html",
        "-o",
        tmp_path / "file",
    )
    assert code == 0, err
    alone = json.loads((tmp_path / "file" / "report.json").read_text())
    assert alone["registration"]["rms_residual_mm"] > rms_assess + 0.05


@pytest.mark.parametrize(
    ("edit", "needles"),
    [
        (lambda d: d["predictor"]["joint_terms"][0].update(kind=["gravity"]), ("kind",)),
        (lambda d: d["predictor"]["joint_terms"][0].update(coefficient=1e300), ("plausible",)),
        (lambda d: d["predictor"].update(base_tilt_rad_per_Nm=[1e300, 0.0]), ("plausible",)),
        (lambda d: d["predictor"]["nominal_masses_kg"].__setitem__(1, 1e308), ("plausible",)),
        (lambda d: d.update(robot="KUKA KR 6 R900 sixx"), ("different calibrations",)),
    ],
)
def test_absurd_or_mismatched_calibration_files(campaign, capsys, tmp_path, edit, needles):
    """Finite but absurd numbers, a non-string kind, another robot's file: one line naming
    calibration.json (review: they surfaced as NaN in the measurements file, or a TypeError)."""
    bad = tmp_path / "bad"
    shutil.copytree(campaign / "cal", bad)
    doc = json.loads((bad / "calibration.json").read_text())
    edit(doc)
    (bad / "calibration.json").write_text(json.dumps(doc))
    code, err = _assess(capsys, campaign, "x", "--calibration", bad)
    assert_bad_input((code, err), "calibration.json", *needles)


def test_calibrate_never_writes_half_a_pair(ur10, tmp_path):
    """calibration.json unwritable: model.toml is not replaced either (they are read as a pair)."""
    from robacc.errors import OutputError

    out = tmp_path / "cal"
    out.mkdir()
    (out / "model.toml").write_text("old\n")
    (out / "calibration.json").mkdir()
    from robacc.estimation.calibration import nominal_result

    with pytest.raises(OutputError, match="existing directory"):
        write_calibration(nominal_result(ur10, (0.0, 0.0, 0.1)), {}, out)
    assert (out / "model.toml").read_text() == "old\n"

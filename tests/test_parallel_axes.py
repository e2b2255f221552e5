"""Hayati's parallel-axis beta end to end (issue 17 item 1): calibrate, the two calibration files,
load_calibration, export (URDF through yourdfpy, DH table), DH and MDH models alike."""

from __future__ import annotations

import csv
import io
import json
import re
from pathlib import Path

import numpy as np
import pytest

from robacc.errors import EstimationError, ModelFileError
from robacc.estimation.calibration import calibrate, tool_row_from_offset
from robacc.geometry.frames import rot_x, rot_z
from robacc.geometry.registration import fit_rigid_transform
from robacc.io.calibration_file import load_calibration, write_calibration
from robacc.io.dh_table import BETA_COLUMN, COLUMNS, dh_table_csv, dh_table_markdown
from robacc.io.model_file import model_to_toml, parse_model, parse_model_beta
from robacc.io.urdf_export import joint_origins, urdf_from_model, urdf_not_carried
from robacc.kinematics.convert import convert_model
from robacc.kinematics.predictor import Predictor, chain_with_beta, parallel_rows

DATA = Path(__file__).resolve().parent / "data"
ATOL_M = 1e-9
BETA = {2: 2e-4, 3: -3e-4}  # rad
DELTA = np.array(
    [
        [0.0, 0.0, 0.2e-3, 0.3e-3],
        [0.4e-3, 0.0, -0.3e-3, -0.2e-3],
        [-0.2e-3, 0.0, 0.25e-3, 0.1e-3],
        [0.3e-3, 0.2e-3, -0.1e-3, 0.2e-3],
        [-0.1e-3, 0.15e-3, 0.1e-3, -0.3e-3],
        [0.0, 0.0, 0.0, 0.0],
    ]
)


def _placement(angle: float, shift: tuple[float, float, float]) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = rot_z(angle) @ rot_x(0.05)
    T[:3, 3] = shift
    return T


def _truth(model, probe=(-0.1e-3, 0.3e-3, 93.1e-3)) -> Predictor:
    rows = model.rows.copy()
    rows[:6] += DELTA
    rows[-1] = tool_row_from_offset(probe, reference=model.tool, convention=model.convention)
    return Predictor(model=model.with_rows(rows), nominal=model, beta=BETA)


def _series(truth: Predictor, rng: np.random.Generator, n: int = 150):
    out = []
    for name, T in (("S1", _placement(0.3, (2.0, 0.5, -0.4))), ("S2", _placement(1.0, (1, 1, 0)))):
        q = rng.uniform(-np.pi, np.pi, size=(n, 6))
        q[:, 1] = rng.uniform(-2.5, -0.5, n)
        out.append((name, q, truth.predict_base(q) @ T[:3, :3].T + T[:3, 3]))
    return out


@pytest.fixture(scope="module")
def ur10_mdh(ur10):
    return convert_model(ur10, "mdh")


def test_mdh_ur10_has_the_same_parallel_axes_and_chain(ur10, ur10_mdh):
    """The UR10 converted to modified DH: the same two parallel pairs (its rows 2, 3 in MDH number
    the axes differently, z_i || z_{i+1} is alpha_{i+1}), and with beta the same kind of chain."""
    assert parallel_rows(ur10) == (2, 3)
    assert parallel_rows(ur10_mdh) == (2, 3)
    rng = np.random.default_rng(3)
    q = rng.uniform(-2, 2, size=(20, 6))
    plain = chain_with_beta(ur10_mdh.rows, q, "mdh", None, keep=False)[-1][3]
    tilted = chain_with_beta(ur10_mdh.rows, q, "mdh", BETA, keep=False)[-1][3]
    shift = np.linalg.norm(tilted - plain, axis=0)
    # a few 1e-4 rad over a metre of reach: tenths of a millimetre, never zero
    assert 1e-6 < shift.min() and shift.max() < 1e-3


@pytest.mark.parametrize("convention", ["dh", "mdh"])
def test_closed_loop_through_the_files(ur10, ur10_mdh, convention, tmp_path):
    """Calibrate with parallel_axes on data from a truth with beta, write both files, load them:
    the loaded predictor carries beta and predicts like the calibration (and the truth)."""
    model = ur10 if convention == "dh" else ur10_mdh
    truth = _truth(model)
    rng = np.random.default_rng(31)
    train = _series(truth, rng)
    res = calibrate(model, train, probe0=(0.0, 0.0, 0.109), parallel_axes=True)
    assert res.success and res.beta is not None and set(res.beta) == {2, 3}
    np.testing.assert_allclose([res.beta[2], res.beta[3]], [2e-4, -3e-4], atol=1e-9)  # rad
    assert max(s["rms_mm"] for s in res.train.values()) < 1e-5
    write_calibration(res, {}, tmp_path / "cal")
    pred = load_calibration(tmp_path / "cal")
    assert pred.beta is not None and set(pred.beta) == {2, 3}
    assert "parallel-axis beta of rows 2, 3" in pred.describe()
    q = rng.uniform(-2, 2, size=(50, 6))
    np.testing.assert_allclose(pred.predict_base(q), res.predict_base(q), atol=1e-12)
    # the truth up to the base frame (a gauge of the registrations: MDH row 1's a, alpha)
    fit = fit_rigid_transform(p_from=pred.predict_base(q), p_to=truth.predict_base(q))
    assert fit.rms < 1e-9  # m
    doc = json.loads((tmp_path / "cal" / "calibration.json").read_text())
    assert doc["predictor"]["format"] == 2
    assert [e["row"] for e in doc["predictor"]["parallel_axes"]] == [2, 3]
    assert doc["parameters"]["beta2_deg"] == pytest.approx(np.degrees(res.beta[2]))
    assert "beta2_mm" not in doc["parameters"]
    model_text = (tmp_path / "cal" / "model.toml").read_text()
    assert model_text.count("beta = ") == 2
    # a reader of the DH rows alone gets the rows, not beta
    assert parse_model(model_text).n_joints == 6


def test_model_file_round_trip_with_beta(ur10, ur10_mdh):
    for model in (ur10, ur10_mdh):
        for unit in ("deg", "rad"):
            text = model_to_toml(model, angle_unit=unit, beta=BETA)
            back, beta = parse_model_beta(text)
            assert beta is not None and set(beta) == set(BETA)
            np.testing.assert_allclose([beta[2], beta[3]], [BETA[2], BETA[3]], rtol=1e-15)
            np.testing.assert_allclose(back.rows, model.rows, atol=1e-15)
        assert parse_model_beta(model_to_toml(model))[1] is None
    with pytest.raises(ModelFileError, match="beta rows between 1 and 6"):
        model_to_toml(ur10, beta={7: 1e-4})
    text = model_to_toml(ur10, beta={2: 0.05})
    bad = re.sub(r"beta = [0-9.e-]+", "beta = 30.0", text)
    assert bad != text
    with pytest.raises(ModelFileError, match=r"joints\[1\]\.beta.*implausibly large"):
        parse_model_beta(bad)


def test_files_without_beta_written_before_it_still_read():
    """A calibration written by robacc before parallel-axis beta (format 1, no beta anywhere):
    it loads, has no beta, and predicts what that robacc predicted (its reference positions)."""
    d = DATA / "calibration_format1"
    pred = load_calibration(d)
    assert pred.beta is None and "beta" not in pred.describe()
    assert json.loads((d / "calibration.json").read_text())["predictor"]["format"] == 1
    ref = np.loadtxt(d / "reference_positions.csv", delimiter=",")
    np.testing.assert_allclose(pred.predict_base(ref[:, :6]), ref[:, 6:], atol=1e-12)


def _written_with_beta(ur10, tmp_path) -> Path:
    truth = _truth(ur10)
    res = calibrate(
        ur10, _series(truth, np.random.default_rng(4), 60), probe0=(0, 0, 0.109), parallel_axes=True
    )
    write_calibration(res, {}, tmp_path / "cal")
    return tmp_path / "cal"


def test_the_two_files_must_agree_on_beta(ur10, tmp_path):
    cal = _written_with_beta(ur10, tmp_path)
    path = cal / "calibration.json"
    doc = json.loads(path.read_text())
    edits = {
        "value": lambda d: d["predictor"]["parallel_axes"][0].update(beta_rad=1e-3),
        "row": lambda d: d["predictor"]["parallel_axes"].pop(),
        "format 1 with beta": lambda d: d["predictor"].update(format=1),
        "no list": lambda d: d["predictor"].update(parallel_axes=[]),
    }
    for what, edit in edits.items():
        bad = json.loads(json.dumps(doc))
        edit(bad)
        path.write_text(json.dumps(bad))
        with pytest.raises(ModelFileError, match="parallel_axes") as err:
            load_calibration(cal)
        assert "calibration.json" in str(err.value), what
    path.write_text(json.dumps(doc))
    assert load_calibration(cal).beta is not None


def test_predictor_checks_its_beta(ur10):
    with pytest.raises(EstimationError, match="rows between 1 and 6"):
        Predictor(model=ur10, nominal=ur10, beta={0: 1e-4})
    with pytest.raises(EstimationError, match="finite parallel-axis beta2"):
        Predictor(model=ur10, nominal=ur10, beta={2: float("nan")})
    assert Predictor(model=ur10, nominal=ur10, beta={}).beta is None
    report = Predictor(model=ur10, nominal=ur10, beta={3: 1e-4}).to_report_dict()
    assert report["coefficients"] == {"beta3_deg": pytest.approx(np.degrees(1e-4))}


# ------------------------------------------------------------------------------------ export


def _urdf_fk(text: str, q: np.ndarray, tmp_path) -> np.ndarray:
    yourdfpy = pytest.importorskip("yourdfpy")
    path = tmp_path / "robot.urdf"
    path.write_text(text)
    robot = yourdfpy.URDF.load(str(path), load_meshes=False, build_scene_graph=True)
    names = [f"joint{j + 1}" for j in range(q.shape[1])]
    out = []
    for qi in q:
        robot.update_cfg(dict(zip(names, qi, strict=True)))
        out.append(robot.get_transform("tcp", "base_link"))
    return np.array(out)


@pytest.mark.parametrize("convention", ["dh", "mdh"])
def test_urdf_carries_beta(ur10, ur10_mdh, convention, tmp_path):
    """The URDF of a predictor with beta reproduces its pose (yourdfpy's FK) to 1e-9 m; the same
    URDF without beta would miss by about beta times the reach."""
    model = _truth(ur10 if convention == "dh" else ur10_mdh).model
    pred = Predictor(model=model, nominal=model, beta=BETA)
    rng = np.random.default_rng(12)
    q = rng.uniform(-2, 2, size=(20, 6))
    text = urdf_from_model(model, predictor=pred)
    assert "Ry(beta) after rows 2, 3" in text and "Not carried" not in text
    assert urdf_not_carried(pred) == []
    T = _urdf_fk(text, q, tmp_path)
    want = pred.predict_pose(q)
    np.testing.assert_allclose(T[:, :3, 3], want[:, :3, 3], atol=ATOL_M)
    np.testing.assert_allclose(T[:, :3, :3], want[:, :3, :3], atol=1e-9)
    plain = _urdf_fk(urdf_from_model(model), q, tmp_path)
    assert np.linalg.norm(plain[:, :3, 3] - want[:, :3, 3], axis=1).min() > 1e-5
    # the origins alone compose to the predictor's chain too
    origins, flange, tool = joint_origins(model, BETA)
    Tq = np.eye(4)
    for o, qi in zip(origins, q[0], strict=True):
        Rz = np.eye(4)
        Rz[:2, :2] = [[np.cos(qi), -np.sin(qi)], [np.sin(qi), np.cos(qi)]]
        Tq = Tq @ o @ Rz
    np.testing.assert_allclose(Tq @ flange @ tool, want[0], atol=1e-12)


def test_dh_table_has_a_beta_column(ur10):
    model = _truth(ur10).model
    pred = Predictor(model=model, nominal=model, beta=BETA)
    text = dh_table_csv(model, predictor=pred)
    body = [line for line in text.splitlines() if not line.startswith("#")]
    rows = list(csv.DictReader(io.StringIO("\n".join(body))))
    assert tuple(rows[0]) == (*COLUMNS, BETA_COLUMN)
    got = {int(r["row"]): float(r[BETA_COLUMN]) for r in rows if r[BETA_COLUMN]}
    assert got.keys() == {2, 3}
    np.testing.assert_allclose([got[2], got[3]], np.degrees([BETA[2], BETA[3]]), rtol=1e-11)
    assert "Ry(beta)" in text
    md = dh_table_markdown(model, predictor=pred)
    table = [line for line in md.splitlines() if line.startswith("|")]
    assert all(line.count("|") == len(COLUMNS) + 2 for line in table)
    # without beta the table is as before: no extra column
    plain = dh_table_csv(model, predictor=Predictor(model=model, nominal=model))
    assert BETA_COLUMN not in plain


def test_cli_export_with_beta(ur10, tmp_path, capsys):
    from robacc.cli.main import main

    cal = _written_with_beta(ur10, tmp_path)
    pred = load_calibration(cal)
    out = tmp_path / "r.urdf"
    assert main(["export", "--calibration", str(cal), "--format", "urdf", "-o", str(out)]) == 0
    said = capsys.readouterr().out
    assert "parallel-axis beta" in said and "not carried" not in said
    q = np.random.default_rng(2).uniform(-1, 1, size=(8, 6))
    T = _urdf_fk(out.read_text(), q, tmp_path)
    np.testing.assert_allclose(T[:, :3, 3], pred.predict_pose(q)[:, :3, 3], atol=ATOL_M)
    table = tmp_path / "t.csv"
    assert (
        main(["export", "--calibration", str(cal), "--format", "dh-table", "-o", str(table)]) == 0
    )
    assert BETA_COLUMN in table.read_text()

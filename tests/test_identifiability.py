"""Identifiability report and alias (bias) analysis: the paper's points, random poses, closed loops."""

from __future__ import annotations

import json
from types import SimpleNamespace

import numpy as np
import pytest

from robacc.cli.identify import cli_identifiability
from robacc.errors import EstimationError, RobaccError
from robacc.estimation.identifiability import (
    alias_matrix,
    bias_from,
    format_bias,
    format_report,
    identifiability_report,
    parse_parameter_list,
    select_parameters,
)
from robacc.estimation.identification import dh_parameter_names, estimate
from robacc.io import write_poses
from robacc.io.model_file import load_deviations, load_model
from robacc.kinematics.chain import tcp_position
from robacc.simulation.campaign import paper_instrument_pose

OFFSETS_2_5 = ["dtheta2", "dtheta3", "dtheta4", "dtheta5"]
# Position data, varied orientations, standard DH KUKA with a tool row: exactly these are redundant.
KUKA_REDUNDANT = {
    "dtheta1",  # base rotation about z0
    "dd1",  # base translation along z0
    "dd3",  # = dd2, z1 parallel to z2
    "dtheta6",  # = dtheta7, z5 = z6
    "da6",  # = da7, x6 = x7 (theta7 = 0)
    "dd6",  # = dd7, z5 parallel to z6 (row 6 fixed, the tool row estimated, like dtheta6, da6)
    "dalpha6",  # moves the TCP along y6 like dtheta7
    "dalpha7",  # rotation about an axis through the TCP
}


@pytest.fixture(scope="module")
def tab33():
    return np.asarray(load_deviations("paper-tab-3-3-corrected", n_rows=7).delta)


def random_q(model, rng, n):
    lo = np.maximum(model.limits[:, 0], -np.pi)
    hi = np.minimum(model.limits[:, 1], np.pi)
    return rng.uniform(lo, hi, size=(n, model.n_joints))


# ------------------------------------------------------------------------------ identifiability


@pytest.mark.parametrize("n_points", [5, 9])
@pytest.mark.parametrize("parameters", ["offsets", "all"])
def test_paper_points_name_dtheta6_and_dtheta1(kuka, plan5, plan9, n_points, parameters):
    q = (plan5 if n_points == 5 else plan9).poses.q
    rep = identifiability_report(kuka, q=q, parameters=parse_parameter_list(kuka, parameters))
    assert rep.same_orientation
    assert {"dtheta1", "dtheta6"} <= set(rep.unidentifiable)
    if parameters == "offsets":
        assert rep.identifiable == tuple(OFFSETS_2_5)
    reasons = rep.reasons
    assert "base translation" in reasons["dtheta6"]
    assert "share one tool orientation" in reasons["dtheta6"]
    assert "base rotation about z0" in reasons["dtheta1"]
    combo = {r.parameter: r.combination for r in rep.redundancies}
    # dtheta1 is exactly a base yaw of 1 rad/rad; dtheta6 only a (constant) base translation.
    assert combo["dtheta1"] == pytest.approx({"base_rz": 1.0}, abs=1e-9)
    assert set(combo["dtheta6"]) <= {"base_tx", "base_ty", "base_tz"}
    assert all(r.residual < 1e-9 for r in rep.redundancies)


def test_random_poses_flag_exactly_the_known_redundancies(kuka):
    rng = np.random.default_rng(11)
    rep = identifiability_report(kuka, q=random_q(kuka, rng, 30))
    assert not rep.same_orientation
    assert set(rep.unidentifiable) == KUKA_REDUNDANT
    assert len(rep.identifiable) == 28 - len(KUKA_REDUNDANT)
    combo = {r.parameter: r.combination for r in rep.redundancies}
    assert combo["dd1"] == pytest.approx({"base_tz": 1.0}, abs=1e-9)
    assert combo["dd3"] == pytest.approx({"dd2": 1.0}, abs=1e-9)
    assert combo["da6"] == pytest.approx({"da7": 1.0}, abs=1e-9)
    # alpha6 about x6 moves the tool point (a7, 0, d7) along y6 by -d7, theta7 by a7
    d7, a7 = kuka.rows[-1, 1], kuka.rows[-1, 2]
    assert combo["dalpha6"] == pytest.approx({"dtheta7": -d7 / a7}, rel=1e-9)
    assert combo["dalpha7"] == {}
    r = rep.reasons
    assert "base translation along z0" in r["dd1"]
    assert "z1 ∥ z2" in r["dd3"]
    assert "theta7 = 0" in r["da6"]
    assert "no effect" in r["dalpha7"]
    assert rep.weak == ()  # well-spread poses
    assert rep.condition_number < 100
    # The full method's selection: the identifiable ones, in model order, and they are estimable.
    sel = select_parameters(kuka, q=random_q(kuka, np.random.default_rng(11), 30))
    assert sel == [n for n in dh_parameter_names(kuka) if n not in KUKA_REDUNDANT]


def test_nearly_one_tool_orientation_makes_dtheta6_weak_not_unidentifiable(kuka, plan9):
    # q5 varied by ~3 mrad: the tool orientations differ a little, so dtheta6 is barely determined
    q = plan9.poses.q.copy()
    q[:, 4] += np.random.default_rng(3).normal(scale=0.003, size=len(q))
    rep = identifiability_report(kuka, q=q, parameters=parse_parameter_list(kuka, "offsets"))
    assert rep.unidentifiable == ("dtheta1",)
    assert len(rep.weak) == 1
    w = rep.weak[0]
    assert w.relative_singular_value < rep.weak_tol
    assert max(w.components, key=lambda n: abs(w.components[n])) in ("dtheta6", "base_ty")
    assert abs(w.components["dtheta6"]) > 0.5
    assert rep.condition_number > 1 / rep.weak_tol
    assert "dtheta6" in format_report(rep).split("nearly unidentifiable")[1]


def test_affine_base_absorbs_dtheta1(kuka, plan9):
    rep = identifiability_report(
        kuka, q=plan9.poses.q, parameters=parse_parameter_list(kuka, "offsets"), base="affine"
    )
    assert set(rep.unidentifiable) == {"dtheta1", "dtheta6"}
    assert "affine" in rep.reasons["dtheta1"]


def test_report_serialises_and_renders(kuka, plan9):
    rep = identifiability_report(kuka, q=plan9.poses.q)
    doc = json.loads(json.dumps(rep.to_dict()))
    assert doc["unidentifiable"] == list(rep.unidentifiable)
    assert doc["exact_tol_relative"] == rep.exact_tol
    assert len(doc["relative_singular_values"]) == 6 + 28
    text = format_report(rep)
    assert "dtheta6: same effect as a base translation" in text
    assert f"{rep.condition_number:.3g}" in text


# ------------------------------------------------------------------------------------- aliases


@pytest.mark.parametrize("n_points", [5, 9])
def test_dalpha_errors_alias_into_dtheta4_as_the_joint_estimator_shows(
    kuka, paper_study, tab33, n_points
):
    run = paper_study.runs[n_points]
    bias = bias_from(kuka, q=run.q, estimated=OFFSETS_2_5, deviations=tab33)
    b4, terms = bias["dtheta4"]
    top3 = [name for name, _ in terms[:3]]
    assert {"dalpha1", "dalpha2"} <= set(top3)
    assert sum(v for n, v in terms if n.startswith("dalpha")) == pytest.approx(b4, rel=0.1)
    est = run.estimates["joint (SE(3) base + offsets)"]
    actual_err = est.offsets[3] - tab33[3, 0]
    # The joint estimator's δθ4 error (noise included) is the predicted alias bias.
    assert b4 < -10e-3
    assert actual_err == pytest.approx(b4, rel=0.05)
    assert "dtheta4: bias" in format_bias(bias, ["dtheta4"])


def _realised_bias(kuka, q, delta, estimated):
    """Noise-free least-squares estimate of ``estimated`` minus the truth."""
    T_bt = paper_instrument_pose(orthonormalize=True)
    p_base = tcp_position(kuka, q, rows=kuka.rows + delta)
    T_tb = np.linalg.inv(T_bt)
    p_tracker = p_base @ T_tb[:3, :3].T + T_tb[:3, 3]
    est = estimate(kuka, q=q, p_tracker=p_tracker, parameters=estimated)
    assert est.success and not est.identifiability.unidentifiable
    names = dh_parameter_names(kuka)
    truth = delta.ravel()
    return np.array([est.parameters[n] - truth[names.index(n)] for n in estimated])


def test_bias_matches_finite_differences_of_the_estimator(kuka, tab33):
    rng = np.random.default_rng(5)
    q = random_q(kuka, rng, 15)
    eps = 0.1
    delta = tab33 * rng.uniform(0.5, 1.5, size=tab33.shape)
    b_plus = _realised_bias(kuka, q, eps * delta, OFFSETS_2_5)
    b_minus = _realised_bias(kuka, q, -eps * delta, OFFSETS_2_5)
    realised = (b_plus - b_minus) / (2 * eps)
    bias = bias_from(kuka, q=q, estimated=OFFSETS_2_5, deviations=delta)
    predicted = np.array([bias[n][0] for n in OFFSETS_2_5])
    assert np.linalg.norm(realised) > 1e-4  # a bias worth predicting [rad]
    assert np.linalg.norm(predicted - realised) < 1e-3 * np.linalg.norm(realised)  # 1e-6 seen
    # the one-sided realised bias (the linear regime, 0.1 x Tab 3.3) is within 5 % too
    assert np.linalg.norm(predicted * eps - b_plus) < 0.05 * np.linalg.norm(b_plus)


def test_alias_matrix_columns_are_the_estimators_sensitivities(kuka, plan9):
    q = plan9.poses.q
    names_E, names_U, A = alias_matrix(kuka, q=q, estimated=OFFSETS_2_5)
    assert names_E[:6] == ["base_tx", "base_ty", "base_tz", "base_rx", "base_ry", "base_rz"]
    assert names_E[6:] == OFFSETS_2_5
    assert len(names_U) == 28 - 4 and A.shape == (10, 24)
    h = 1e-6
    names = dh_parameter_names(kuka)
    for u in ("dalpha1", "dalpha2", "da4"):
        delta = np.zeros((7, 4))
        delta.ravel()[names.index(u)] = h
        fd = (
            _realised_bias(kuka, q, delta, OFFSETS_2_5)
            - _realised_bias(kuka, q, -delta, OFFSETS_2_5)
        ) / (2 * h)
        col = A[6:, names_U.index(u)]
        np.testing.assert_allclose(fd, col, rtol=1e-3, atol=1e-4 * np.max(np.abs(col)))
    # dtheta1 is absorbed by the base yaw exactly: no alias into the offsets
    np.testing.assert_allclose(A[6:, names_U.index("dtheta1")], 0.0, atol=1e-9)
    np.testing.assert_allclose(A[5, names_U.index("dtheta1")], 1.0, atol=1e-9)


# -------------------------------------------------------------------------------------- errors


def test_bad_input_raises_estimation_errors(kuka, plan9, tab33):
    q = plan9.poses.q
    with pytest.raises(EstimationError, match="Expected parameters DH deviation names"):
        identifiability_report(kuka, q=q, parameters=["dfoo2"])
    with pytest.raises(EstimationError, match=r"Expected q of shape \(n, 6\)"):
        identifiability_report(kuka, q=q[:, :5])
    with pytest.raises(EstimationError, match="Expected base 'rigid' or 'affine'"):
        identifiability_report(kuka, q=q, base="similar")
    with pytest.raises(EstimationError, match="exact_tol < weak_tol"):
        identifiability_report(kuka, q=q, exact_tol=1e-2, weak_tol=1e-3)
    with pytest.raises(EstimationError, match="at least 3 poses"):
        identifiability_report(kuka, q=q[:2])
    with pytest.raises(EstimationError, match="disjoint"):
        alias_matrix(kuka, q=q, estimated=["dtheta2"], unmodelled=["dtheta2"])
    with pytest.raises(EstimationError, match=r"dtheta6 .*base translation"):
        alias_matrix(kuka, q=q, estimated=["dtheta2", "dtheta6"])
    with pytest.raises(EstimationError, match=r"Expected deviations of shape \(7, 4\)"):
        bias_from(kuka, q=q, estimated=OFFSETS_2_5, deviations=tab33[:6])
    with pytest.raises(EstimationError, match="as a list of names"):
        alias_matrix(kuka, q=q, estimated="dtheta2")


# ------------------------------------------------------------------------------------------ CLI


def test_cli_identifiability(kuka, plan9, tmp_path):
    path = tmp_path / "poses.csv"
    write_poses(path, plan9.poses)
    out: list[str] = []
    args = SimpleNamespace(
        robot="kuka-kr6-r900-sixx",
        poses=str(path),
        parameters="offsets",
        output=str(tmp_path / "ident.json"),
    )
    assert cli_identifiability(args, out.append) == 0
    text = "\n".join(out)
    assert "dtheta6: same effect as a base translation" in text
    assert "identifiable (4): dtheta2, dtheta3, dtheta4, dtheta5" in text
    doc = json.loads((tmp_path / "ident.json").read_text(encoding="utf-8"))
    assert sorted(doc["unidentifiable"]) == ["dtheta1", "dtheta6"]  # in the order fixed
    args.parameters = "dtheta2,dbogus"
    with pytest.raises(RobaccError, match="dbogus"):
        cli_identifiability(args, out.append)


def test_tall_jacobian_compacted_to_its_r_factor_gives_the_same_report(monkeypatch):
    """At many poses the analysis runs on the R factor of the column-scaled Jacobian (same J^T J):
    the same selection, reasons and combinations as on the tall matrix itself."""
    import robacc.estimation.identifiability as ident

    model = load_model("kuka-kr6-r900-sixx")
    rng = np.random.default_rng(11)
    q = rng.uniform(-1.0, 1.0, (400, 6))
    fast = identifiability_report(model, q=q)
    monkeypatch.setattr(ident, "_compact", lambda Js: Js)
    slow = identifiability_report(model, q=q)
    assert fast.identifiable == slow.identifiable
    assert fast.unidentifiable == slow.unidentifiable
    assert fast.reasons == slow.reasons
    assert fast.condition_number == pytest.approx(slow.condition_number, rel=1e-10)
    big = slow.singular_values > 1e-8
    assert np.allclose(fast.singular_values[big], slow.singular_values[big], rtol=1e-10)
    for a, b in zip(fast.redundancies, slow.redundancies, strict=True):
        assert a.combination.keys() == b.combination.keys()
        assert np.allclose(list(a.combination.values()), list(b.combination.values()), rtol=1e-9)

"""Compensation with Hayati's beta in the truth (issue 17 item 1): the Newton steps of
``kinematics.compensation`` evaluate the chain with ``chain_with_beta``; targets reached to 1e-5 m,
DH and MDH."""

from __future__ import annotations

import numpy as np
import pytest

from robacc.estimation.calibration import calibrate
from robacc.geometry.registration import fit_rigid_transform
from robacc.kinematics.convert import convert_model
from test_parallel_axes import _series, _truth


@pytest.fixture(scope="module")
def ur10_mdh(ur10):
    return convert_model(ur10, "mdh")


# ------------------------------------------------------------------------------ compensation


@pytest.mark.parametrize("convention", ["dh", "mdh"])
def test_compensation_reaches_the_targets_with_beta_in_the_truth(ur10, ur10_mdh, convention):
    """Closed loop: the truth has beta (and DH deviations); calibrate it, load it back through the
    files, compensate ISO-like targets; the truth at the compensated joints reaches every target
    to 1e-5 m, where the nominal joints miss by the deviations (tenths of a millimetre)."""
    from robacc.kinematics.chain import fk
    from robacc.kinematics.compensation import compensate, tcp_offset

    model = ur10 if convention == "dh" else ur10_mdh
    truth = _truth(model)
    rng = np.random.default_rng(41)
    res = calibrate(model, _series(truth, rng), probe0=(0.0, 0.0, 0.093), parallel_axes=True)
    nominal = model.with_rows(np.vstack([model.dh, res.nominal.tool]))
    q_nom = rng.uniform(-1.0, 1.0, size=(12, 6))
    q_nom[:, 1] = rng.uniform(-2.0, -1.0, 12)
    q_nom[:, 2] = rng.uniform(0.6, 1.8, 12)  # elbow bent, wrist not straight: no singularity
    q_nom[:, 4] = rng.choice([-1.0, 1.0], 12) * rng.uniform(0.5, 1.5, 12)
    T_target = fk(nominal, q_nom)
    comp = compensate(res.predictor, T_target, reference=nominal, q_nominal=q_nom)
    assert all(e is None for e in comp.errors), comp.errors
    # the truth's base frame is the calibration's up to the gauge (MDH: row 1's a, alpha)
    q_any = rng.uniform(-2, 2, size=(40, 6))
    align = fit_rigid_transform(p_from=res.predict_base(q_any), p_to=truth.predict_base(q_any)).T
    X = tcp_offset(res.predictor, nominal)
    want = T_target[:, :3, 3] @ align[:3, :3].T + align[:3, 3]
    miss = np.linalg.norm((truth.predict_pose(comp.q) @ X)[:, :3, 3] - want, axis=1)
    assert miss.max() < 1e-5  # m
    nominal_miss = np.linalg.norm((truth.predict_pose(q_nom) @ X)[:, :3, 3] - want, axis=1)
    assert nominal_miss.min() > 1e-4  # m

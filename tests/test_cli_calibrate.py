"""robacc.cli.calibrate: the start probe of an IPA calibration, --parallel-axes, --holdout-groups."""

from __future__ import annotations

import json
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from robacc.assessment.cube_series import TMAC_PROBE_M
from robacc.cli.calibrate import _start_probe


def _series(t_mm: tuple[float, float, float]) -> SimpleNamespace:
    T = np.eye(4)
    T[:3, 3] = np.asarray(t_mm) * 1e-3
    return SimpleNamespace(T_flange_probe_init=T)


def test_first_series_with_a_translation_gives_the_start() -> None:
    # Series B and C of the IPA set carry a rotation only; D carries the 109 mm hand-eye offset.
    start = _start_probe([_series((0, 0, 0)), _series((0, 0, 0)), _series((0.08, 0, -109.0))])
    np.testing.assert_allclose(start, [0.08e-3, 0.0, -0.109])


def test_without_any_translation_the_tmac_offset_is_the_start() -> None:
    np.testing.assert_allclose(_start_probe([_series((0, 0, 0))]), TMAC_PROBE_M)


# ------------------------------------------------------- --parallel-axes and --holdout-groups

EXCERPT = Path(__file__).resolve().parent / "data" / "ipa_excerpt"


def _main(capsys, *args: object) -> tuple[int, str, str]:
    from robacc.cli.main import main

    code = main([str(a) for a in args])
    cap = capsys.readouterr()
    return code, cap.out, cap.err


def test_parallel_axes_and_within_series_holdout_on_the_ipa_excerpt(capsys, tmp_path) -> None:
    """``--parallel-axes --holdout-groups 0.2 --seed 3`` on 40-pose excerpts of the IPA series:
    beta of rows 2, 3 printed and carried by both files; the within-series table is the library's
    protocol on the same split; calibration.json records both protocols and the floors."""
    from robacc.estimation.protocols import within_series_holdout
    from robacc.io import ipa_series_dir, read_ipa_series
    from robacc.io.calibration_file import load_calibration
    from robacc.io.model_file import load_model

    out = tmp_path / "cal"
    code, said, err = _main(
        capsys,
        *("calibrate", "--robot", "ur10", "--ipa", EXCERPT, "--train", "A,B,C", "--test", "D"),
        *("--compliance", "--parallel-axes", "--holdout-groups", "0.2", "--seed", "3", "-o", out),
    )
    assert code == 0, err
    assert "parallel-axis beta (rows with nominally parallel axes, Hayati): beta2" in said
    assert "within-series hold-out (20 % of the pose groups" in said
    assert "leave-series-out (train A,B,C; base re-fitted): D" in said
    assert "repeatability floor" in said and "A - (no revisits)" in said
    doc = json.loads((out / "calibration.json").read_text())
    prot = doc["protocols"]
    assert set(prot) == {"leave_series_out", "within_series", "repeatability_floor"}
    within = prot["within_series"]
    assert within["fraction"] == 0.2 and within["seed"] == 3 and set(within["test"]) == set("ABC")
    assert prot["leave_series_out"]["test"]["D"]["rms_mm"] == doc["test"]["D"]["rms_mm"]
    assert load_calibration(out).beta is not None
    # the same split and options through the library give the same numbers
    series = {k: read_ipa_series(ipa_series_dir(EXCERPT, k)) for k in "ABC"}
    probe0 = next(
        s.T_flange_probe_init[:3, 3]
        for s in series.values()
        if np.linalg.norm(s.T_flange_probe_init[:3, 3]) > 1e-3
    )
    lib = within_series_holdout(
        load_model("ur10"),
        [(k, s.q, s.p_tracker) for k, s in series.items()],
        fraction=0.2,
        rng=np.random.default_rng(3),
        compliance=True,
        base_tilt=True,
        parallel_axes=True,
        probe0=probe0,
    )
    for k in "ABC":
        assert within["test"][k]["rms_mm"] == pytest.approx(lib.test[k]["rms_mm"], rel=1e-9)
        assert within["groups"][k]["held_out"] >= 1
    assert within["pooled"]["rms_mm"] == pytest.approx(lib.pooled["rms_mm"], rel=1e-9)


def test_holdout_without_test_and_bad_fractions(capsys, tmp_path) -> None:
    base = ("calibrate", "--robot", "ur10", "--ipa", EXCERPT, "--train", "A,B")
    code, said, err = _main(capsys, *base, "--holdout-groups", "0.3", "-o", tmp_path / "a")
    assert code == 0, err
    assert "within-series hold-out (30 %" in said and "leave-series-out" not in said
    assert "parallel-axis beta (rows with nominally parallel axes" in said  # on by default
    doc = json.loads((tmp_path / "a" / "calibration.json").read_text())
    assert "leave_series_out" not in doc["protocols"] and doc["test"] == {}
    assert "parallel_axes" in doc["predictor"]
    code, said, err = _main(
        capsys, *base, "--holdout-groups", "0.3", "--no-parallel-axes", "-o", tmp_path / "n"
    )
    assert code == 0, err
    assert "parallel-axis" not in said  # switched off: calibrated as before beta
    doc = json.loads((tmp_path / "n" / "calibration.json").read_text())
    assert "parallel_axes" not in doc["predictor"] and doc["predictor"]["format"] == 1
    for bad in ("0", "1", "nan", "-0.2"):
        code, _, err = _main(capsys, *base, "--holdout-groups", bad, "-o", tmp_path / "b")
        assert code == 2 and "--holdout-groups between 0 and 1" in err
    assert not (tmp_path / "b").exists()
    code, _, err = _main(capsys, *base, "-o", tmp_path / "c")
    assert code == 2 and "--holdout-groups" in err  # neither --test nor the within-series one


def test_a_robot_without_parallel_axes_says_so(capsys, tmp_path) -> None:
    """The Franka Panda (MDH, 7 joints) has no nominally parallel consecutive axes."""
    from robacc.datasets import Measurements
    from robacc.estimation.calibration import tool_row_from_offset
    from robacc.io import write_measurements
    from robacc.io.model_file import load_model
    from robacc.kinematics.chain import fk_tool, tcp_position

    panda = load_model("franka-panda")
    rows = panda.rows.copy()  # a probe off the flange axis (on it, theta7 would be unseen)
    probe = fk_tool(panda)[:3, 3] + [0.005, 0.003, 0.0]
    rows[-1] = tool_row_from_offset(probe, reference=panda.tool, convention="mdh")
    rng = np.random.default_rng(5)
    lim = panda.joint_limits
    for name, shift in (("s1", (2.0, 0.0, 0.0)), ("s2", (0.0, 2.0, 0.1))):
        q = rng.uniform(0.8 * lim[:, 0], 0.8 * lim[:, 1], size=(30, 7))
        p = tcp_position(panda, q, rows=rows) + np.asarray(shift)
        write_measurements(
            tmp_path / f"{name}.csv",
            Measurements(
                point=[f"P{i + 1}" for i in range(30)], cycle=np.ones(30, int), p_tracker=p, q=q
            ),
        )
    code, said, err = _main(
        capsys,
        *("calibrate", "--robot", "franka-panda", "--data", tmp_path / "s1.csv"),
        *("--data", tmp_path / "s2.csv", "--test", "s2", "--parallel-axes", "-o", tmp_path / "o"),
    )
    assert code == 0, err
    assert "franka" in said.lower() and "no nominally parallel consecutive joint axes" in said
    assert "parallel_axes" not in json.loads((tmp_path / "o" / "calibration.json").read_text())


def test_within_series_holdout_with_the_residual_model(capsys, tmp_path) -> None:
    """``--holdout-groups 0.2 --residual kernel`` on own data with a pose-dependent ripple the
    physics cannot express: the residual model, fitted on the training part of the split, beats
    the physics on the held-out pose groups of every series; printed beside the physics, recorded
    in calibration.json protocols, and the library's protocol on the same split (residual model
    drawn from seed + 1) gives the same numbers. (The leave-series-out s3 rides along.)"""
    from robacc.datasets import Measurements
    from robacc.estimation.calibration import tool_row_from_offset
    from robacc.estimation.protocols import within_series_holdout
    from robacc.io import write_measurements
    from robacc.io.model_file import load_model
    from robacc.kinematics.chain import fk_tool, tcp_position

    ur10 = load_model("ur10")
    rows = ur10.rows.copy()
    rows[1, 2] += 0.3e-3
    probe = fk_tool(ur10)[:3, 3] + [0.005, 0.003, 0.0]
    rows[-1] = tool_row_from_offset(probe, reference=ur10.tool, convention="dh")
    rng = np.random.default_rng(21)
    centre = np.array([0.3, -1.2, 1.1, -1.4, -1.5, 0.2])
    series = []
    for name, shift in (("s1", (2.0, 0.5, -0.4)), ("s2", (1.0, -1.0, 0.2)), ("s3", (1, 1, 0))):
        q = np.repeat(centre + rng.uniform(-0.35, 0.35, size=(150, 6)), 2, axis=0)
        p = tcp_position(ur10, q, rows=rows)
        p[:, 0] += 0.3e-3 * np.sin(8 * q[:, 0]) * np.cos(6 * q[:, 1])
        p += rng.normal(scale=5e-6, size=p.shape) + np.asarray(shift)
        series.append((name, q, p))
        write_measurements(
            tmp_path / f"{name}.csv",
            Measurements(
                point=[f"P{i // 2 + 1}" for i in range(300)],
                cycle=np.tile([1, 2], 150),
                p_tracker=p,
                q=q,
            ),
        )
    out = tmp_path / "cal"
    code, said, err = _main(
        capsys,
        *("calibrate", "--robot", "ur10", "--data", tmp_path / "s1.csv"),
        *("--data", tmp_path / "s2.csv", "--data", tmp_path / "s3.csv", "--train", "s1,s2"),
        *("--test", "s3", "--holdout-groups", "0.2"),
        *("--residual", "kernel", "--no-parallel-axes", "-o", out),
    )
    assert code == 0, err
    assert "+residual" in said and "residual model fitted on the training rows of the split" in said
    within = json.loads((out / "calibration.json").read_text())["protocols"]["within_series"]
    hyb = within["residual_model"]
    assert within["pooled"]["rms_mm"] > 0.1  # the ripple stays in the physics
    assert hyb["pooled"]["rms_mm"] < 0.5 * within["pooled"]["rms_mm"]
    for k in ("s1", "s2"):
        assert hyb["test"][k]["rms_mm"] < within["test"][k]["rms_mm"]
        assert f"{hyb['test'][k]['rms_mm']:9.3f}" in said
    lib = within_series_holdout(
        ur10,
        series[:2],
        fraction=0.2,
        rng=np.random.default_rng(0),
        residual={"rng": np.random.default_rng(1)},
        compliance=False,
        base_tilt=False,
        probe0=fk_tool(ur10)[:3, 3],
    )
    assert lib.residual is not None
    assert hyb["pooled"]["rms_mm"] == pytest.approx(lib.residual["pooled"]["rms_mm"], rel=1e-6)


IPA_FULL = Path(__file__).resolve().parents[1] / "data" / "ipa-robot-accuracy"


@pytest.mark.slow
def test_ipa_within_series_holdout_with_the_residual_model(capsys, tmp_path) -> None:
    """The README's within-series rows through ``calibrate`` (issue 17: the residual model at
    <= 0.12 mm on Series A and <= 0.20 mm pooled, fitted on the training part of the split)."""
    out = tmp_path / "cal"
    code, _, err = _main(
        capsys,
        *("calibrate", "--robot", "ur10", "--ipa", IPA_FULL, "--train", "A,B,C,D"),
        *("--compliance", "--holdout-groups", "0.2", "--seed", "0", "--residual", "kernel"),
        *("-o", out),
    )
    assert code == 0, err
    within = json.loads((out / "calibration.json").read_text())["protocols"]["within_series"]
    hyb = within["residual_model"]
    assert within["pooled"]["rms_mm"] == pytest.approx(0.434, abs=0.002)  # physics + beta
    assert hyb["test"]["A"]["rms_mm"] <= 0.12 and hyb["pooled"]["rms_mm"] <= 0.20
    for k in "ABCD":
        assert hyb["test"][k]["rms_mm"] < within["test"][k]["rms_mm"]

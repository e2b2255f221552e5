"""Outlier screening of shots: typos are found and excluded, honest shots never are.

Closed loops on simulated campaigns (the paper's robot and noise, seeded): a typo shot (x_mm = 0) or
five of thirty shots 100 mm off must not move any AP or RP by more than the noise, and no honest
campaign (three noise models, several seeds) loses a shot.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from robacc.assessment.plausibility import gate_assessment
from robacc.assessment.screening import (
    FIT_FLOOR_M,
    SHOT_FLOOR_M,
    SHOT_K,
    group_shots,
    screen_cycles,
    screen_poses_against_fit,
)
from robacc.datasets import Measurements
from robacc.geometry.frames import matrix_from_rpy, transform
from robacc.io import write_measurements, write_poses
from robacc.io.model_file import load_deviations, load_model
from robacc.iso9283.planning import plan_iso_test
from robacc.kinematics.chain import tcp_position
from robacc.kinematics.model import apply_deviations
from robacc.simulation.campaign import (
    IsotropicNoise,
    LaserTrackerNoise,
    PaperNoise,
    paper_instrument_pose,
    simulate_campaign,
)

ROBOT = "kuka-kr6-r900-sixx"


def _campaign(noise, *, cycles: int = 30, seed: int = 0, n_points: int = 9):
    model = load_model(ROBOT)
    poses = plan_iso_test(model, n_points=n_points).poses
    actual = apply_deviations(model, load_deviations("paper-tab-3-3-corrected"))
    assert poses.q is not None
    meas, _ = simulate_campaign(
        p_actual_base=tcp_position(actual, poses.q),
        T_base_tracker=paper_instrument_pose(orthonormalize=False),
        noise=noise,
        cycles=cycles,
        rng=np.random.default_rng(seed),
        point_names=poses.points,
    )
    return model, poses, meas


def _replace_shots(meas: Measurements, idx, p_tracker) -> Measurements:
    p = np.array(meas.p_tracker)
    p[idx] = p_tracker
    return Measurements(point=meas.point, cycle=meas.cycle, p_tracker=p, source=meas.source)


@pytest.mark.parametrize(
    "noise", [PaperNoise(), IsotropicNoise(sigma=0.02e-3), LaserTrackerNoise()]
)
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_honest_campaigns_lose_no_shot(noise, seed):
    _, _, meas = _campaign(noise, seed=seed)
    res = screen_cycles(meas)
    assert res.outliers == () and not res.outlier_mask.any()
    assert res.apply(meas) is meas


def test_noise_free_campaign_loses_no_shot():
    """MAD = 0 (no noise): the floor keeps every shot."""
    _, _, meas = _campaign(None, cycles=5)
    assert screen_cycles(meas).outliers == ()


def test_typo_shot_is_found_with_its_row_and_reason():
    _, _, meas = _campaign(PaperNoise())
    i = int(np.flatnonzero(np.asarray(meas.point) == "P1")[7])
    p = np.array(meas.p_tracker[i])
    p[0] = 0.0  # x_mm = 0
    bad = Measurements(
        point=meas.point,
        cycle=meas.cycle,
        p_tracker=_replace_shots(meas, i, p).p_tracker,
        rows=np.arange(2, len(meas) + 2),
        source="m.csv",
    )
    res = screen_cycles(bad)
    assert [(o.point, o.cycle, o.row) for o in res.outliers] == [("P1", int(meas.cycle[i]), i + 2)]
    assert f"P1 cycle {int(meas.cycle[i])} (row {i + 2}) is" in res.outliers[0].reason
    assert res.outliers[0].distance_mm > 100
    kept = res.apply(bad)
    assert len(kept) == len(meas) - 1 and kept.rows is not None and i + 2 not in set(kept.rows)
    doc = res.to_report_dict()
    assert doc["n_outliers"] == 1 and doc["outliers"][0]["row"] == i + 2
    assert "1 outlier shot(s) excluded" in (res.note() or "")


@settings(max_examples=25, deadline=None)
@given(
    k=st.integers(min_value=1, max_value=14),
    offset_mm=st.floats(min_value=1.0, max_value=500.0),
    axis=st.integers(0, 2),
    seed=st.integers(0, 2**16),
)
def test_a_minority_of_bad_shots_is_found_exactly(k, offset_mm, axis, seed):
    """Up to 14 of 30 cycles of one pose off by 1..500 mm: exactly those are flagged."""
    rng = np.random.default_rng(seed)
    n = 30
    p = rng.normal(0, 0.02e-3, (n, 3)) + np.array([0.5, 0.2, 0.3])
    bad = rng.choice(n, size=k, replace=False)
    p[bad, axis] += offset_mm * 1e-3
    meas = Measurements(point=("P1",) * n, cycle=np.arange(1, n + 1), p_tracker=p)
    res = screen_cycles(meas)
    assert sorted(np.flatnonzero(res.outlier_mask)) == sorted(bad)


def test_threshold_is_at_least_the_floor_and_k_sigma():
    _, _, meas = _campaign(PaperNoise())
    res = screen_cycles(meas)
    thr_mm = max(SHOT_K * res.sigma_mm, SHOT_FLOOR_M * 1e3)
    # a shot just inside the threshold stays, just outside goes
    i = 3
    for factor, flagged in ((0.8, False), (1.3, True)):
        p = np.array(meas.p_tracker)
        sel = np.flatnonzero(np.asarray(meas.point) == meas.point[i])
        med = np.median(p[sel], axis=0)
        p[i] = med + np.array([factor * thr_mm * 1e-3, 0, 0])
        m2 = Measurements(point=meas.point, cycle=meas.cycle, p_tracker=p)
        assert bool(screen_cycles(m2).outlier_mask[i]) is flagged


def test_two_disagreeing_cycles_are_undecided_and_kept():
    p = np.array([[0.5, 0.2, 0.3], [0.6, 0.2, 0.3]])
    meas = Measurements(point=("P1", "P1"), cycle=np.array([1, 2]), p_tracker=p)
    res = screen_cycles(meas)
    assert res.undecided == ("P1",) and res.outliers == () and res.unscreened == ("P1",)


def test_group_shots_index_and_groups():
    index, groups = group_shots(("a", "b", "a", "c"), ["a", "b"])
    assert index.tolist() == [0, 1, 0, -1]
    assert [g.tolist() for g in groups] == [[0, 2], [1]]


def test_against_the_fit_flags_a_lone_typo_pose_only():
    """Worst first: a 300 mm typo among 12 single-shot poses is found, its residual against the
    fit of the others; a pose of many cycles, or several bad poses, are left to the gates."""
    rng = np.random.default_rng(7)
    c = rng.uniform(-0.4, 0.4, (12, 3)) + np.array([0.8, 0.0, 0.5])
    T = transform(matrix_from_rpy([0.1, -0.2, 2.0]), [1.5, -0.5, 0.2])
    m = c @ T[:3, :3].T + T[:3, 3] + rng.normal(0, 1e-3, c.shape)  # 1 mm robot errors
    m[4, 0] = 0.0
    hits = screen_poses_against_fit(p_commanded=c, p_measured=m, n_shots=[1] * 12)
    assert [i for i, _, _ in hits] == [4]
    _, r, thr = hits[0]
    assert r > 0.1 and thr >= FIT_FLOOR_M
    assert screen_poses_against_fit(p_commanded=c, p_measured=m, n_shots=[30] * 12) == []
    m[7, 1] += 0.2  # two bad poses of twelve: more than 10 %, not typos
    assert screen_poses_against_fit(p_commanded=c, p_measured=m, n_shots=[1] * 12) == []


def test_gate_screens_a_single_cycle_typo_against_the_fit():
    """One cycle per pose: the typo pose (x_mm = 0) is excluded against the rigid fit of the others."""
    model, poses, meas = _campaign(PaperNoise(), cycles=1, n_points=9)
    p = np.array(meas.p_tracker)
    p[4, 0] = 0.0
    bad = Measurements(point=meas.point, cycle=meas.cycle, p_tracker=p, source="m.csv")
    kept, gate = gate_assessment(model, poses, bad, poses_source="p.csv")
    assert [o.point for o in gate.screening.outliers] == [meas.point[4]]
    assert "from the rigid fit of the other poses" in gate.screening.outliers[0].reason
    assert meas.point[4] not in kept.point and gate.plausibility.ok


# --------------------------------------------------------------------------- end to end (issue 12)


def _assess(poses: Path, meas: Path, out: Path) -> dict:
    p = subprocess.run(
        [
            sys.executable,
            "-m",
            "robacc",
            "assess",
            "--robot",
            ROBOT,
            "--poses",
            str(poses),
            "--measurements",
            str(meas),
            "--no-html",
            "-o",
            str(out),
        ],
        capture_output=True,
        text=True,
    )
    assert p.returncode == 0, p.stderr
    return json.loads((out / "report.json").read_text())


def test_a_typo_moves_no_ap_or_rp_beyond_the_noise(tmp_path):
    """One shot with x_mm = 0 among 30 cycles of P1 (RP(P1) was 174.4 mm), and five of thirty P3
    shots 100 mm off (every AP changed, 7.0-13.5 mm against 3.4-5.1 mm): after screening, every AP
    and RP within the noise of the clean campaign's.

    Tolerances from the noise: a shot's robust sigma s (about 0.007 mm per axis here); AP is a
    difference of 30-shot means, moved by a few s/sqrt(25) when 5 shots go (atol 3 s); RP moves by
    its own sampling error, a fraction of RP (atol 0.2 RP, RP ~ 0.03 mm)."""
    _, poses, meas = _campaign(PaperNoise(), cycles=30, seed=4)
    write_poses(tmp_path / "poses.csv", poses)
    write_measurements(tmp_path / "clean.csv", meas)
    p = np.array(meas.p_tracker)
    names = np.asarray(meas.point)
    typo = np.array(p)
    typo[np.flatnonzero(names == "P1")[11], 0] = 0.0
    write_measurements(tmp_path / "typo.csv", _replace_shots(meas, slice(None), typo))
    off = np.array(p)
    off[np.flatnonzero(names == "P3")[[2, 9, 15, 21, 28]], 1] += 0.1
    write_measurements(tmp_path / "off.csv", _replace_shots(meas, slice(None), off))
    clean = _assess(tmp_path / "poses.csv", tmp_path / "clean.csv", tmp_path / "oc")
    sigma_mm = screen_cycles(meas).sigma_mm
    for name, n_out in (("typo", 1), ("off", 5)):
        doc = _assess(tmp_path / "poses.csv", tmp_path / f"{name}.csv", tmp_path / f"o_{name}")
        assert len(doc["screening"]) == n_out, doc["screening"]
        assert all(s["reason"] for s in doc["screening"])
        for a, b in zip(clean["points"], doc["points"], strict=True):
            assert a["point"] == b["point"]
            assert b["AP_mm"] == pytest.approx(a["AP_mm"], abs=3 * sigma_mm), name
            assert b["RP_mm"] == pytest.approx(a["RP_mm"], abs=0.2 * a["RP_mm"]), name


def test_keep_outliers_keeps_and_still_lists_them():
    model, poses, meas = _campaign(PaperNoise(), cycles=10)
    p = np.array(meas.p_tracker)
    p[3, 0] = 0.0
    bad = Measurements(point=meas.point, cycle=meas.cycle, p_tracker=p, source="m.csv")
    kept, gate = gate_assessment(model, poses, bad, keep_outliers=True)
    assert kept is bad and len(gate.screening.outliers) == 1
    assert "kept (--keep-outliers)" in (gate.screening.note() or "")
    excluded, gate2 = gate_assessment(model, poses, bad)
    assert len(excluded) == len(bad) - 1 and gate2.screening.excluded


def _screen_cycles_loop(meas: Measurements) -> tuple[list[tuple[str, int, float, float]], list]:
    """The per-pose loop the vectorised screening replaced (the oracle): outliers in pose order."""
    from robacc.assessment.screening import MAD_TO_SIGMA, MIN_SHOTS

    names = meas.names()
    gi, groups = group_shots(meas.point, names)
    counts = np.array([len(g) for g in groups])
    dev = np.full(meas.p_tracker.shape, np.nan)
    for sel in groups:
        dev[sel] = meas.p_tracker[sel] - np.median(meas.p_tracker[sel], axis=0)
    ok = (gi >= 0) & (counts[np.maximum(gi, 0)] >= MIN_SHOTS)
    pooled = MAD_TO_SIGMA * float(np.median(np.abs(dev[ok]))) if ok.any() else 0.0
    dist = np.linalg.norm(dev, axis=1)
    found, undecided = [], []
    for g, name in enumerate(names):
        sel = groups[g]
        if counts[g] == 2:
            thr = max(SHOT_K * pooled, SHOT_FLOOR_M)
            gap = np.linalg.norm(meas.p_tracker[sel[0]] - meas.p_tracker[sel[1]])
            if gap > 2 * thr:
                undecided.append(name)
            continue
        if counts[g] < MIN_SHOTS:
            continue
        own = MAD_TO_SIGMA * float(np.median(np.abs(dev[sel])))
        thr = max(SHOT_K * max(pooled, own), SHOT_FLOOR_M)
        found += [(name, int(meas.cycle[i]), dist[i], thr) for i in sel[dist[sel] > thr]]
    return found, undecided


@pytest.mark.parametrize("seed", range(4))
def test_vectorised_screening_equals_the_per_pose_loop(seed):
    rng = np.random.default_rng(seed)
    n = 300
    counts = rng.choice([1, 2, 3, 5, 30], size=n, p=[0.1, 0.1, 0.5, 0.2, 0.1])
    point = np.repeat([f"P{i}" for i in range(n)], counts)
    order = rng.permutation(point.size)  # shots interleaved, as a real file may be
    cycle = np.concatenate([np.arange(1, c + 1) for c in counts])[order]
    centre = rng.uniform(-1, 1, (n, 3))[np.repeat(np.arange(n), counts)][order]
    p = centre + rng.normal(0, 2e-5, centre.shape)
    bad = rng.choice(p.shape[0], 25, replace=False)
    p[bad] += rng.normal(0, 3e-3, (25, 3))
    meas = Measurements(point=tuple(point[order]), cycle=cycle, p_tracker=p)
    res = screen_cycles(meas)
    found, undecided = _screen_cycles_loop(meas)
    got = [(o.point, o.cycle, o.distance_mm, o.threshold_mm) for o in res.outliers]
    assert [g[:2] for g in got] == [f[:2] for f in found]
    assert np.allclose([g[2:] for g in got], [(d * 1e3, t * 1e3) for *_, d, t in found], rtol=1e-12)
    assert list(res.undecided) == undecided
    assert res.outlier_mask.sum() == len(found) > 0

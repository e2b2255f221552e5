"""``robacc plan --design density`` as a user runs it: real processes, real files, exit codes."""

from __future__ import annotations

import re
import subprocess
import sys

import numpy as np
import pytest

from robacc.io import read_poses
from robacc.io.model_file import load_model
from robacc.kinematics.chain import fk

ROBACC = [sys.executable, "-m", "robacc"]
BOX = "520,680,-80,80,170,330"  # mm, in front of the UR10


def run(*args):
    return subprocess.run([*ROBACC, *map(str, args)], capture_output=True, text=True)


def assert_bad_input(proc, *needles):
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert "Traceback" not in proc.stderr
    for n in needles:
        assert n in lines[0], lines[0]


@pytest.fixture(scope="module")
def box_plan(tmp_path_factory):
    out = tmp_path_factory.mktemp("density") / "density.csv"
    proc = run(
        "plan", "--robot", "ur10", "--design", "density", "--region-box-mm", BOX,
        "--coverage", 1.5, "--time-per-pose-s", 20, "-o", out,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    return out, proc.stdout


def test_box_plan_writes_reachable_poses_and_says_how_many(box_plan):
    out, stdout = box_plan
    model = load_model("ur10")
    poses = read_poses(out, n_joints=6, limits=model.joint_limits)
    m = re.search(r"coverage distance 1.5: (\d+) calibration poses", stdout)
    assert m, stdout
    assert len(poses) == int(m.group(1)) > 1
    T = fk(model, poses.q)
    np.testing.assert_allclose(T[:, :3, 3], poses.p_base, atol=1e-8)
    lo, hi = np.array([520, -80, 170]) * 1e-3, np.array([680, 80, 330]) * 1e-3
    assert np.all(poses.p_base >= lo - 1e-9) and np.all(poses.p_base <= hi + 1e-9)
    assert poses.branch is not None and len(set(poses.branch)) == 1
    mx = float(re.search(r"within 1.5 of one \(max ([0-9.]+)", stdout).group(1))
    assert mx <= 1.5
    assert f"{len(poses) * 20} s" in stdout  # the time estimate
    assert f"wrote {out}" in stdout


def test_simulate_and_calibrate_read_the_plan(box_plan, tmp_path):
    out, _ = box_plan
    meas = tmp_path / "meas.csv"
    proc = run(
        "simulate", "--robot", "ur10", "--poses", out, "--cycles", 2, "--joints",
        "--noise", "isotropic", "-o", meas,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    # one tool orientation leaves dtheta6 unseen: calibrate reads the pairs and says so
    proc = run(
        "calibrate", "--robot", "ur10", "--data", meas, "--accept-implausible", "-o",
        tmp_path / "cal",
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "cal" / "calibration.json").is_file()


def test_targets_with_joints_are_covered_by_a_subset(box_plan, tmp_path):
    out, _ = box_plan
    proc = run(
        "plan", "--robot", "ur10", "--design", "density", "--targets", out, "--coverage", 3,
        "-o", tmp_path / "sub.csv",
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert "every target within 3" in proc.stdout
    sub = read_poses(tmp_path / "sub.csv", n_joints=6)
    full = read_poses(out, n_joints=6)
    assert 1 <= len(sub) < len(full)


@pytest.mark.parametrize(
    ("args", "needles"),
    [
        (
            ("--region-box-mm", "3000,3100,3000,3100,0,100", "--region-step-mm", 50),
            ("out of reach",),
        ),
        (("--region-box-mm", "600,500,0,100,0,100"), ("--region-box-mm", "min <= max")),
        (("--region-box-mm", "1,2,3"), ("--region-box-mm", "6")),
        ((), ("--region-box-mm or --targets",)),
        (("--region-box-mm", BOX, "--length-scales", "0.1,-1"), ("length scales",)),
        (("--region-box-mm", BOX, "--residual-model", "no-such.npz"), ("no-such.npz",)),
    ],
)
def test_bad_density_requests_are_one_line(args, needles):
    assert_bad_input(run("plan", "--robot", "ur10", "--design", "density", *args), *needles)


def test_empty_target_list_is_one_line(tmp_path):
    empty = tmp_path / "targets.csv"
    empty.write_text("point,x_mm,y_mm,z_mm,roll_deg,pitch_deg,yaw_deg\n", encoding="utf-8")
    proc = run("plan", "--robot", "ur10", "--design", "density", "--targets", empty)
    assert_bad_input(proc, str(empty))


def test_density_options_need_density_mode():
    proc = run("plan", "--robot", "ur10", "--region-box-mm", BOX)
    assert_bad_input(proc, "--region-box-mm", "--design density")


def test_a_residual_model_file_sets_the_metric(tmp_path):
    arrays = {
        "joints": np.arange(5.0),
        "centres": np.zeros((1, 10)),
        "min_coverage": np.array([0.0]),
        "n_train": np.array([10.0]),
        "k0_axes": np.array([0.0, 1.0, 2.0]),
        "k0_hyper": np.array([0.2, 0.25, 0.3, 0.35, 2.0, 1e-4, 1e-5, 0.0]),
        "k0_w": np.zeros((1, 3)),
        "k0_Q_upper": np.zeros(1),
    }
    np.savez(tmp_path / "residual_model.npz", **arrays)
    proc = run(
        "plan", "--robot", "ur10", "--design", "density", "--region-box-mm", BOX,
        "--residual-model", tmp_path, "--region-step-mm", 40,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert "length scales 0.2, 0.25, 0.3, 0.35, 2 (" in proc.stdout
    assert "residual_model.npz" in proc.stdout


def test_program_visits_every_pose_once(tmp_path):
    out, progs = tmp_path / "d.csv", tmp_path / "progs"
    proc = run(
        "plan", "--robot", "ur10", "--design", "density", "--region-box-mm", BOX,
        "--coverage", 2.5, "--region-step-mm", 40, "-o", out, "--program", "urscript",
        "--program-dir", progs,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    poses = read_poses(out, n_joints=6)
    script = (progs / "density_calibration.script").read_text(encoding="utf-8")
    for name in poses.points:
        assert f"q{name} = [" in script
    assert "1 cycles" in script


def test_box_as_six_numbers_with_a_negative_one(tmp_path):
    out = tmp_path / "d.csv"
    proc = run(
        "plan", "--robot", "ur10", "--design", "density", "--region-box-mm", -80, 80, 520, 680,
        170, 330, "--coverage", 3, "--region-step-mm", 40, "-o", out,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert "x -80.0..80.0, y 520.0..680.0" in proc.stdout
    p = read_poses(out, n_joints=6).p_base
    assert p[:, 0].min() >= -0.08 - 1e-9 and p[:, 1].min() >= 0.52 - 1e-9

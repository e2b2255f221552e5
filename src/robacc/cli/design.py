"""``robacc plan --design``: D-optimal calibration poses."""

from __future__ import annotations

import argparse
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from pathlib import Path

    from robacc.estimation.density import CoverageMetric
    from robacc.estimation.residual_model import ResidualModel
    from robacc.kinematics.model import RobotModel


def cli_design(model: RobotModel, args: argparse.Namespace, say: Callable[[str], None]) -> int:
    """``robacc plan --design N``: design N poses for the ``full`` method and print/write them.

    Uses ``args.design`` (N), ``args.output`` (Poses CSV path or None), ``args.seed`` (default 0),
    ``args.candidates`` (default 2000); ``args.points`` is ignored. Points are named ``D01..``.
    """
    import numpy as np

    from robacc.estimation.design import (
        _check_count,
        candidate_poses,
        criterion_table,
        d_optimal_design,
        joint_space_candidates,
    )
    from robacc.io import write_poses
    from robacc.kinematics.ik import has_spherical_wrist

    n = getattr(args, "design", None)
    seed = getattr(args, "seed", None)
    seed = 0 if seed is None else seed
    n_cand = getattr(args, "candidates", None)
    n_cand = 2000 if n_cand is None else n_cand
    n = _check_count("--design", n, 1)
    _check_count("--seed", seed, 0)
    _check_count("--candidates", n_cand, n)
    ss = np.random.SeedSequence(int(seed)).spawn(2)
    rng_c = np.random.default_rng(ss[0])
    if has_spherical_wrist(model):
        cand = candidate_poses(model, n_candidates=n_cand, rng=rng_c)
        where = "ISO cube, orientation spread 30 deg"
    else:
        # no closed-form IK: draw the candidates in joint space instead of in the ISO cube
        cand = joint_space_candidates(model, n_candidates=n_cand, rng=rng_c)
        where = "joint space, TCP above z = 0"
    design = d_optimal_design(model, cand, n, rng=np.random.default_rng(ss[1]))
    say(
        f"{model.name}: {n} poses chosen from {n_cand} candidates ({where}, seed {seed}; "
        f"{design.exchanges} exchanges)"
    )
    poses = design.poses
    assert poses.q is not None
    if getattr(args, "output", None):
        # written before anything is printed, so that a closed pipe (| head) cannot cost the file
        write_poses(args.output, poses)
    for line in criterion_table(design):
        say(line)
    if {"dd1", "dtheta1"} & set(design.removed):
        say(
            "dd1 and dtheta1 act exactly like a base shift along and a turn about z0, so no TCP "
            "pose can identify them: measure a few points on the mounting plane too (BP_01.. in "
            "the measurements, see simulate --base-plane) for dd1, and fiducials with known base "
            "coordinates (assess --fiducials) for dtheta1"
        )
    say(
        f"{'point':5s} {'x_mm':>9s} {'y_mm':>9s} {'z_mm':>9s} {'roll':>8s} {'pitch':>8s} {'yaw':>8s}  "
        + " ".join(f"{f'q{j + 1}_deg':>9s}" for j in range(model.n_joints))
    )
    for i, name in enumerate(poses.points):
        p = poses.p_base[i] * 1e3
        r = np.rad2deg(poses.rpy[i])
        say(
            f"{name:5s} {p[0]:9.2f} {p[1]:9.2f} {p[2]:9.2f} {r[0]:8.2f} {r[1]:8.2f} {r[2]:8.2f}  "
            + " ".join(f"{v:9.3f}" for v in np.rad2deg(poses.q[i]))
        )
    if getattr(args, "output", None):
        say(f"wrote {args.output}")
    return 0


def cli_density(model: RobotModel, args: argparse.Namespace, say: Callable[[str], None]) -> int:
    """``robacc plan --design density``: cover a work region for the residual model (docs/design.md).

    Uses ``args.region_box_mm`` (``"xmin,xmax,ymin,ymax,zmin,zmax"``) or ``args.targets`` (a Poses
    CSV), ``args.coverage``, ``args.residual_model`` / ``args.length_scales``, ``args.rpy_deg``,
    ``args.region_step_mm``, ``args.branch``, ``args.time_per_pose_s``, ``args.seed`` and
    ``args.output``. Points are named ``C0001..``.
    """
    import numpy as np

    from robacc.errors import EstimationError
    from robacc.estimation import density

    box = getattr(args, "region_box_mm", None)
    targets = getattr(args, "targets", None)
    if (box is None) == (targets is None):
        raise EstimationError(
            "--design density needs a work region: --region-box-mm or --targets (one of them)"
        )
    _check_density_outputs(args)
    metric = _metric(args, model.n_joints)
    radius = density.DEFAULT_COVERAGE if args.coverage is None else float(args.coverage)
    rng = np.random.default_rng(np.random.SeedSequence(int(getattr(args, "seed", 0) or 0)))
    if box is not None:
        lo, hi = _parse_box(box)
        rpy_deg = (180.0, 0.0, 0.0) if args.rpy_deg is None else tuple(args.rpy_deg)
        step = None if args.region_step_mm is None else args.region_step_mm * 1e-3
        design = density.design_for_box(
            model, lo, hi, rpy=np.deg2rad(rpy_deg), step=step, radius=radius, metric=metric,
            branch=args.branch, rng=rng,
        )  # fmt: skip
        assert design.step is not None
        where = (
            f"the TCP box x {lo[0] * 1e3:.1f}..{hi[0] * 1e3:.1f}, y {lo[1] * 1e3:.1f}.."
            f"{hi[1] * 1e3:.1f}, z {lo[2] * 1e3:.1f}..{hi[2] * 1e3:.1f} mm, tool RPY "
            f"{', '.join(f'{v:g}' for v in rpy_deg)} deg, grid step {design.step * 1e3:.1f} mm"
        )
    else:
        from robacc.io import read_poses

        poses = read_poses(targets, n_joints=model.n_joints)
        design = density.design_for_targets(
            model, poses, radius=radius, metric=metric, branch=args.branch, rng=rng
        )
        where = f"the targets of {targets}" + (
            " (their joints)" if poses.q is not None else " (IK)"
        )
    # written before anything is printed, so that a closed pipe (| head) cannot cost the files
    written = _write_density(args, design)
    for line in density_summary(model.name, where, design, args.time_per_pose_s):
        say(line)
    for line in written:
        say(line)
    return 0


def _write_density(args: argparse.Namespace, design: Any) -> list[str]:
    """The Poses CSV (with ``covers``) and, with ``--program``, a robot program that visits the
    poses once in their order by joint moves (one branch); every output is checked before the
    first is written. Returns the ``wrote ...`` lines."""

    written: list[str] = []
    options: dict[str, Any] = {}
    dialect = getattr(args, "program", None)
    if dialect:
        from robacc.io import programs
        from robacc.io.atomic import check_distinct, check_output_dir, check_output_file

        name = {"rapid": "module"}.get(dialect, "name")
        options = {
            name: "DensityCalibration" if dialect == "rapid" else "density_calibration",
            "cycles": 1,
            "sequence": design.poses.points,
            "motion": "axis",
            "title": f"robacc plan --design density: {design.n_poses} calibration poses",
        }
        make: Any = {
            "krl": programs.krl_program,
            "rapid": programs.rapid_program,
            "urscript": programs.urscript_program,
        }[dialect]
        out_dir = _program_dir(args)
        check_output_dir(out_dir)
        files = [out_dir / f for f in make(design.poses, **options)]
        outs: dict[str, str | Path | None] = {"-o": args.output}
        outs.update({f"--program {p.name}": p for p in files})
        check_distinct(outs, {"--robot": args.robot, "--targets": args.targets})
        for p in files:
            check_output_file(p)
    if getattr(args, "output", None):
        from robacc.io import write_poses

        write_poses(args.output, design.poses, extra_columns={"covers": design.covers})
        written.append(f"wrote {args.output}")
    if dialect:
        from robacc.io.programs import write_program

        out = write_program(design.poses, _program_dir(args), dialect=dialect, **options)
        written += [f"wrote {p}" for p in out]
    return written


def _program_dir(args: argparse.Namespace) -> Path:
    """``--program-dir``, else the directory of ``-o``, else the working directory (as ``plan``)."""
    from pathlib import Path

    return Path(args.program_dir or (Path(args.output).parent if args.output else "."))


def _check_density_outputs(args: argparse.Namespace) -> None:
    """The output is checked before any work: writable, and not one of the inputs."""
    if not getattr(args, "output", None):
        return
    from pathlib import Path

    from robacc.io.atomic import check_distinct, check_output_file

    check_distinct(
        {"-o": args.output},
        {"--robot": args.robot, "--targets": args.targets, "--residual-model": args.residual_model},
    )
    check_output_file(Path(args.output))


def _parse_floats(text: str, n: int, option: str, unit: str) -> list[float]:
    import math

    from robacc.errors import EstimationError

    parts = [t.strip() for t in str(text).split(",")]
    try:
        values = [float(t) for t in parts]
    except ValueError:
        raise EstimationError(
            f"{option}: expected {n} comma-separated numbers, got {text!r}"
        ) from None
    if len(values) != n or not all(math.isfinite(v) for v in values):
        raise EstimationError(
            f"{option}: expected {n} finite comma-separated numbers [{unit}], got {text!r}"
        )
    return values


def _parse_box(given: str | list[str]) -> tuple[list[float], list[float]]:
    """``xmin,xmax,ymin,ymax,zmin,zmax`` [mm] (one string, or tokens to join by commas) -> lower
    and upper corner [m]."""
    from robacc.errors import EstimationError

    text = given if isinstance(given, str) else ",".join(t.strip(",") for t in given)
    v = _parse_floats(text, 6, "--region-box-mm", "mm")
    lo, hi = [v[0] * 1e-3, v[2] * 1e-3, v[4] * 1e-3], [v[1] * 1e-3, v[3] * 1e-3, v[5] * 1e-3]
    if any(b < a for a, b in zip(lo, hi, strict=True)) or max(abs(x) for x in v) > 1e5:
        raise EstimationError(
            f"--region-box-mm: expected xmin,xmax,ymin,ymax,zmin,zmax with min <= max (within "
            f"100 m), got {text!r}"
        )
    return lo, hi


def _metric(args: argparse.Namespace, n_joints: int) -> CoverageMetric:
    """The coverage metric: ``--length-scales``, else ``--residual-model``'s, else the default."""
    from pathlib import Path

    from robacc.errors import EstimationError
    from robacc.estimation.density import CoverageMetric, metric_from_residual_model

    ls, rm = getattr(args, "length_scales", None), getattr(args, "residual_model", None)
    if ls is not None and rm is not None:
        raise EstimationError("--length-scales and --residual-model: give one of them")
    if ls is not None:
        n = len(str(ls).split(","))
        if n > n_joints:
            raise EstimationError(f"--length-scales: expected at most {n_joints} values, got {n}")
        ell = _parse_floats(ls, n, "--length-scales", "feature units")
        return CoverageMetric(
            joints=tuple(range(n)), length_scales=tuple(ell), source="--length-scales"
        )
    if rm is None:
        return CoverageMetric()
    path = Path(rm) / "residual_model.npz" if Path(rm).is_dir() else Path(rm)
    model = _load_residual_model(path)
    return metric_from_residual_model(
        model, source=f"{path} (per joint the shortest of its kernels)"
    )


def _load_residual_model(path: object) -> ResidualModel:
    """A ``residual_model.npz`` (``calibrate --residual kernel``), or a DataFileError naming it."""
    import zipfile
    from pathlib import Path

    import numpy as np

    from robacc.errors import DataFileError
    from robacc.estimation.residual_model import ResidualModel

    p = Path(str(path))
    if not p.is_file():
        raise DataFileError("no such residual-model file", path=str(p))
    try:
        with np.load(p, allow_pickle=False) as arrays:
            return ResidualModel.from_arrays(arrays)
    except (OSError, ValueError, KeyError, zipfile.BadZipFile) as exc:
        raise DataFileError(
            f"not a residual model written by calibrate --residual kernel ({exc})", path=str(p)
        ) from None


def density_summary(
    robot: str, where: str, design: object, time_per_pose_s: float | None
) -> list[str]:
    """The lines ``plan --design density`` prints: region, metric, poses, coverage, time."""
    import numpy as np

    d: Any = design
    ell = ", ".join(f"{v:.3g}" for v in d.metric.length_scales)
    joints = ",".join(f"q{j + 1}" for j in d.metric.joints)
    reach = f"{d.samples_q.shape[0]} reachable " + (
        "(one IK solution followed by continuity)" if d.branch == "-" else f"in branch {d.branch}"
    )
    lines = [
        f"{robot}: density design over {where}: {d.n_region} samples, {reach}",
        f"metric: sin/cos of {joints} over length scales {ell} ({d.metric.source})",
        f"coverage distance {d.radius:g}: {d.n_poses} calibration poses ({d.method}); every "
        f"{'sample' if d.step is not None else 'target'} within {d.radius:g} of one (max "
        f"{d.max_distance:.3f}, 95th percentile {d.p95_distance:.3f}, median "
        f"{float(np.median(d.distance)):.3f})",
    ]
    if d.unreachable.size:
        lines.append(
            f"warning: {d.unreachable.size} of {d.n_region} region samples have no IK solution in "
            f"branch {d.branch} inside the joint limits: not covered"
        )
    if d.check_distance is not None and d.check_distance.size:
        c = d.check_distance
        lines.append(
            f"between the grid samples ({c.size} random points of the box): max {c.max():.3f}, "
            f"95th percentile {np.percentile(c, 95):.3f}, within {d.radius:g}: "
            f"{100 * np.mean(c <= d.radius):.1f} %"
        )
    if time_per_pose_s is not None:
        t = d.n_poses * time_per_pose_s
        lines.append(
            f"measurement time at {time_per_pose_s:g} s per pose: {t:.0f} s ({t / 3600:.1f} h)"
        )
    return lines

"""``robacc plan``: the ISO 9283 test poses (or D-optimal or density calibration poses) and robot
programs."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from robacc.cli._common import count, number, path, say

MAX_DESIGN = 100_000
"""Most poses ``--design`` picks."""
MAX_CANDIDATES = 1_000_000
"""Most candidate poses of ``--design`` (each costs a Jacobian)."""


def register(sub: Any) -> None:
    """Add the command's parser to ``sub`` (argparse subparsers)."""
    s = sub.add_parser("plan", help="ISO 9283 cube and test poses with joint values")
    s.add_argument("--robot", required=True, help="built-in model name or model file (TOML)")
    s.add_argument("--points", type=int, choices=(5, 9), default=5, help="P1-P5 or P1-P9")
    s.add_argument("-o", "--output", type=path, help="write the Poses CSV here")
    s.add_argument(
        "--table-z-mm",
        type=number(-1e5, 1e5, "a height in mm"),
        default=0.0,
        help="table height (default 0)",
    )
    s.add_argument(
        "--max-diagonal-mm",
        type=number(0.0, 1e5, "a length in mm"),
        default=900.0,
        help="instrument range (default 900)",
    )
    s.add_argument(
        "--centre-mm", type=float, nargs=3, metavar=("X", "Y", "Z"),
        help="centre of your own ISO cube (base frame; with --edge-mm)",
    )  # fmt: skip
    s.add_argument("--edge-mm", type=float, help="edge of your own ISO cube")
    s.add_argument(
        "--rpy-deg", type=float, nargs=3, metavar=("R", "P", "Y"),
        help="tool orientation for all points (default: the paper's, or tool down for other arms)",
    )  # fmt: skip
    s.add_argument(
        "--program", choices=("krl", "rapid", "urscript"), help="also write a robot program"
    )
    s.add_argument("--program-dir", type=path, help="directory for the program files")
    s.add_argument(
        "--cpa",
        action="store_true",
        help="add the circle-point-analysis motions of joints 1 and 2 (J1_*, J2_*)",
    )
    s.add_argument(
        "--design",
        type=_design_kind,
        default=0,
        metavar="N|density",
        help="instead of the ISO points, pick N D-optimal poses for calibration, or 'density': "
        "cover a work region (--region-box-mm or --targets) densely enough for the residual model",
    )
    s.add_argument(
        "--candidates",
        type=count(1, MAX_CANDIDATES, "a number of candidate poses"),
        default=2000,
        help=f"candidate poses for --design (at most {MAX_CANDIDATES})",
    )
    s.add_argument(
        "--seed",
        type=count(0, 2**63 - 1),
        default=0,
        help="seed of the candidate poses for --design",
    )
    _register_density(s)
    s.set_defaults(func=run)


def _design_kind(text: str) -> int | str:
    """``--design``: a number of D-optimal poses, or ``density``."""
    if text.strip().lower() == "density":
        return "density"
    return count(0, MAX_DESIGN, "a number of poses or 'density'")(text)


def _register_density(s: Any) -> None:
    """The options of ``--design density`` (docs/design.md)."""
    g = s.add_argument_group("--design density (docs/design.md)")
    g.add_argument(
        "--region-box-mm",
        nargs="+",
        metavar="XMIN,XMAX,YMIN,YMAX,ZMIN,ZMAX",
        help="work region: a TCP box in the base frame [mm], held at --rpy-deg (default tool "
        "down); six numbers, by commas or spaces",
    )
    g.add_argument(
        "--targets", type=path, help="work region: a Poses CSV of targets (joints used if given)"
    )
    g.add_argument(
        "--coverage",
        type=number(1e-3, 1e3, "a scaled distance"),
        help="coverage distance in the residual model's scaled joint-feature metric (default 0.5)",
    )
    g.add_argument(
        "--residual-model",
        type=path,
        metavar="FILE|CALDIR",
        help="length scales from a fitted residual_model.npz (calibrate --residual kernel)",
    )
    g.add_argument(
        "--length-scales",
        metavar="L1,...,L5",
        help="length scales of q1..q5 [feature units] (default 0.07,0.06,0.13,0.13,1)",
    )
    g.add_argument(
        "--region-step-mm",
        type=number(0.1, 1e4, "a grid step in mm"),
        help="grid step of the box (default: from the metric, at most 60 000 samples)",
    )
    g.add_argument("--branch", help="IK branch, e.g. front/up/flip (default: front/up)")
    g.add_argument(
        "--time-per-pose-s",
        type=number(0.0, 1e5, "a time in s"),
        help="measurement time per pose, for the time estimate",
    )


def run(args: argparse.Namespace) -> int:
    from robacc.io.model_file import load_model

    model = load_model(args.robot)
    if args.design == "density":
        from robacc.cli.design import cli_density

        return int(cli_density(model, args, say))
    _no_density_options(args)
    if args.design:
        from robacc.cli.design import cli_design

        return int(cli_design(model, args, say))
    plan, poses = _plan_poses(model, args)
    # Every output checked before the first is written: a bad --program-dir must not leave the
    # poses file behind, and no output may replace another or an input.
    _check_outputs(args, poses)
    # Files first: a closed stdout pipe (| head) must not cost the user the output.
    written = _write_outputs(args, poses)
    _say_plan(model, plan, poses)
    for line in written:
        say(line)
    return 0


def _no_density_options(args: argparse.Namespace) -> None:
    """The options of ``--design density`` are refused elsewhere (they would be ignored)."""
    given = [
        f"--{name.replace('_', '-')}"
        for name in DENSITY_OPTIONS
        if getattr(args, name, None) is not None
    ]
    if given:
        from robacc.errors import EstimationError

        raise EstimationError(f"{', '.join(given)}: only with --design density")


DENSITY_OPTIONS = (
    "region_box_mm",
    "targets",
    "coverage",
    "residual_model",
    "length_scales",
    "region_step_mm",
    "branch",
    "time_per_pose_s",
)
"""The ``args`` names of the ``--design density`` options."""


def _plan_poses(model: Any, args: argparse.Namespace) -> tuple[Any, Any]:
    """The ISO plan of ``args`` and its poses (with the CPA motions when ``--cpa``)."""
    import numpy as np

    from robacc.iso9283.planning import plan_iso_test

    if (args.centre_mm is None) != (args.edge_mm is None):
        from robacc.errors import EstimationError

        raise EstimationError("--centre-mm and --edge-mm go together")
    plan = plan_iso_test(
        model,
        n_points=args.points,
        table_z=args.table_z_mm * 1e-3,
        max_diagonal=args.max_diagonal_mm * 1e-3,
        rpy=None if args.rpy_deg is None else np.deg2rad(args.rpy_deg),
        centre=None if args.centre_mm is None else np.asarray(args.centre_mm) * 1e-3,
        edge=None if args.edge_mm is None else args.edge_mm * 1e-3,
    )
    poses = plan.poses
    if args.cpa:
        from robacc.estimation.cpa import merge_pose_sets, plan_cpa

        poses = merge_pose_sets(poses, plan_cpa(model, table_z=args.table_z_mm * 1e-3))
    return plan, poses


def _program_dir(args: argparse.Namespace) -> Path:
    """``--program-dir``, else the directory of ``-o``, else the working directory."""
    return Path(args.program_dir or (Path(args.output).parent if args.output else "."))


def _check_outputs(args: argparse.Namespace, poses: Any) -> None:
    """Check every output (poses file, program files) before any is written."""
    program_files: list[Path] = []
    if args.program:
        from robacc.io import programs
        from robacc.io.atomic import check_output_dir

        make: Any = {
            "krl": programs.krl_program,
            "rapid": programs.rapid_program,
            "urscript": programs.urscript_program,
        }[args.program]
        out_dir = _program_dir(args)
        check_output_dir(out_dir)
        program_files = [out_dir / name for name in make(poses)]
    if args.output or program_files:
        from robacc.io.atomic import check_distinct, check_output_file

        outputs: dict[str, str | Path | None] = {"-o": args.output}
        outputs.update({f"--program {p.name}": p for p in program_files})
        check_distinct(outputs, {"--robot": args.robot})
        for p in [*([Path(args.output)] if args.output else []), *program_files]:
            check_output_file(p)


def _write_outputs(args: argparse.Namespace, poses: Any) -> list[str]:
    """Write the poses file and the programs; returns the ``wrote ...`` lines to say."""
    written = []
    if args.output:
        from robacc.io import write_poses

        write_poses(Path(args.output), poses)
        written.append(f"wrote {args.output}")
    if args.program:
        from robacc.io.programs import write_program

        out_dir = _program_dir(args)
        written += [f"wrote {p}" for p in write_program(poses, out_dir, dialect=args.program)]
    return written


def _say_plan(model: Any, plan: Any, poses: Any) -> None:
    """Say the cube, the pose table (mm, deg, branch) and any singularity warning."""
    import numpy as np

    cube = plan.cube
    if plan.construction == "generic":
        c = cube.vertices.mean(axis=0) * 1e3
        say(
            f"{model.name}: ISO 9283 TCP cube edge {2 * cube.l * 1e3:.1f} mm, diagonal "
            f"{cube.diagonal * 1e3:.1f} mm, centre ({c[0]:.1f}, {c[1]:.1f}, {c[2]:.1f}) mm "
            f"({cube.binding}); numeric IK, one branch {poses.branch[0] if poses.branch else '-'} continued from P1"
        )
        if plan.note:
            say(f"note: {plan.note}")
    else:
        say(
            f"{model.name}: ISO 9283 cube edge {2 * cube.l * 1e3:.1f} mm, diagonal "
            f"{cube.diagonal * 1e3:.1f} mm, l_x = {cube.l_x * 1e3:.0f} mm (stopped by {cube.binding})"
        )
    assert poses.q is not None and poses.branch is not None
    header = f"{'point':5s} {'x_mm':>9s} {'y_mm':>9s} {'z_mm':>9s}  " + " ".join(
        f"{f'q{j + 1}_deg':>9s}" for j in range(model.n_joints)
    )
    say(header)
    for i, name in enumerate(poses.points):
        p = poses.p_base[i] * 1e3
        q = np.rad2deg(poses.q[i])
        say(
            f"{name:5s} {p[0]:9.2f} {p[1]:9.2f} {p[2]:9.2f}  "
            + " ".join(f"{v:9.3f}" for v in q)
            + f"  {poses.branch[i]}"
        )
    if plan.near_singular and plan.construction == "generic":
        say(
            "warning: near a singularity (sigma_min/sigma_max of the scaled Jacobian < 0.05): "
            + ", ".join(plan.near_singular)
        )
    elif plan.near_singular:
        say(
            f"warning: near the wrist singularity (|sin q5| < 0.1): {', '.join(plan.near_singular)}"
        )

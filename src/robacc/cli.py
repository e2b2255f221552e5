"""The ``robacc`` command line: a thin layer over the library.

Exit codes: 0 success, 2 bad input (one line on stderr, no traceback), 1 internal error. Heavy
modules (scipy.optimize, matplotlib) are imported inside the commands that need them, so that
``robacc --help`` answers at once.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NoReturn

from robacc.errors import RobaccError


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (exit 2) instead of usage dumps."""

    def error(self, message: str) -> NoReturn:
        sys.stderr.write(f"robacc: error: {message} (see {self.prog} --help)\n")
        raise SystemExit(2)


def _say(text: str = "") -> None:
    """Print a line; if the reader has gone (``robacc ... | head``), carry on silently.

    The command still finishes and writes its files: stdout is pointed at /dev/null once the pipe
    is closed, as the Python docs recommend for SIGPIPE.
    """
    try:
        sys.stdout.write(text + "\n")
    except BrokenPipeError:
        _silence_stdout()


def _silence_stdout() -> None:
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, sys.stdout.fileno())


# ----------------------------------------------------------------------------------------------
# commands


def cmd_robots(args: argparse.Namespace) -> int:
    from robacc.model import builtin_robots, load_model

    for name in builtin_robots():
        m = load_model(name)
        _say(f"{name:24s} {m.name} ({m.n_joints} joints, {m.convention.upper()})")
    return 0


def cmd_plan(args: argparse.Namespace) -> int:
    import numpy as np

    from robacc.model import load_model

    model = load_model(args.robot)
    if args.design:
        from robacc.design import cli_design

        return int(cli_design(model, args, _say))
    from robacc.planning import plan_iso_test

    plan = plan_iso_test(
        model,
        n_points=args.points,
        table_z=args.table_z_mm * 1e-3,
        max_diagonal=args.max_diagonal_mm * 1e-3,
    )
    poses = plan.poses
    if args.cpa:
        from robacc.cpa import merge_pose_sets, plan_cpa

        poses = merge_pose_sets(poses, plan_cpa(model, table_z=args.table_z_mm * 1e-3))
    # Files first: a closed stdout pipe (| head) must not cost the user the output.
    written = []
    if args.output:
        from robacc.io import write_poses

        write_poses(Path(args.output), poses)
        written.append(f"wrote {args.output}")
    if args.program:
        from robacc.programs import write_program

        out_dir = Path(args.program_dir or (Path(args.output).parent if args.output else "."))
        written += [f"wrote {p}" for p in write_program(poses, out_dir, dialect=args.program)]
    cube = plan.cube
    _say(
        f"{model.name}: ISO 9283 cube edge {2 * cube.l * 1e3:.1f} mm, diagonal "
        f"{cube.diagonal * 1e3:.1f} mm, l_x = {cube.l_x * 1e3:.0f} mm (stopped by {cube.binding})"
    )
    assert poses.q is not None and poses.branch is not None
    header = f"{'point':5s} {'x_mm':>9s} {'y_mm':>9s} {'z_mm':>9s}  " + " ".join(
        f"{f'q{j + 1}_deg':>9s}" for j in range(model.n_joints)
    )
    _say(header)
    for i, name in enumerate(poses.points):
        p = poses.p_base[i] * 1e3
        q = np.rad2deg(poses.q[i])
        _say(
            f"{name:5s} {p[0]:9.2f} {p[1]:9.2f} {p[2]:9.2f}  "
            + " ".join(f"{v:9.3f}" for v in q)
            + f"  {poses.branch[i]}"
        )
    if plan.near_singular:
        _say(
            f"warning: near the wrist singularity (|sin q5| < 0.1): {', '.join(plan.near_singular)}"
        )
    for line in written:
        _say(line)
    return 0


def cmd_paper(args: argparse.Namespace) -> int:
    import json

    from robacc.atomic import check_output_dir, write_text_atomic
    from robacc.paper import comparison_text, run_paper_study

    out = Path(args.output) if args.output else None
    if out is not None:
        check_output_dir(out)
    study = run_paper_study(seed=args.seed, deviations=args.deviations, mode=args.mode)
    _say(comparison_text(study))
    if out is not None:
        doc = study.to_json(timings=not args.no_timings)
        write_text_atomic(out / "paper.json", json.dumps(doc, indent=2) + "\n")
        _say(f"\nwrote {out / 'paper.json'}")
        if not args.no_figures:
            from robacc.plots import paper_figures

            for path in paper_figures(study, out):
                _say(f"wrote {path}")
    return 0


def cmd_simulate(args: argparse.Namespace) -> int:
    import json

    import numpy as np

    from robacc import simulation as sim
    from robacc.atomic import write_text_atomic
    from robacc.datasets import Measurements
    from robacc.io import read_poses, write_measurements
    from robacc.kinematics import tcp_position
    from robacc.model import apply_deviations, load_deviations, load_model

    model = load_model(args.robot)
    from robacc.atomic import check_output_file

    check_output_file(Path(args.output))
    if args.truth:
        check_output_file(Path(args.truth))
    poses = read_poses(Path(args.poses), n_joints=model.n_joints, limits=model.joint_limits)
    if poses.q is None:
        raise RobaccError(
            f"{args.poses}: the poses need joint columns q1_deg..q{model.n_joints}_deg"
        )
    dev = load_deviations(args.errors, n_rows=model.n_joints + 1)
    actual = apply_deviations(model, dev)
    p_actual = tcp_position(actual, poses.q)
    T = sim.paper_instrument_pose(orthonormalize=args.orthonormalize)
    noise: Any
    if args.noise == "paper":
        noise = sim.PaperNoise()
    elif args.noise == "isotropic":
        noise = sim.IsotropicNoise(sigma=args.sigma_mm * 1e-3)
    elif args.noise == "tracker":
        noise = sim.LaserTrackerNoise()
    else:
        noise = None
    if args.base_plane < 0:
        raise RobaccError(f"expected --base-plane N >= 0, got {args.base_plane}")
    rng = np.random.default_rng(args.seed)
    meas, truth = sim.simulate_campaign(
        p_actual_base=p_actual,
        T_base_tracker=T,
        noise=noise,
        cycles=args.cycles,
        rng=rng,
        point_names=poses.points,
    )
    extra = ""
    if args.base_plane:
        from robacc.base_reference import simulate_plane_shots

        # after the poses' draws, so that the poses' shots do not depend on --base-plane
        plane, _ = simulate_plane_shots(
            args.base_plane, T_base_tracker=T, noise=noise, cycles=args.cycles, rng=rng
        )
        meas = Measurements(
            point=meas.point + plane.point,
            cycle=np.concatenate([meas.cycle, plane.cycle]),
            p_tracker=np.vstack([meas.p_tracker, plane.p_tracker]),
            source=meas.source,
        )
        extra = f", {args.base_plane} mounting-plane points"
    write_measurements(Path(args.output), meas)
    _say(
        f"wrote {args.output} ({len(meas)} shots, {len(poses)} poses x {args.cycles} cycles{extra})"
    )
    if args.truth:
        doc = sim.truth_to_dict(truth)
        doc["deviations"] = dev.name
        write_text_atomic(Path(args.truth), json.dumps(doc, indent=2) + "\n")
        _say(f"wrote {args.truth}")
    return 0


def cmd_calibrate(args: argparse.Namespace) -> int:
    from robacc.calibration import cli_calibrate

    return int(cli_calibrate(args, _say))


def cmd_study(args: argparse.Namespace) -> int:
    from robacc.study import cli_study

    return int(cli_study(args, _say))


def cmd_identify(args: argparse.Namespace) -> int:
    from robacc.identifiability import cli_identifiability

    return int(cli_identifiability(args, _say))


def cmd_assess(args: argparse.Namespace) -> int:
    from robacc.assess import run_assess

    args.method_given = args.method is not None
    if args.method is None:
        # with --calibration only the base is fitted: registration is the one method there
        args.method = "registration" if getattr(args, "calibration", None) else "joint"
    return run_assess(args, _say)


# ----------------------------------------------------------------------------------------------
# parser


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(
        prog="robacc",
        description=(
            "Robot positioning accuracy the ISO 9283 way: plan test poses, simulate or read tracker "
            "measurements, register the base frame, identify the kinematic errors, report AP and RP."
        ),
    )
    p.add_argument("--version", action="version", version=_version())
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)

    s = sub.add_parser("robots", help="list the built-in robot models")
    s.set_defaults(func=cmd_robots)

    s = sub.add_parser("plan", help="ISO 9283 cube and test poses with joint values")
    s.add_argument("--robot", required=True, help="built-in model name or model file (TOML)")
    s.add_argument("--points", type=int, choices=(5, 9), default=5, help="P1-P5 or P1-P9")
    s.add_argument("-o", "--output", help="write the Poses CSV here")
    s.add_argument("--table-z-mm", type=float, default=0.0, help="table height (default 0)")
    s.add_argument(
        "--max-diagonal-mm", type=float, default=900.0, help="instrument range (default 900)"
    )
    s.add_argument("--program", choices=("krl", "rapid"), help="also write a robot program")
    s.add_argument("--program-dir", help="directory for the program files")
    s.add_argument(
        "--cpa",
        action="store_true",
        help="add the circle-point-analysis motions of joints 1 and 2 (J1_*, J2_*)",
    )
    s.add_argument(
        "--design",
        type=int,
        default=0,
        metavar="N",
        help="instead of the ISO points, pick N D-optimal poses for calibration",
    )
    s.add_argument("--candidates", type=int, default=2000, help="candidate poses for --design")
    s.add_argument("--seed", type=int, default=0, help="seed of the candidate poses for --design")
    s.set_defaults(func=cmd_plan)

    s = sub.add_parser("paper", help="reproduce Lisowski (2025) end to end, with its tables")
    s.add_argument("-o", "--output", metavar="DIR", help="write paper.json and figures here")
    s.add_argument("--seed", type=int, default=0, help="seed of the simulated noise (default 0)")
    s.add_argument("--deviations", default="paper-tab-3-3-corrected", help="deviation set")
    s.add_argument("--mode", choices=("faithful", "exact"), default="faithful")
    s.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    s.add_argument("--no-timings", action="store_true", help="leave run times out of paper.json")
    s.set_defaults(func=cmd_paper)

    s = sub.add_parser("simulate", help="simulate a tracker campaign on planned poses")
    s.add_argument("--robot", required=True)
    s.add_argument("--poses", required=True, help="Poses CSV (from robacc plan)")
    s.add_argument(
        "--errors", default="paper-tab-3-3-corrected", help="deviations file or built-in name"
    )
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--cycles", type=int, default=30)
    s.add_argument("--noise", choices=("paper", "isotropic", "tracker", "none"), default="paper")
    s.add_argument("--sigma-mm", type=float, default=0.01, help="isotropic noise sigma")
    s.add_argument(
        "--orthonormalize",
        action="store_true",
        help="use the nearest rotation of the paper's (3.7) instead of the printed matrix",
    )
    s.add_argument(
        "--base-plane",
        type=int,
        default=0,
        metavar="N",
        help="also measure N points BP_* on the mounting plane (z = 0), for assess",
    )
    s.add_argument("--truth", help="also write the truth (actual positions, parameters) as JSON")
    s.add_argument("-o", "--output", required=True, help="Measurements CSV to write")
    s.set_defaults(func=cmd_simulate)

    s = sub.add_parser("assess", help="register, estimate and report positioning errors")
    s.add_argument(
        "--robot",
        help="built-in model name or model file (TOML); optional with --calibration, which "
        "brings its own (given, it must be DIR/model.toml or a model of the same name)",
    )
    s.add_argument(
        "--calibration",
        metavar="DIR",
        help="assess with the full calibrated predictor of `robacc calibrate -o DIR` (model.toml "
        "plus the joint terms and mounting tilt of calibration.json); --method registration only",
    )
    s.add_argument("--poses", help="Poses CSV (commanded poses with joints)")
    s.add_argument("--measurements", help="Measurements CSV (tracker shots)")
    s.add_argument("--ipa", metavar="DIR", help="assess an IPA cube series instead (Series_D)")
    s.add_argument("--series", default="D", help="IPA series letter (default D)")
    s.add_argument(
        "--method",
        choices=("paper", "joint", "registration", "cpa", "full"),
        default=None,
        help="joint (default), registration (base only; default for --ipa and --calibration) "
        "or paper",
    )
    s.add_argument("--iterations", type=int, default=1000, help="for --method paper")
    s.add_argument(
        "--fiducials",
        metavar="CSV",
        help="base coordinates of fiducials measured in --measurements (point,x_mm,y_mm,z_mm)",
    )
    s.add_argument(
        "--plane-z-mm",
        type=float,
        default=0.0,
        help="height of the mounting plane (shots BP_*) in the base frame (default 0)",
    )
    s.add_argument("--no-html", action="store_true", help="skip report.html (needs matplotlib)")
    s.add_argument("-o", "--output", required=True, metavar="DIR")
    s.set_defaults(func=cmd_assess)

    s = sub.add_parser(
        "calibrate", help="identify DH parameters, probe and base; validate held out"
    )
    s.add_argument("--robot", required=True)
    s.add_argument(
        "--data",
        action="append",
        metavar="FILE",
        help="Measurements CSV with joint columns, one per tracker set-up (repeatable)",
    )
    s.add_argument("--ipa", metavar="DIR", help="the IPA data set folder")
    s.add_argument(
        "--train",
        help="training series: IPA letters (A,B,C) or --data file stems (default: the rest)",
    )
    s.add_argument(
        "--test",
        help="held-out series, e.g. D; with one --data file and no --test every 5th pose is held out",
    )
    s.add_argument(
        "--compliance",
        action="store_true",
        help="gravity compliance of joints 2, 3 and the tilt of the mounting",
    )
    s.add_argument(
        "--no-base-tilt",
        dest="base_tilt",
        action="store_false",
        help="with --compliance: leave out the mounting tilt under the arm's gravity moment",
    )
    s.add_argument(
        "--orientation-scale",
        type=float,
        default=0.0,
        metavar="M",
        help="also fit the T-Mac orientations, weighted M [m/rad] against positions "
        "(0.3 = their noise ratio); 0 = positions only (default)",
    )
    s.add_argument(
        "--harmonics",
        metavar="J,...",
        help="also a first-harmonic angle error (a sin q + b cos q) of these joints, e.g. 1",
    )
    s.add_argument("-o", "--output", required=True, metavar="DIR")
    s.set_defaults(func=cmd_calibrate)

    s = sub.add_parser("study", help="Monte-Carlo study over random error draws and set-ups")
    s.add_argument("--trials", type=int, default=1000, help="number of simulated campaigns")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--points", default="5,9", help="ISO point sets, e.g. 5,9")
    s.add_argument("--methods", default="joint", help="joint and/or rigid (registration only)")
    s.add_argument("--json", help="write the statistics as JSON here")
    s.add_argument("--progress", action="store_true", help="progress bar on stderr")
    s.add_argument("--no-timings", action="store_true", help="leave the run time out of --json")
    s.set_defaults(func=cmd_study)

    s = sub.add_parser(
        "identify", help="which parameters a pose set can identify, and what aliases into what"
    )
    s.add_argument("--robot", required=True)
    s.add_argument("--poses", required=True, help="Poses CSV with joint columns")
    s.add_argument(
        "--parameters", default="all", help="all (default), offsets, or a list like dtheta2,da3"
    )
    s.add_argument("--base", choices=("rigid", "affine"), default="rigid")
    s.add_argument(
        "--deviations",
        help="also show the bias that these deviations (built-in name or file) cause in the "
        "estimates of the parameters that are fitted",
    )
    s.add_argument(
        "--base-plane",
        type=int,
        default=0,
        metavar="N",
        help="also measure N points on the mounting plane (an independent base reference)",
    )
    s.add_argument(
        "--fiducials", metavar="CSV", help="also measure these fiducials (point,x_mm,y_mm,z_mm)"
    )
    s.add_argument("-o", "--output", help="write the report as JSON here")
    s.set_defaults(func=cmd_identify)

    return p


def _version() -> str:
    from robacc import __version__

    return f"robacc {__version__}"


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    _terminate_like_interrupt()
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args))
    except RobaccError as exc:
        sys.stderr.write(f"robacc {args.command}: error: {_one_line(str(exc))}\n")
        return 2
    except KeyboardInterrupt:
        sys.stderr.write(f"robacc {args.command}: interrupted\n")
        return 130
    except BrokenPipeError:
        return 0
    except Exception as exc:  # an internal error: one line, traceback on request
        if os.environ.get("ROBACC_DEBUG"):
            raise
        sys.stderr.write(
            f"robacc {args.command}: internal error: {type(exc).__name__}: {_one_line(str(exc))} "
            "(set ROBACC_DEBUG=1 for a traceback)\n"
        )
        return 1


def _terminate_like_interrupt() -> None:
    """SIGTERM unwinds like Ctrl-C, so that atomic writers remove their temporary files."""
    import signal

    def handler(signum: int, frame: object) -> None:
        raise KeyboardInterrupt

    try:
        signal.signal(signal.SIGTERM, handler)
    except ValueError:  # not the main thread (e.g. main() called from a worker thread)
        pass


def _one_line(text: str) -> str:
    return " ".join(text.split())


def run() -> NoReturn:
    code = main()
    try:
        sys.stdout.flush()
    except BrokenPipeError:  # the last buffered lines had no reader: not an error
        _silence_stdout()
    raise SystemExit(code)


if __name__ == "__main__":
    run()

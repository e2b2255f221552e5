"""``robacc export``: the calibrated robot for other tools (URDF, DH table)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from robacc.cli._common import say


def register(sub: Any) -> None:
    """Add the command's parser to ``sub`` (argparse subparsers)."""
    s = sub.add_parser("export", help="the calibrated robot as URDF or a DH table")
    s.add_argument(
        "--calibration", required=True, help="output directory of robacc calibrate (CAL_DIR)"
    )
    s.add_argument("--format", required=True, choices=("urdf", "dh-table"), help="what to write")
    s.add_argument(
        "-o",
        "--output",
        required=True,
        help="output file (dh-table: Markdown if it ends in .md, else CSV)",
    )
    s.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from robacc.io.atomic import write_text_atomic
    from robacc.io.calibration_file import load_calibration
    from robacc.io.urdf_export import urdf_from_model, urdf_not_carried

    predictor = load_calibration(args.calibration)
    model = predictor.model
    out = Path(args.output)
    if args.format == "urdf":
        text = urdf_from_model(model, predictor=predictor)
    else:
        from robacc.io.dh_table import dh_table_csv, dh_table_markdown

        render = dh_table_markdown if out.suffix.lower() == ".md" else dh_table_csv
        text = render(model, predictor=predictor)
    write_text_atomic(out, text)
    say(f"wrote {out}: {model.name} ({args.format}, calibrated geometry and tool of model.toml)")
    if predictor.beta:
        where = "in the joint origins" if args.format == "urdf" else "column beta_deg"
        say(
            "carried: Hayati's parallel-axis beta of rows "
            + ", ".join(str(i) for i in predictor.beta)
            + f" ({where})"
        )
    lost = urdf_not_carried(predictor)
    if lost:
        say(f"not carried by {args.format} (apply on top; calibration.json 'predictor'):")
        for item in lost:
            say(f"  {item}")
    say(
        "note: a position-only calibration does not see the tool's orientation in the flange "
        "frame; the tool row's rotation is the calibration's convention"
    )
    return 0

"""``robacc study``: Monte-Carlo study over error draws."""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    pass

from collections.abc import Callable
from pathlib import Path

from robacc.cli._common import count, path, say
from robacc.errors import EstimationError

MAX_TRIALS = 100_000_000
"""Most trials of one study (the study runs in chunks, so memory does not grow with it)."""


def _progress(make: Callable[..., Callable[[int, int], None]]) -> Callable[[int, int], None]:
    """The progress bar on stderr, silent once stderr is closed or full (the JSON still comes)."""
    import sys

    if sys.stderr is None:
        return lambda done, total: None
    draw = make()
    broken = False

    def show(done: int, total: int) -> None:
        nonlocal broken
        if broken:
            return
        try:
            draw(done, total)
        except (OSError, ValueError):
            broken = True

    return show


def _parse_points(text: object) -> tuple[int, ...]:
    from robacc.studies.monte_carlo import POINT_SETS

    if isinstance(text, int | tuple | list):
        items = [text] if isinstance(text, int) else list(text)
    else:
        items = [s.strip() for s in str(text).split(",") if s.strip()]
    out = []
    for s in items:
        try:
            v = int(s)
        except (TypeError, ValueError):
            raise EstimationError(f"Expected --points like '5,9', got {text!r}") from None
        if v not in POINT_SETS:
            raise EstimationError(f"Expected --points from 5 and 9, got {v}")
        out.append(v)
    if not out:
        raise EstimationError(f"Expected --points like '5,9', got {text!r}")
    return tuple(out)


def cli_study(args: Any, say: Callable[[str], None]) -> int:
    """``robacc study --trials N --seed S [--points 5,9] [--json out.json] [--progress]``.

    ``args`` needs ``trials``, ``seed``, ``points`` (e.g. ``"5,9"``), ``json`` (path or None) and
    ``progress`` (bool); optional ``methods`` (e.g. ``"joint,rigid"``), ``chunk_size`` and
    ``workers``. Beyond 100 000 trials the statistics are streamed (bounded memory; the intervals
    carry their error bounds, see :mod:`robacc.studies.statistics`). Prints
    the pooled summary with ``say``; writes the :func:`study_to_dict` document atomically.
    """
    import numbers

    import numpy as np

    from robacc.io.atomic import check_output_dir, write_text_atomic
    from robacc.studies.monte_carlo import progress_bar, run_study, study_to_dict, summary_text

    seed = getattr(args, "seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, numbers.Integral) or seed < 0:
        raise EstimationError(f"Expected --seed to be an integer >= 0, got {seed!r}")
    methods_arg = getattr(args, "methods", None) or "joint"
    methods = (
        tuple(s.strip() for s in methods_arg.split(",") if s.strip())
        if isinstance(methods_arg, str)
        else tuple(methods_arg)
    )
    json_path = getattr(args, "json", None)
    if json_path is not None:
        from robacc.io.atomic import check_output_file

        check_output_dir(Path(json_path).resolve().parent)
        check_output_file(Path(json_path))
    result = run_study(
        n_trials=getattr(args, "trials", 1000),
        rng=np.random.default_rng(int(seed)),
        methods=methods,
        point_sets=_parse_points(getattr(args, "points", "5,9")),
        chunk_size=getattr(args, "chunk_size", None) or 5000,
        workers=getattr(args, "workers", None),
        progress=_progress(progress_bar) if getattr(args, "progress", False) else None,
    )
    say(summary_text(result))
    if json_path is not None:
        doc = study_to_dict(result)
        if getattr(args, "no_timings", False):
            doc.pop("seconds", None)  # so that seeded runs give byte-identical files
        doc["seed"] = int(seed)
        import json

        write_text_atomic(Path(json_path), json.dumps(doc, indent=2) + "\n")
        say(f"wrote {json_path}")
    return 0


def register(sub: Any) -> None:
    """Add the command's parser to ``sub`` (argparse subparsers)."""
    s = sub.add_parser("study", help="Monte-Carlo study over random error draws and set-ups")
    s.add_argument(
        "--trials",
        type=count(1, MAX_TRIALS, "a number of trials"),
        default=1000,
        help=f"number of simulated campaigns (at most {MAX_TRIALS})",
    )
    s.add_argument(
        "--seed", type=count(0, 2**63 - 1), default=0, help="seed of the error and noise draws"
    )
    s.add_argument("--points", default="5,9", help="ISO point sets, e.g. 5,9")
    s.add_argument("--methods", default="joint", help="joint and/or rigid (registration only)")
    s.add_argument(
        "--workers",
        type=count(1, 1024, "a number of processes"),
        default=None,
        help="processes solving chunks (default: every core from 20000 trials on); "
        "the results do not depend on it",
    )
    s.add_argument("--json", type=path, help="write the statistics as JSON here")
    s.add_argument("--progress", action="store_true", help="progress bar on stderr")
    s.add_argument("--no-timings", action="store_true", help="leave the run time out of --json")
    s.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from robacc.cli.study import cli_study

    return int(cli_study(args, say))

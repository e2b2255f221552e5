"""Scaling of ``run_study`` in the number of trials: wall and CPU time, peak memory, machine load.

    .venv/bin/python benchmarks/scale_study.py 10000 100000 1000000 --points 9 --workers 2
    .venv/bin/python benchmarks/scale_study.py --check 100000 --points 9

Each size runs in a fresh interpreter (one BLAS thread, as the library runs) so that its peak
memory is its own. CPU time is the main process's plus its workers' (``os.times`` of the reaped
children); peak memory is the main process's ``VmHWM`` and the largest worker's ``ru_maxrss``.
Beyond ``EXACT_TRIALS`` (10^5) the study streams its statistics, so memory should stop growing.

``--check N`` runs the N-trial study twice on the same draws, once exact and once streamed
(``exact_trials=0``), and checks every streamed interval endpoint against the exact one within its
stated bound (and mean/sd to 1e-9 relative); it prints the largest error and bound per quantity.

``scale_study(n, ...)`` is the function a scaling table can call for its ``study`` row.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

SEED = 0


def _peak_mb() -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def _one(
    n: int, points: tuple[int, ...], workers: int | None, exact_trials: int | None = None
) -> dict[str, Any]:
    """One study in this process (call in a fresh interpreter for a clean peak)."""
    import resource

    import numpy as np

    from robacc.studies.monte_carlo import EXACT_TRIALS, run_study

    exact = EXACT_TRIALS if exact_trials is None else exact_trials
    load = os.getloadavg()[0]
    c0 = time.process_time()
    t0 = time.perf_counter()
    res = run_study(
        n_trials=n,
        rng=np.random.default_rng(SEED),
        methods=("joint",),
        point_sets=points,
        workers=workers,
        exact_trials=exact,
    )
    wall = time.perf_counter() - t0
    ch = os.times()
    cpu = time.process_time() - c0 + ch.children_user + ch.children_system
    worker_mb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
    s = res.summary[("joint", points[-1])]
    return {
        "n": n,
        "points": list(points),
        "workers": workers,
        "mode": "exact" if n <= exact else "streamed",
        "s": wall,
        "cpu_s": cpu,
        "us_per_trial_cpu": cpu / n * 1e6,
        "peak_mb": _peak_mb(),
        "peak_worker_mb": worker_mb,
        "load_before": load,
        "load_after": os.getloadavg()[0],
        "n_failed": s.n_failed,
        "mean_iterations": s.mean_iterations,
    }


def scale_study(
    n: int,
    *,
    points: tuple[int, ...] = (5, 9),
    workers: int | None = None,
    exact_trials: int | None = None,
    timeout: float = 900,
) -> dict[str, Any]:
    """``_one`` in a fresh interpreter with one BLAS thread; the result dict (see the module doc)."""
    env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", MKL_NUM_THREADS="1")
    code = (
        f"import sys, json; sys.path.insert(0, {str(Path(__file__).parent)!r}); "
        "from scale_study import _one; "
        f"print(json.dumps(_one({n}, {tuple(points)!r}, {workers!r}, {exact_trials!r})))"
    )
    try:
        p = subprocess.run(
            [sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=timeout
        )
    except subprocess.TimeoutExpired:
        return {"n": n, "status": f"stopped after {timeout:g} s"}
    if p.returncode != 0:
        return {"n": n, "status": "failed: " + (p.stderr.strip().splitlines() or ["?"])[-1]}
    r: dict[str, Any] = json.loads(p.stdout.strip().splitlines()[-1])
    return r


def _walk(exact: dict, streamed: dict, path: str, worst: dict) -> None:
    if "shortest_95" in exact:
        for key, bkey in (
            ("symmetric_95", "bound_symmetric_95"),
            ("shortest_95", "bound_shortest_95"),
        ):
            bound = streamed[bkey]
            err = max(abs(a - b) for a, b in zip(streamed[key], exact[key], strict=True))
            if err > bound:
                raise SystemExit(f"FAIL {path} {key}: error {err:.3g} > bound {bound:.3g}")
            w = worst.setdefault(f"{path.split('/')[-2]} {key}", [0.0, 0.0, 0])
            w[0], w[1], w[2] = max(w[0], err), max(w[1], bound), w[2] + 1
        for key in ("mean", "sd"):
            if abs(streamed[key] - exact[key]) > 1e-9 * max(abs(exact[key]), 1e-300):
                raise SystemExit(f"FAIL {path} {key}: {streamed[key]} != {exact[key]}")
        return
    for k, v in exact.items():
        if isinstance(v, dict) and k in streamed:
            _walk(v, streamed[k], f"{path}/{k}", worst)


def check(n: int, points: tuple[int, ...]) -> None:
    """Streamed against exact statistics on the same ``n`` trials (module docstring)."""
    import numpy as np

    from robacc.studies.monte_carlo import run_study, study_to_dict

    kw: dict[str, Any] = dict(n_trials=n, methods=("joint",), point_sets=points)
    exact = study_to_dict(run_study(rng=np.random.default_rng(SEED), **kw))
    streamed = study_to_dict(run_study(rng=np.random.default_rng(SEED), exact_trials=0, **kw))
    worst: dict[str, list[float]] = {}
    _walk(exact["point_sets"], streamed["point_sets"], "", worst)
    print(f"{n} trials, points {points}: every streamed endpoint within its bound of the exact one")
    print(f"{'quantity':<52s} {'max |error|':>12s} {'max bound':>12s} {'count':>6s}")
    for k, (err, bound, cnt) in sorted(worst.items()):
        print(f"{k:<52s} {err:12.3g} {bound:12.3g} {cnt:6d}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("sizes", nargs="*", type=int, default=[10_000, 100_000, 1_000_000])
    ap.add_argument("--points", default="5,9")
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--check", action="store_true", help="streamed against exact (module doc)")
    ap.add_argument("--json", type=Path, help="append the rows to this JSON file")
    ap.add_argument("--timeout", type=float, default=900.0, help="seconds per size")
    ap.add_argument(
        "--exact-trials", type=int, default=None, help="run_study's exact_trials (0: always stream)"
    )
    args = ap.parse_args()
    points = tuple(int(s) for s in args.points.split(","))
    if args.check:
        for n in args.sizes:
            check(n, points)
        return
    rows = []
    print(
        f"{'trials':>8s} {'mode':>8s} {'workers':>7s} {'wall s':>8s} {'CPU s':>8s} "
        f"{'us/trial':>9s} {'peak MB':>8s} {'worker MB':>9s} {'load':>9s}"
    )
    for n in args.sizes:
        r = scale_study(
            n,
            points=points,
            workers=args.workers,
            exact_trials=args.exact_trials,
            timeout=args.timeout,
        )
        rows.append(r)
        if "status" in r:
            print(f"{n:8d} {r['status']}")
            continue
        print(
            f"{n:8d} {r['mode']:>8s} {r['workers']!s:>7s} {r['s']:8.1f} {r['cpu_s']:8.1f} "
            f"{r['us_per_trial_cpu']:9.0f} {r['peak_mb']:8.0f} {r['peak_worker_mb']:9.0f} "
            f"{r['load_before']:4.1f}/{r['load_after']:4.1f}"
        )
    if args.json is not None:
        old = json.loads(args.json.read_text()) if args.json.exists() else []
        args.json.write_text(json.dumps(old + rows, indent=1) + "\n")


if __name__ == "__main__":
    main()

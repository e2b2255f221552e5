"""Benchmark task: a Monte-Carlo study of 10^5 trials, vectorised against a per-trial scipy loop.

Register it in ``run.py`` with ``TASK_FACTORIES.append(task_study)`` after
``from task_study import task_study`` (``run.py`` runs as a script from this folder, so the folder is
on ``sys.path``). The task classes are imported when :func:`task_study` is called, not at import
time, so that the two modules can import each other in either order.
"""

from __future__ import annotations

import sys
from types import ModuleType
from typing import Any

import numpy as np

N_TRIALS = 10**5
N_LOOP = 500
SEED = 7
ATOL_M = 1e-9  # per-trial estimates, vectorised against the loop
ATOL_PREFIX_M = 1e-12  # the first N_LOOP trials of the big run against a run of N_LOOP trials
TARGET_RATIO = 25.0


def _run_module() -> ModuleType:
    """The module that defines Task/Implementation/MismatchError.

    When ``run.py`` is the script, its classes live in ``__main__``; a plain ``import run`` would
    load a second copy whose ``MismatchError`` ``run.main`` would not catch.
    """
    main = sys.modules.get("__main__")
    if main is not None and all(
        hasattr(main, name) for name in ("Task", "Implementation", "MismatchError", "run_task")
    ):
        return main
    import run

    return run


def task_study(n_trials: int = N_TRIALS, n_loop: int = N_LOOP) -> Any:
    """The 9-point ``joint`` study (KUKA, Tab 3.3 magnitudes with random signs, random instrument
    placements, the paper's noise, 30 cycles): :func:`robacc.studies.monte_carlo.run_study` on
    ``n_trials`` trials in chunks of 5000 (on every core, and in one process), against
    :func:`robacc.studies.monte_carlo.run_study_loop` (scipy
    ``least_squares`` per trial, the same draws) timed on the first ``n_loop`` trials and scaled.

    The check compares every implementation's first ``n_loop`` trials with the vectorised study of
    ``n_loop`` trials: estimated positioning errors to 1e-9 m (the loop) or 1e-12 m (the big
    vectorised run, whose first trials are the same draws), the same successes, and the statistics
    of those trials.
    """
    run = _run_module()
    Task, Implementation, MismatchError = run.Task, run.Implementation, run.MismatchError

    from robacc.studies.monte_carlo import describe, run_study, run_study_loop

    common: dict[str, Any] = {"methods": ("joint",), "point_sets": (9,)}

    def vectorised() -> Any:
        return run_study(n_trials=n_trials, rng=np.random.default_rng(SEED), **common)

    def vectorised_one_worker() -> Any:
        return run_study(n_trials=n_trials, rng=np.random.default_rng(SEED), workers=1, **common)

    def loop_scipy() -> Any:
        return run_study_loop(n_trials=n_loop, rng=np.random.default_rng(SEED), **common)

    def loop_estimate() -> Any:
        return run_study_loop(
            n_trials=n_loop, rng=np.random.default_rng(SEED), solver="estimate", **common
        )

    reference = run_study(n_trials=n_loop, rng=np.random.default_rng(SEED), **common)
    ref = reference.trials[("joint", 9)]
    ref_stats = describe(ref.positioning_error - reference.truth[9].actual_error)

    def check(impl: Any, out: Any) -> str:
        tr = out.trials[("joint", 9)]
        k = n_loop
        if not np.array_equal(tr.success[:k], ref.success):
            raise MismatchError(f"{impl.name}: converged on other trials than the reference")
        if not ref.success.all():
            raise MismatchError(f"{impl.name}: {int((~ref.success).sum())} trials did not converge")
        tol = ATOL_PREFIX_M if impl.name.startswith("robacc run_study") else ATOL_M
        if impl.name.startswith("robacc estimate"):
            tol = (
                1e-8  # robacc.estimation.identification.estimate stops on its own, looser criteria
            )
        d_pe = float(np.max(np.abs(tr.positioning_error[:k] - ref.positioning_error)))
        if d_pe > tol:
            raise MismatchError(
                f"{impl.name}: positioning errors of the first {k} trials differ by {d_pe:.2e} m "
                f"(tolerance {tol:.0e} m)"
            )
        err = tr.positioning_error[:k] - out.truth[9].actual_error[:k]
        stats = describe(err)
        d_stat = max(
            max(
                abs(a.mean - b.mean),
                abs(a.sd - b.sd),
                *(abs(x - y) for x, y in zip(a.shortest_95, b.shortest_95, strict=True)),
            )
            for a, b in zip(stats, ref_stats, strict=True)
            if a is not None and b is not None
        )
        extra = ""
        if tr.success.size > k:
            extra = f"; {int((~tr.success).sum())} of {tr.success.size} trials failed"
        return (
            f"first {k} trials: max |dAP| {d_pe:.1e} m, statistics (mean, sd, shortest 95 %) "
            f"agree to {d_stat:.1e} m{extra}"
        )

    impls = [
        Implementation(
            "robacc run_study (vectorised)",
            vectorised,
            n_trials,
            repeats=3,
            note="batched LM over chunks of 5000 trials on every core (workers=None); includes "
            "drawing, simulation, statistics",
        ),
        Implementation(
            "robacc run_study (1 worker)",
            vectorised_one_worker,
            n_trials,
            repeats=1,
            note="the same in one process (workers=1): the per-core speed; identical results",
        ),
        Implementation(
            "scipy least_squares per trial (loop)",
            loop_scipy,
            n_loop,
            repeats=3,
            note="robacc.studies.monte_carlo.run_study_loop: simulate_measurements, pose_repeatability, "
            "fit_rigid_transform, least_squares (LM, analytic Jacobian, tol 1e-15) + 1 GN step",
        ),
        Implementation(
            "robacc estimate per trial (loop)",
            loop_estimate,
            n_loop,
            repeats=1,
            note="run_study_loop(solver='estimate'): identification.estimate per trial",
        ),
    ]
    return Task(
        f"Monte-Carlo study, {n_trials} trials of the 9-point joint estimator",
        n_trials,
        "robacc run_study (vectorised)",
        impls,
        check,
        note=(
            f"KUKA, Tab 3.3 magnitudes with random signs, random instrument placements, PaperNoise, "
            f"30 cycles, seed {SEED}; the loops are timed on the first {n_loop} trials (the same "
            f"draws) and scaled x{n_trials / n_loop:g}; target: the per-trial scipy loop at least "
            f"{TARGET_RATIO:g}x slower than the vectorised study"
        ),
    )


if __name__ == "__main__":
    # Stand-alone: `python task_study.py` runs just this task and prints the ratio.
    import run as _run

    records = _run.run_task(task_study(), quick="--quick" in sys.argv)
    base = next(r for r in records if r.implementation == "robacc run_study (vectorised)")
    for r in records:
        ratio = "-" if r.ratio_to_robacc is None else f"{r.ratio_to_robacc:.1f}x"
        print(f"{r.implementation:<44} {r.median_s:9.3f} s  ratio {ratio}")
    peer = next(r for r in records if r.implementation.startswith("scipy"))
    ok = peer.ratio_to_robacc is not None and peer.ratio_to_robacc >= TARGET_RATIO
    print(
        f"vectorised {base.median_s:.1f} s for {N_TRIALS} trials; target >= {TARGET_RATIO:g}x: "
        f"{'met' if ok else 'NOT met'}"
    )

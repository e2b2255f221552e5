"""The shared Levenberg-Marquardt driver: closed loops on known problems, batch = one by one,
non-convergence reported, results independent of the BLAS thread count."""

from __future__ import annotations

import numpy as np
import pytest

from robacc.estimation.lm import (
    LMOptions,
    damped_step,
    normal_from_jacobian,
    single_threaded,
    solve,
    solve_batch,
)


def _exp_problem(t, y):
    """Residuals of y ~ a exp(b t) + c and their Jacobian (a small nonlinear fit)."""

    def evaluate(x):
        a, b, c = x
        e = np.exp(b * t)
        r = a * e + c - y
        J = np.column_stack([e, a * t * e, np.ones_like(t)])
        return float(r @ r), (r, J)

    def normal(x, cache):
        r, J = cache
        return normal_from_jacobian(J, r)

    return evaluate, normal


def test_linear_least_squares_in_one_step_to_rounding():
    rng = np.random.default_rng(1)
    A = rng.normal(size=(60, 4))
    x_true = np.array([1.0, -2.0, 0.5, 3.0])
    b = A @ x_true

    def evaluate(x):
        r = A @ x - b
        return float(r @ r), r

    res = solve(evaluate, lambda x, r: normal_from_jacobian(A, r), lambda x, d: x + d, np.zeros(4))
    assert res.success
    np.testing.assert_allclose(res.state, x_true, atol=1e-12)
    assert res.iterations <= 3
    assert res.cost < 1e-20


def test_nonlinear_fit_recovers_the_parameters_within_noise():
    rng = np.random.default_rng(2)
    t = np.linspace(0.0, 2.0, 200)
    x_true = np.array([2.0, -1.3, 0.4])
    sigma = 1e-3
    y = x_true[0] * np.exp(x_true[1] * t) + x_true[2] + rng.normal(0.0, sigma, t.size)
    evaluate, normal = _exp_problem(t, y)
    for scaling in ("none", "jacobi"):
        opt = LMOptions(scaling=scaling)
        res = solve(evaluate, normal, lambda x, d: x + d, np.array([1.0, 0.0, 0.0]), opt)
        assert res.success, res.message
        # 5 standard errors of the Gauss-Newton covariance at the solution
        cov = np.linalg.inv(res.hessian) * sigma**2
        assert np.all(np.abs(res.state - x_true) < 5.0 * np.sqrt(np.diag(cov)))
        # first-order optimality at the end
        assert np.max(np.abs(res.gradient)) < 1e-8


def test_max_iter_is_a_reported_failure_not_an_exception():
    t = np.linspace(0.0, 2.0, 50)
    evaluate, normal = _exp_problem(t, 3.0 * np.exp(-2.0 * t))
    res = solve(
        evaluate, normal, lambda x, d: x + d, np.array([1.0, 0.0, 0.0]), LMOptions(max_iter=1)
    )
    assert not res.success
    assert "no convergence in 1 iterations" in res.message
    assert res.iterations == 1


def test_singular_normal_equations_raise_the_damping_or_fail_clearly():
    # a column without effect: H + lam diag(H) is singular at every lam without the Marquardt
    # floor (a reported failure), and regular with it or with identity damping
    A = np.column_stack([np.ones(5), np.zeros(5)])
    b = np.full(5, 2.0)

    def evaluate(x):
        r = A @ x - b
        return float(r @ r), r

    def run(opt):
        return solve(
            evaluate, lambda x, r: normal_from_jacobian(A, r), lambda x, d: x + d, np.zeros(2), opt
        )

    bad = run(LMOptions(diag_floor=0.0))
    assert not bad.success and "singular" in bad.message
    for opt in (LMOptions(), LMOptions(damping="identity", diag_floor=0.0)):
        res = run(opt)
        assert res.success
        np.testing.assert_allclose(res.state, [2.0, 0.0], atol=1e-9)


def test_damped_step_batched_equals_one_by_one():
    rng = np.random.default_rng(3)
    J = rng.normal(size=(7, 20, 5))
    r = rng.normal(size=(7, 20))
    H = np.einsum("mki,mkj->mij", J, J)
    g = np.einsum("mki,mk->mi", J, r)
    lam = rng.uniform(1e-6, 1.0, 7)
    for damping in ("marquardt", "identity"):
        for scaling in ("none", "jacobi"):
            opt = LMOptions(damping=damping, scaling=scaling)
            batch = damped_step(H, g, lam, opt)
            one = np.stack([damped_step(H[i], g[i], lam[i], opt) for i in range(7)])
            np.testing.assert_allclose(batch, one, rtol=1e-12, atol=1e-14)


def test_solve_batch_matches_solve_per_problem():
    rng = np.random.default_rng(4)
    t = np.linspace(0.0, 2.0, 40)
    truths = np.column_stack(
        [rng.uniform(1, 3, 6), rng.uniform(-2, -0.5, 6), rng.uniform(-1, 1, 6)]
    )
    Y = truths[:, :1] * np.exp(truths[:, 1:2] * t) + truths[:, 2:3] + rng.normal(0, 1e-4, (6, 40))

    def evaluate(state, act):
        (x,) = state
        a, b, c = x[:, 0:1], x[:, 1:2], x[:, 2:3]
        e = np.exp(b * t)
        r = a * e + c - Y[act]
        J = np.stack([e, a * t * e, np.ones_like(e)], axis=2)
        return (
            np.einsum("mi,mi->m", r, r),
            np.einsum("mki,mkj->mij", J, J),
            np.einsum("mki,mk->mi", J, r),
        )

    opt = LMOptions(
        damping="identity", scaling="jacobi", gtol=1e-10, lam_max=1e6, cost_rounding=1e-12
    )
    out = solve_batch(
        evaluate, lambda s, d, act: (s[0] + d,), (np.tile([1.0, 0.0, 0.0], (6, 1)),), opt
    )
    assert out.success.all()
    for i in range(6):
        ev, nm = _exp_problem(t, Y[i])
        one = solve(
            ev, nm, lambda x, d: x + d, np.array([1.0, 0.0, 0.0]), LMOptions(scaling="jacobi")
        )
        np.testing.assert_allclose(out.state[0][i], one.state, rtol=1e-7, atol=1e-9)


def test_options_are_validated():
    with pytest.raises(ValueError, match="damping"):
        LMOptions(damping="levenberg")
    with pytest.raises(ValueError, match="scaling"):
        LMOptions(scaling="column")


def test_estimates_do_not_depend_on_the_blas_thread_count(kuka):
    """A full-method fit of 60 poses gives bit-identical results with 1 and 2 BLAS threads."""
    from threadpoolctl import threadpool_limits

    from robacc.estimation.identification import dh_parameter_names, estimate
    from robacc.kinematics.chain import tcp_position
    from robacc.kinematics.model import apply_deviations

    rng = np.random.default_rng(5)
    lo, hi = kuka.joint_limits.T
    q = rng.uniform(np.maximum(lo, -2), np.minimum(hi, 2), (60, 6))
    p = tcp_position(apply_deviations(kuka, rng.normal(0, 1e-3, (7, 4))), q)
    p = p + rng.normal(0, 1e-5, p.shape)
    runs = []
    for threads in (1, 2):
        with threadpool_limits(limits=threads, user_api="blas"):
            runs.append(estimate(kuka, q=q, p_tracker=p, parameters=dh_parameter_names(kuka)))
    a, b = runs
    np.testing.assert_array_equal(a.delta, b.delta)
    np.testing.assert_array_equal(a.T_base_tracker, b.T_base_tracker)
    assert a.identifiability.unidentifiable == b.identifiability.unidentifiable


def test_single_threaded_limits_and_restores():
    import scipy.linalg  # noqa: F401  (single_threaded loads it: compare the same libraries)
    from threadpoolctl import threadpool_info

    before = [i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"]
    with single_threaded():
        inside = [i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"]
    after = [i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"]
    assert all(n == 1 for n in inside)
    assert after == before


def test_single_threaded_also_limits_scipys_blas_when_first_used_before_scipy():
    """numpy and scipy ship separate OpenBLAS copies; a controller made before scipy.linalg was
    loaded would leave scipy's LAPACK threaded (fresh interpreter: nothing imported before)."""
    import subprocess
    import sys

    code = (
        "import numpy\n"
        "from robacc.estimation.lm import single_threaded\n"
        "with single_threaded():\n"
        "    pass\n"
        "import scipy.linalg\n"
        "from threadpoolctl import threadpool_info\n"
        "with single_threaded():\n"
        "    print(sorted({i['num_threads'] for i in threadpool_info() if i['user_api'] == 'blas'}))\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        check=True,
        env={**__import__("os").environ, "OPENBLAS_NUM_THREADS": "2"},
    )
    assert out.stdout.strip() == "[1]"

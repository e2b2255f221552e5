"""One Levenberg-Marquardt / Gauss-Newton driver for every least-squares fit in robacc.

The caller owns the model: how to evaluate the cost at a state, how to build the normal equations
there (from a dense Jacobian, from blocked Gram matrices, ...) and how to apply a step to a state
(a vector update, a left-multiplied rotation, ...). The driver owns everything else: damping, the
retries of a rejected step, the stopping rules and the result fields (``success``, ``message``,
``iterations``, ``cost``), with all constants in one :class:`LMOptions`.

Conventions
-----------
For residuals ``r(x)`` (any sign convention; robacc uses *measured minus modelled*) with Jacobian
``J = dr/dx``, the normal equations are ``H = J^T J`` and ``g = J^T r`` (the gradient of half the
cost ``|r|^2``). A step solves ``(H + lam D) step = -g`` with ``D`` the damping matrix
(``"marquardt"``: ``diag(H) + diag_floor``; ``"identity"``: ``I``), optionally after Jacobi column
scaling (``scaling="jacobi"``: the system is solved for ``S step`` with ``S = diag(sqrt(diag H))``,
zero entries taken as 1). A step is accepted when the new cost is finite and at most
``cost * (1 + cost_rounding)``; then ``lam`` shrinks by ``lam_down`` (not below ``lam_min``), else it
grows by ``lam_up`` and the step is retried, at most ``max_retries`` times per iteration.

Stopping (the first that holds; all but the last are success):

- no acceptable step in ``max_retries`` tries (a minimum to rounding), or, batched, ``lam`` above
  ``lam_max``;
- the largest step component (in the scaled variables) below ``xtol``;
- the relative cost decrease of an accepted step below ``rtol``;
- the cost below ``cost_floor`` (an exact fit);
- first-order optimality: the largest cosine between the residual vector and a Jacobian column,
  ``max_k |g_k| / (sqrt(H_kk) |r|)``, below ``gtol`` (scale-free; ``0`` disables it);
- ``max_iter`` iterations: failure, ``success=False``.

:func:`solve` runs one problem; :func:`solve_batch` runs many small problems of the same size at
once (one stacked ``np.linalg.solve`` per iteration, each problem with its own ``lam``), as the
Monte-Carlo studies do.

Small dense decompositions are fastest on one BLAS thread (a threaded OpenBLAS on a 3000 x 37 SVD
was 200x slower on a busy 2-core machine); :func:`single_threaded` limits BLAS to one thread for a
block of code, and the estimators' public entry points run inside it.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, replace
from functools import lru_cache
from typing import Any, Generic, TypeVar

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
S = TypeVar("S")
C = TypeVar("C")

__all__ = [
    "BatchResult",
    "LMOptions",
    "LMResult",
    "damped_step",
    "normal_from_jacobian",
    "single_threaded",
    "solve",
    "solve_batch",
]


@dataclass(frozen=True)
class LMOptions:
    """Constants of the Levenberg-Marquardt driver (see the module docstring for their use).

    Attributes
    ----------
    lam0 : float
        Initial damping.
    lam_min, lam_max : float
        Floor of the damping after an accepted step; damping above which a batched problem is
        taken as converged (no step decreases its cost).
    lam_up, lam_down : float
        Factors on ``lam`` after a rejected / accepted step.
    max_iter : int
        Iterations at most (accepted steps, for :func:`solve_batch`).
    max_retries : int
        Damped trial steps per iteration at most (:func:`solve`).
    damping : {"marquardt", "identity"}
    diag_floor : float
        Added to ``diag(H)`` in the Marquardt damping (keeps it positive for zero columns).
    scaling : {"none", "jacobi"}
        Jacobi column scaling of the normal equations before the damped solve.
    xtol, rtol, cost_floor, gtol : float
        Stopping thresholds (0 disables each).
    gabs : float
        Absolute first-order optimality ``max |g| < gabs`` (MATLAB ``lsqnonlin``'s rule, in the
        caller's units), tested before each step; 0 disables it.
    cost_rounding : float
        Relative cost increase still accepted (near the optimum the cost changes by less than its
        rounding: the optimality test, not the cost, then decides).
    accept_all : bool
        Accept every finite step (plain Gauss-Newton with ``lam0 = lam_min = 0``: the paper's
        stage 2).
    """

    lam0: float = 1e-6
    lam_min: float = 1e-12
    lam_max: float = math.inf
    lam_up: float = 10.0
    lam_down: float = 10.0
    max_iter: int = 50
    max_retries: int = 30
    damping: str = "marquardt"
    diag_floor: float = 1e-12
    scaling: str = "none"
    xtol: float = 1e-12
    rtol: float = 1e-14
    cost_floor: float = 1e-30
    gtol: float = 0.0
    gabs: float = 0.0
    cost_rounding: float = 0.0
    accept_all: bool = False

    def __post_init__(self) -> None:
        if self.damping not in ("marquardt", "identity"):
            raise ValueError(f"Expected damping 'marquardt' or 'identity', got {self.damping!r}")
        if self.scaling not in ("none", "jacobi"):
            raise ValueError(f"Expected scaling 'none' or 'jacobi', got {self.scaling!r}")
        if self.max_iter < 0 or self.max_retries < 1:
            raise ValueError(
                f"Expected max_iter >= 0 and max_retries >= 1, got {self.max_iter}, "
                f"{self.max_retries}"
            )

    def with_(self, **changes: Any) -> LMOptions:
        """A copy with some constants changed (``dataclasses.replace``)."""
        return replace(self, **changes)


@dataclass(frozen=True, eq=False)
class LMResult(Generic[S, C]):
    """Outcome of :func:`solve`.

    Attributes
    ----------
    state : S
        The last accepted state (the start when no step was accepted).
    cost : float
        Cost at ``state`` (as returned by the caller's ``evaluate``).
    success : bool
        Converged by one of the success rules; False after ``max_iter`` iterations.
    message : str
    iterations : int
        Iterations run (the last, non-improving one included).
    n_evaluations : int
        Calls of ``evaluate``.
    lam : float
        Damping at the end.
    hessian, gradient : ndarray
        The normal equations ``H``, ``g`` at ``state`` (unscaled, as the caller built them).
    cache : C
        What ``evaluate`` returned with the cost at ``state`` (residuals, Jacobian, ...).
    """

    state: S
    cost: float
    success: bool
    message: str
    iterations: int
    n_evaluations: int
    lam: float
    hessian: FloatArray
    gradient: FloatArray
    cache: C


@dataclass(frozen=True, eq=False)
class BatchResult:
    """Outcome of :func:`solve_batch`: per-problem arrays over the leading axis ``m``.

    Attributes
    ----------
    state : tuple of ndarray
        The last accepted state of every problem, each array of shape ``(m, ...)``.
    cost : ndarray, shape (m,)
    success : ndarray of bool, shape (m,)
        Converged (optimality, cost floor, or stalled damping) and finite.
    iterations : ndarray of int, shape (m,)
        Accepted steps.
    done : ndarray of bool, shape (m,)
        Stopped by a rule (converged or ``max_iter``); False only if the loop ran out.
    """

    state: tuple[FloatArray, ...]
    cost: FloatArray
    success: NDArray[np.bool_]
    iterations: NDArray[np.int64]
    done: NDArray[np.bool_]


# ------------------------------------------------------------------------------------- helpers


@lru_cache(maxsize=1)
def _controller() -> Any:
    # numpy and scipy each bring their own OpenBLAS; a controller made before scipy.linalg is
    # loaded does not see scipy's copy and leaves its LAPACK calls threaded.
    import scipy.linalg  # noqa: F401
    from threadpoolctl import ThreadpoolController

    return ThreadpoolController()


@contextmanager
def single_threaded() -> Iterator[None]:
    """Run the block with BLAS/LAPACK limited to one thread (threadpoolctl), restored after.

    Decompositions of matrices with a few dozen columns gain nothing from threads, and a threaded
    OpenBLAS on a shared machine makes them up to 200x slower; the results then also depend on
    the thread count. Nesting is harmless; the overhead is some 50 us.
    """
    with _controller().limit(limits=1, user_api="blas"):
        yield


def normal_from_jacobian(J: FloatArray, r: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Normal equations ``(J^T J, J^T r)`` of a dense Jacobian ``J (m, p)`` and residuals ``(m,)``."""
    return J.T @ J, J.T @ r


def _scale_of(H: FloatArray) -> FloatArray:
    """Jacobi scale ``sqrt(diag H)`` over the last two axes, zeros replaced by 1."""
    sc = np.sqrt(np.einsum("...ii->...i", H))
    sc[sc == 0.0] = 1.0
    return sc


def damped_step(H: FloatArray, g: FloatArray, lam: Any, options: LMOptions) -> FloatArray:
    """Solve ``(H + lam D) step = -g`` (batched over leading axes), with the options' scaling.

    Parameters
    ----------
    H : ndarray, shape (..., p, p)
    g : ndarray, shape (..., p)
    lam : float or ndarray, shape (...)
    options : LMOptions

    Returns
    -------
    ndarray, shape (..., p)
        The step in the caller's (unscaled) variables.

    Raises
    ------
    numpy.linalg.LinAlgError
        When the damped matrix is singular.
    """
    if options.scaling == "jacobi":
        sc = _scale_of(H)
        Hs = H / (sc[..., :, None] * sc[..., None, :])
        gs = g / sc
    else:
        Hs, gs = H, g
    lam_a = np.asarray(lam, dtype=float)[..., None, None]
    if options.damping == "identity":
        M = Hs + lam_a * np.eye(H.shape[-1])
    elif H.ndim == 2:
        M = Hs + lam_a[..., 0, 0] * np.diag(np.diag(Hs) + options.diag_floor)
    else:
        d = np.einsum("...ii->...i", Hs) + options.diag_floor
        M = Hs + lam_a * (d[..., :, None] * np.eye(H.shape[-1]))
    step = -np.linalg.solve(M, gs[..., None])[..., 0] if H.ndim > 2 else -np.linalg.solve(M, gs)
    return np.asarray(step / sc if options.scaling == "jacobi" else step, dtype=float)


def _optimality(H: FloatArray, g: FloatArray, cost: Any) -> Any:
    """Largest cosine between the residual vector and a Jacobian column (batched)."""
    Hd = np.sqrt(np.einsum("...ii->...i", H))
    rn = np.sqrt(np.asarray(cost, dtype=float))
    return np.max(np.abs(g) / np.maximum(Hd * rn[..., None], 1e-300), axis=-1)


# -------------------------------------------------------------------------------------- solvers


def solve(
    evaluate: Callable[[S], tuple[float, C]],
    normal: Callable[[S, C], tuple[FloatArray, FloatArray]],
    retract: Callable[[S, FloatArray], S],
    state0: S,
    options: LMOptions | None = None,
) -> LMResult[S, C]:
    """Minimise a sum of squares by Levenberg-Marquardt from ``state0``.

    Parameters
    ----------
    evaluate : callable ``state -> (cost, cache)``
        The cost ``|r|^2`` at a state and whatever ``normal`` needs there (residuals, a Jacobian
        computed with them, chain frames); called once per trial step.
    normal : callable ``(state, cache) -> (H, g)``
        Normal equations at an accepted state: ``H (p, p) = J^T J``, ``g (p,) = J^T r`` with
        ``J = dr/dx`` (note the sign: the step is ``-(H + lam D)^-1 g``).
    retract : callable ``(state, step) -> state``
        Apply a step ``(p,)`` (e.g. ``x + step``, or a rotation update).
    state0 : S
    options : LMOptions, optional
        Default ``LMOptions()``.

    Returns
    -------
    LMResult
        Never raises for non-convergence: ``success=False`` with a message. A singular damped
        matrix raises the damping; singular at every retry is a failure.
    """
    opt = LMOptions() if options is None else options
    state = state0
    cost, cache = evaluate(state)
    n_eval = 1
    H, g = normal(state, cache)
    lam = opt.lam0
    success = False
    message = f"no convergence in {opt.max_iter} iterations"
    it = 0
    for it in range(1, opt.max_iter + 1):
        if (opt.gtol > 0 and float(_optimality(H, g, cost)) < opt.gtol) or (
            opt.gabs > 0 and float(np.max(np.abs(g), initial=0.0)) < opt.gabs
        ):
            success, message, it = True, f"converged in {it - 1} iterations (optimality)", it - 1
            break
        accepted = None
        tried = False
        for _ in range(opt.max_retries):
            try:
                step = damped_step(H, g, lam, opt)
            except np.linalg.LinAlgError:
                lam *= opt.lam_up
                continue
            tried = True
            trial = retract(state, step)
            ct, cache_t = evaluate(trial)
            n_eval += 1
            if math.isfinite(ct) and (opt.accept_all or ct <= cost * (1.0 + opt.cost_rounding)):
                accepted = (trial, ct, cache_t, step)
                break
            lam *= opt.lam_up
        if accepted is None and not tried:
            message = "singular normal equations at every damping (a parameter without effect?)"
            break
        if accepted is None:
            success, message = True, "converged (no further decrease of the cost)"
            break
        state, ct, cache, step = accepted
        rel_drop = (cost - ct) / max(cost, 1e-300)
        cost = ct
        lam = max(lam / opt.lam_down, opt.lam_min)
        H, g = normal(state, cache)
        if (
            float(np.max(np.abs(step), initial=0.0)) < opt.xtol
            or (opt.rtol > 0 and rel_drop < opt.rtol)
            or cost < opt.cost_floor
        ):
            success, message = True, f"converged in {it} iterations"
            break
    return LMResult(
        state=state,
        cost=float(cost),
        success=success,
        message=message,
        iterations=it,
        n_evaluations=n_eval,
        lam=float(lam),
        hessian=H,
        gradient=g,
        cache=cache,
    )


def solve_batch(
    evaluate: Callable[
        [tuple[FloatArray, ...], NDArray[np.intp]], tuple[FloatArray, FloatArray, FloatArray]
    ],
    retract: Callable[
        [tuple[FloatArray, ...], FloatArray, NDArray[np.intp]], tuple[FloatArray, ...]
    ],
    state0: tuple[FloatArray, ...],
    options: LMOptions | None = None,
) -> BatchResult:
    """Levenberg-Marquardt on ``m`` independent small problems at once.

    Parameters
    ----------
    evaluate : callable ``(state, index) -> (cost (k,), H (k, p, p), g (k, p))``
        Cost and normal equations of the problems ``index`` (shape ``(k,)``) at ``state``, a tuple
        of arrays whose leading axis is those ``k`` problems.
    retract : callable ``(state, step (k, p), index) -> state``
    state0 : tuple of ndarray, each of shape (m, ...)
    options : LMOptions, optional
        Used: ``lam0, lam_min, lam_max, lam_up, lam_down, max_iter, damping, diag_floor,
        scaling, gtol, cost_floor, cost_rounding``. ``max_iter`` counts accepted steps; the loop
        runs at most ``4 max_iter + 40`` rounds (each round one trial step per active problem).

    Returns
    -------
    BatchResult
        ``success`` also requires a finite final state.
    """
    opt = LMOptions() if options is None else options
    state = tuple(np.array(a, dtype=float, copy=True) for a in state0)
    m = state[0].shape[0]
    everyone = np.arange(m)
    cost, H, g = evaluate(state, everyone)
    cost, H, g = np.array(cost, dtype=float), np.array(H, dtype=float), np.array(g, dtype=float)
    lam = np.full(m, opt.lam0)
    its = np.zeros(m, dtype=np.int64)
    done = np.zeros(m, dtype=bool)
    success = np.zeros(m, dtype=bool)
    for _ in range(opt.max_iter * 4 + 40):
        act = np.flatnonzero(~done)
        if act.size == 0:
            break
        step = damped_step(H[act], g[act], lam[act], opt)
        sub = tuple(a[act] for a in state)
        new = retract(sub, step, act)
        cn, Hn, gn = evaluate(new, act)
        accept = np.isfinite(cn) & (cn <= cost[act] * (1.0 + opt.cost_rounding))
        ia = act[accept]
        for a, b in zip(state, new, strict=True):
            a[ia] = b[accept]
        cost[ia], H[ia], g[ia] = cn[accept], Hn[accept], gn[accept]
        its[ia] += 1
        lam[ia] = np.maximum(lam[ia] / opt.lam_down, opt.lam_min)
        rej = act[~accept]
        lam[rej] *= opt.lam_up
        conv = cn[accept] < opt.cost_floor
        if opt.gtol > 0:
            conv = (_optimality(Hn[accept], gn[accept], cn[accept]) < opt.gtol) | conv
        success[ia[conv]] = True
        done[ia[conv]] = True
        stalled = rej[lam[rej] > opt.lam_max]
        success[stalled] = True  # no step decreases the cost: a minimum to rounding
        done[stalled] = True
        over = ia[~conv & (its[ia] >= opt.max_iter)]
        done[over] = True
    finite = np.ones(m, dtype=bool)
    for a in state:
        finite &= np.all(np.isfinite(a.reshape(m, -1)), axis=1)
    return BatchResult(
        state=state, cost=cost, success=success & finite & done, iterations=its, done=done
    )

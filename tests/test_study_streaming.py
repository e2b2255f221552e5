"""Streamed study statistics (bounded memory) against the exact order statistics, and the chunk
pool: results that do not depend on the number of worker processes."""

from __future__ import annotations

import json

import numpy as np
import pytest

from robacc.errors import EstimationError
from robacc.simulation.campaign import IsotropicNoise, PaperNoise
from robacc.studies import monte_carlo as mc
from robacc.studies.statistics import StreamingSample, describe

SEED = 20261216


def _samples(name: str, rng: np.random.Generator, m: int) -> np.ndarray:
    if name == "normal":
        return rng.standard_normal((m, 3)) * [1.0, 1e-3, 40.0] + [0.0, 5e-3, -7.0]
    if name == "exponential":
        return rng.exponential(size=(m, 1))
    if name == "bimodal":
        pick = rng.random(m) < 0.6
        return np.where(pick, rng.normal(0.0, 1.0, m), rng.normal(5.0, 0.3, m))[:, None]
    if name == "lognormal":
        return rng.lognormal(0.0, 1.5, (m, 1))
    if name == "uniform":
        return rng.random((m, 2))
    if name == "discrete":
        return rng.integers(0, 5, (m, 1)).astype(float)
    # a drifting stream: the first rows (which fix the histogram range) are unrepresentative
    return (rng.standard_normal(m) + np.linspace(0.0, 8.0, m))[:, None]


@pytest.mark.parametrize(
    "name", ["normal", "exponential", "bimodal", "lognormal", "uniform", "discrete", "drift"]
)
def test_streamed_intervals_are_within_their_stated_bound_of_the_exact_ones(name):
    rng = np.random.default_rng(SEED)
    y = _samples(name, rng, 100_000)
    acc = StreamingSample(y.shape[1])
    for start in range(0, len(y), 5000):
        acc.update(y[start : start + 5000])
    for s, e in zip(acc.describe(), describe(y), strict=True):
        assert s is not None and e is not None and s.bounds is not None and e.bounds is None
        assert s.n == e.n == len(y)
        assert s.mean == pytest.approx(e.mean, rel=1e-12, abs=1e-12 * e.sd)
        assert s.sd == pytest.approx(e.sd, rel=1e-10)
        b_sym, b_short = s.bounds
        for got, want in zip(s.symmetric_95, e.symmetric_95, strict=True):
            assert abs(got - want) <= b_sym
        for got, want in zip(s.shortest_95, e.shortest_95, strict=True):
            assert abs(got - want) <= b_short
        if name == "drift":
            # the upper endpoints lie beyond the range the first rows fixed: honest, wide bounds
            assert b_sym > 0.1
            continue
        # the bounds are informative: a small fraction of the spread
        assert b_sym < 1e-3 * (e.symmetric_95[1] - e.symmetric_95[0])
        assert b_short < 0.05 * (e.shortest_95[1] - e.shortest_95[0])


def test_below_the_warm_up_the_streamed_summary_is_exact():
    rng = np.random.default_rng(1)
    y = rng.standard_normal((3000, 2))
    acc = StreamingSample(2, warmup=4096)
    for start in range(0, 3000, 700):
        acc.update(y[start : start + 700])
    assert acc.describe() == describe(y)
    assert StreamingSample(1).describe() == [None]


def test_streamed_memory_does_not_grow_with_the_rows():
    rng = np.random.default_rng(2)
    acc = StreamingSample(4, bins=1024, warmup=100)
    acc.update(rng.standard_normal((100, 4)))
    size = acc._counts.nbytes
    for _ in range(50):
        acc.update(rng.standard_normal((2000, 4)) * 10.0)  # also far outside the first range
    assert acc._counts.nbytes == size and acc._buffer is None
    assert int(acc._counts.sum()) == 4 * acc.n == 4 * 100_100
    with pytest.raises(EstimationError, match="Expected rows of shape"):
        acc.update(np.zeros((3, 5)))
    with pytest.raises(EstimationError, match="finite"):
        acc.update(np.full((3, 4), np.nan))


# --------------------------------------------------------------------------------------------------
# run_study: streamed against exact, workers


def _walk(exact: dict, streamed: dict, path: str = "") -> int:
    """Compare two study_to_dict documents distribution by distribution; count those compared."""
    if "shortest_95" in exact:
        b_sym, b_short = (
            streamed.get("bound_symmetric_95", 0.0),
            streamed.get("bound_shortest_95", 0.0),
        )
        assert streamed["n"] == exact["n"], path
        assert streamed["mean"] == pytest.approx(exact["mean"], rel=1e-9, abs=1e-12), path
        assert streamed["sd"] == pytest.approx(exact["sd"], rel=1e-9, abs=1e-12), path
        for key, bound in (("symmetric_95", b_sym), ("shortest_95", b_short)):
            for got, want in zip(streamed[key], exact[key], strict=True):
                assert abs(got - want) <= bound, (path, key, got, want, bound)
        return 1
    return sum(
        _walk(v, streamed[k], f"{path}/{k}") for k, v in exact.items() if isinstance(v, dict)
    )


def test_streamed_study_matches_the_exact_one_within_the_bounds():
    kw = dict(n_trials=1500, methods=("joint", "rigid"), chunk_size=400, workers=1)
    exact = mc.run_study(rng=np.random.default_rng(SEED), **kw)
    streamed = mc.run_study(rng=np.random.default_rng(SEED), exact_trials=1000, **kw)
    assert exact.trials and not streamed.trials and not streamed.truth
    assert streamed.n_trials == 1500
    for key, s in exact.summary.items():
        t = streamed.summary[key]
        assert (t.n_failed, t.n_trials) == (s.n_failed, s.n_trials)
        assert t.mean_iterations == pytest.approx(s.mean_iterations, rel=1e-12)
    a, b = mc.study_to_dict(exact), mc.study_to_dict(streamed)
    assert "statistics" in b["settings"] and "statistics" not in a["settings"]
    # 2 point sets x (actual, RP, 2 methods x 3 quantities) x (points + "all")
    assert _walk(a["point_sets"], b["point_sets"]) == 8 * (5 + 1) + 8 * (9 + 1)
    assert b["point_sets"]["9"]["methods"]["joint"]["AP_mm"]["all"]["bound_shortest_95"] > 0.0
    json.dumps(b, allow_nan=False)
    text = mc.summary_text(streamed)
    assert "bound" in text and "1500 trials" in text


@pytest.mark.parametrize("exact_trials", [10**5, 0])
def test_results_do_not_depend_on_the_number_of_workers(exact_trials):
    kw = dict(n_trials=700, point_sets=(5, 9), chunk_size=150, exact_trials=exact_trials)
    one = mc.run_study(rng=np.random.default_rng(3), workers=1, **kw)
    two = mc.run_study(rng=np.random.default_rng(3), workers=2, **kw)
    da, db = mc.study_to_dict(one), mc.study_to_dict(two)
    da.pop("seconds")
    db.pop("seconds")
    assert json.dumps(da) == json.dumps(db)
    for key, ta in one.trials.items():
        tb = two.trials[key]
        np.testing.assert_array_equal(ta.positioning_error, tb.positioning_error)
        np.testing.assert_array_equal(ta.T_base_tracker, tb.T_base_tracker)
        np.testing.assert_array_equal(ta.iterations, tb.iterations)


class _ScaledIsotropic:
    """A noise model the chunk producer cannot skip cheaply (a full draw instead)."""

    def sample(self, rng: np.random.Generator, points: np.ndarray) -> np.ndarray:
        return 1e-5 * rng.standard_normal(np.shape(points))

    def to_dict(self) -> dict:
        return {"model": "scaled-isotropic"}


@pytest.mark.parametrize(
    ("noise", "random_magnitudes"),
    [
        (PaperNoise(), False),
        (PaperNoise(), True),
        (IsotropicNoise(1e-5), False),
        (_ScaledIsotropic(), True),
    ],
)
def test_skipping_a_chunk_leaves_the_streams_where_drawing_it_does(noise, random_magnitudes):
    scen = mc._scenario(
        robot="kuka-kr6-r900-sixx",
        deviations="paper-tab-3-3-corrected",
        error_scale=1.0,
        random_magnitudes=random_magnitudes,
        placement=None,
        noise=noise,
        cycles=5,
        point_sets=(5, 9),
        methods=("joint",),
        max_iter=5,
    )
    drawn = mc._streams(np.random.default_rng(9))
    skipped = mc._streams(np.random.default_rng(9))
    mc._draw(drawn, scen, 37)
    mc._skip(skipped, scen, 37)
    for a, b in zip(drawn, skipped, strict=True):
        assert a.bit_generator.state == b.bit_generator.state
    nxt_a, nxt_b = mc._draw(drawn, scen, 3), mc._draw(skipped, scen, 3)
    np.testing.assert_array_equal(nxt_a.noise[9], nxt_b.noise[9])


def test_bad_workers_and_exact_trials():
    for kwargs, match in ((dict(workers=0), "workers"), (dict(exact_trials=-1), "exact_trials")):
        with pytest.raises(EstimationError, match=match):
            mc.run_study(n_trials=5, rng=np.random.default_rng(0), **kwargs)


class _WrongShape:
    def sample(self, rng: np.random.Generator, points: np.ndarray) -> np.ndarray:
        return np.zeros((1, 2))

    def to_dict(self) -> dict:
        return {"model": "wrong-shape"}


def test_an_error_in_a_worker_is_the_same_clear_error():
    with pytest.raises(EstimationError, match="Expected the noise model to return shape"):
        mc.run_study(
            n_trials=400,
            rng=np.random.default_rng(0),
            noise=_WrongShape(),
            workers=2,
            chunk_size=100,
        )

"""stljax.verify: golden values, statuses, invalid trajectories, ragged inputs, chunking."""

from __future__ import annotations

import jax
import numpy as np
import pytest

from stljax.kernels.robustness import robustness
from stljax.language.formula import Always
from stljax.language.formula import Eventually
from stljax.language.formula import Historically
from stljax.language.formula import Once
from stljax.language.formula import Predicate
from stljax.language.formula import Since
from stljax.language.formula import always
from stljax.language.formula import eventually
from stljax.language.formula import until
from stljax.verification.diagnostics import critical_predicates
from stljax.verification.pipeline import _chunk_kernel
from stljax.verification.pipeline import verify
from stljax.verification.results import Invalid
from stljax.verification.results import Status
from stljax.verification.trajectories import ListSource

S0 = Predicate((0,), (1.0,), 0.0)  # s[0] >= 0
S1 = Predicate((1,), (1.0,), 1.0)  # s[1] >= 1
# G(s[0] >= 0) & F[1,2](s[1] >= 1): horizon 2, needs 3 samples.
SPEC = always(S0) & eventually(S1, 1, 2)


def _trajectory(s0, s1):
    return np.stack([np.asarray(s0, float), np.asarray(s1, float)], axis=1)


GOLDEN = np.stack([
    _trajectory([1.0, 2.0, 3.0, 0.5], [0.0, 0.0, 2.0, 0.0]),  # min(0.5 @3, 1 @2) = 0.5
    _trajectory([1.0, 2.0, 3.0, 4.0], [0.0, 0.5, 0.0, 9.0]),  # min(1 @0, -0.5 @1) = -0.5
    _trajectory([0.0, 1.0, 1.0, 1.0], [0.0, 5.0, 5.0, 5.0]),  # min(0 @0, 4) = 0: boundary
])


def test_golden_values_status_and_diagnostics():
    result = verify(SPEC, GOLDEN)
    np.testing.assert_array_equal(result.robustness, [0.5, -0.5, 0.0])
    assert [Status(s) for s in result.status] == [
        Status.SATISFIED, Status.VIOLATED, Status.BOUNDARY,
    ]
    np.testing.assert_array_equal(result.critical_time, [3, 1, 0])
    predicates = critical_predicates(SPEC)
    assert [predicates[k] for k in result.critical_predicate] == [S0, S1, S0]
    assert result.critical_label(1) == "s[1] >= 1.0"
    assert result.satisfied.tolist() == [True, False, False]
    assert result.boundary.tolist() == [False, False, True]
    assert result.violated.tolist() == [False, True, False]


def test_past_formula_golden_values_and_diagnostics():
    # at t = 3: H[0,2] reads s[0] at 1..3, O[1,3] reads s[1] at 0..2 (ties: the earliest)
    spec = Historically(S0, 0, 2) & Once(S1, 1, 3)
    result = verify(spec, GOLDEN, t=3)
    np.testing.assert_array_equal(result.robustness, [0.5, -0.5, 1.0])
    np.testing.assert_array_equal(result.robustness,
                                  np.asarray(robustness(spec, GOLDEN, 3, engine="jax")))
    np.testing.assert_array_equal(result.critical_time, [3, 1, 1])
    predicates = critical_predicates(spec)
    assert [predicates[k] for k in result.critical_predicate] == [S0, S1, S0]
    assert result.requirements.length == 4  # past operators add no horizon
    assert (verify(spec, GOLDEN, t=4).invalid == Invalid.TOO_SHORT).all()


def test_boundary_is_not_satisfied_in_the_summary():
    summary = verify(SPEC, GOLDEN).summary()
    assert (summary.satisfied, summary.violated, summary.boundary, summary.invalid) == (1, 1, 1, 0)
    assert not summary.all_satisfied
    assert summary.minimum == -0.5 and summary.median == 0.0 and summary.maximum == 0.5
    assert summary.worst == (1, 2, 0)


def test_negated_predicate_is_reported_as_the_inequality_that_decides():
    spec = always(~S0)  # G(!(s[0] >= 0)): violated where s[0] >= 0
    result = verify(spec, _trajectory([-1.0, 2.0, -3.0], [0.0, 0.0, 0.0])[None])
    assert result.robustness[0] == -2.0 and result.critical_time[0] == 1
    predicate = result.predicates[result.critical_predicate[0]]
    assert predicate == S0.negated()
    assert result.critical_label(0) == "s[0] <= 0.0"


def test_invalid_trajectories_are_reported_individually_and_the_rest_verified():
    good = GOLDEN[0]
    nan = good.copy()
    nan[2, 1] = np.nan
    inf = good.copy()
    inf[1, 0] = -np.inf
    short = good[:2]
    narrow = good[:, :1]
    items = [good, nan, inf, short, narrow, "not an array", GOLDEN[1]]
    result = verify(SPEC, items, signals=["a", "b"])
    assert len(result) == len(items)
    assert [Status(s) for s in result.status] == [
        Status.SATISFIED, Status.INVALID, Status.INVALID, Status.INVALID, Status.INVALID,
        Status.INVALID, Status.VIOLATED,
    ]
    assert [Invalid(r) for r in result.invalid] == [
        Invalid.NONE, Invalid.NAN, Invalid.INF, Invalid.TOO_SHORT, Invalid.CHANNELS,
        Invalid.NOT_AN_ARRAY, Invalid.NONE,
    ]
    np.testing.assert_array_equal(result.robustness[[0, 6]], [0.5, -0.5])
    assert np.isnan(result.robustness[1:6]).all()
    assert result.reason(0) == ""
    assert result.reason(1) == "NaN sample at step 2, channel 1 (b)"
    assert result.reason(2) == "infinite sample at step 1, channel 0 (a)"
    assert result.reason(3) == (
        "too short: 2 samples, the specification needs 3 (t = 0 + horizon 2 + 1)"
    )
    assert result.reason(4) == "wrong channel count: 1 channels, expected at least 2"
    assert result.reason(5) == "not a numeric (T, n) array"
    assert (result.critical_time[1:6] == -1).all()
    assert (result.critical_predicate[1:6] == -1).all()
    summary = result.summary()
    assert summary.satisfied + summary.boundary + summary.violated + summary.invalid == 7
    assert summary.invalid == 5
    assert summary.invalid_reasons == {
        "NaN sample": 1, "infinite sample": 1, "too short": 1, "wrong channel count": 1,
        "not a (T, n) array": 1,
    }
    assert summary.worst == (6, 0)


def test_exact_channel_count():
    wide = np.concatenate([GOLDEN, np.zeros(GOLDEN.shape[:2] + (1,))], axis=2)
    result = verify(SPEC, [GOLDEN[0], wide[0]], n_channels=2)
    assert [Invalid(r) for r in result.invalid] == [Invalid.NONE, Invalid.CHANNELS]
    assert result.reason(1) == "wrong channel count: 3 channels, expected exactly 2"
    with pytest.raises(ValueError, match="n_channels=1 but the formula reads channel 1"):
        verify(SPEC, GOLDEN, n_channels=1)


def test_a_nan_after_the_horizon_of_a_bounded_spec_is_still_invalid():
    spec = eventually(S1, 1, 2)  # reads samples 0..2 only; the device gets only those
    trajectory = GOLDEN[0].copy()
    trajectory[3, 0] = np.nan
    items = [trajectory, GOLDEN[0], np.concatenate([GOLDEN[0], [[1.0, np.inf]]])]
    for data in (items, np.stack(items[:2])):
        result = verify(spec, data)
        assert result.invalid[0] == Invalid.NAN and result.reason(0) == (
            "NaN sample at step 3, channel 0"
        )
        assert result.status[1] == Status.SATISFIED and result.robustness[1] == 1.0
    assert verify(spec, items).reason(2) == "infinite sample at step 4, channel 1"
    assert np.isnan(robustness(spec, trajectory))  # the kernel agrees: NaN anywhere


def test_nan_in_an_unbounded_window_is_invalid():
    trajectory = GOLDEN[0].copy()
    trajectory[3, 0] = np.nan
    result = verify(SPEC, trajectory[None])
    assert result.invalid[0] == Invalid.NAN and result.invalid_step[0] == 3


def _random_ragged(rng, count, lengths, width=2):
    return [rng.normal(size=(int(rng.choice(lengths)), width)) for _ in range(count)]


@pytest.mark.parametrize(
    "spec",
    [SPEC, eventually(S1, 1, 2), until(S0, S1, 0, 3), Always(S0 | S1, 2, None),
     eventually(Since(S0, S1, 0, None), 1, 3)],
    ids=["unbounded", "bounded", "until", "always-from-2", "since"],
)
def test_ragged_list_gives_the_same_results_as_one_call_per_trajectory(spec):
    rng = np.random.default_rng(3)
    items = _random_ragged(rng, 14, [2, 4, 5, 9])
    result = verify(spec, items, chunk=4)
    for i, item in enumerate(items):
        single = verify(spec, item[None])
        assert result.status[i] == single.status[0]
        np.testing.assert_array_equal(result.robustness[i], single.robustness[0])
        assert result.critical_time[i] == single.critical_time[0]
        assert result.critical_predicate[i] == single.critical_predicate[0]
    np.testing.assert_array_equal(result.lengths, [len(x) for x in items])


def test_ragged_bounded_spec_uses_one_group_whatever_the_lengths():
    from stljax.verification.pipeline import _Placement
    from stljax.verification.pipeline import _Plan

    rng = np.random.default_rng(0)
    items = _random_ragged(rng, 30, [3, 5, 8, 13])
    options = {"t": 0, "chunk": None, "n_channels": None, "until": "inclusive", "devices": None}
    plan = _Plan.build(eventually(S1, 1, 2), ListSource(items), **options)
    assert len(plan.groups) == 1 and plan.groups[0].steps == 3
    plan = _Plan.build(SPEC, ListSource(items), **options)
    assert sorted(g.steps for g in plan.groups) == sorted({len(x) for x in items})
    assert isinstance(plan.placement, _Placement)


@pytest.mark.parametrize("chunk", [1, 3, 8, 64])
def test_results_do_not_depend_on_the_chunk_size(chunk):
    rng = np.random.default_rng(1)
    signals = rng.normal(size=(37, 9, 2))
    whole = verify(SPEC, signals)
    chunked = verify(SPEC, signals, chunk=chunk)
    for name in ("robustness", "status", "critical_time", "critical_predicate"):
        np.testing.assert_array_equal(getattr(chunked, name), getattr(whole, name))


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_robustness_matches_the_kernel(dtype):
    rng = np.random.default_rng(2)
    signals = rng.normal(size=(50, 12, 2)).astype(dtype)
    result = verify(SPEC, signals, t=2)
    expected = np.asarray(robustness(SPEC, signals, 2))
    np.testing.assert_array_equal(result.robustness, expected.astype(np.float64))
    assert result.t == 2 and result.requirements.length == 5


def test_on_chunk_and_progress_cover_every_trajectory_once():
    rng = np.random.default_rng(4)
    items = _random_ragged(rng, 40, [1, 4, 6])
    seen, calls = [], []
    result = verify(SPEC, items, chunk=5, on_chunk=lambda part: seen.append(part.indices),
                    progress=lambda done, total: calls.append((done, total)))
    indices = np.concatenate(seen)
    assert sorted(indices.tolist()) == list(range(40))
    assert calls[-1] == (40, 40)
    assert all(a[0] <= b[0] for a, b in zip(calls, calls[1:], strict=False))
    assert len(result) == 40


def test_diagnostics_off():
    result = verify(SPEC, GOLDEN, diagnostics=False)
    np.testing.assert_array_equal(result.robustness, [0.5, -0.5, 0.0])
    assert (result.critical_time == -1).all() and (result.critical_predicate == -1).all()


def test_second_call_with_the_same_structure_and_shapes_does_not_compile_again():
    spec = SPEC & eventually(S0, 0, 1)
    signals = np.random.default_rng(5).normal(size=(16, 6, 2))
    before = _chunk_kernel._cache_size()
    verify(spec, signals)
    assert _chunk_kernel._cache_size() == before + 1
    verify(spec, signals + 1.0)
    # Other predicate numbers, same structure: the numbers are data, not compiled in.
    other = always(Predicate((0,), (2.0,), 0.5)) & eventually(S1.negated(), 1, 2) & eventually(
        Predicate((0,), (-1.0,), 3.0), 0, 1
    )
    result = verify(other, signals)
    assert _chunk_kernel._cache_size() == before + 1
    np.testing.assert_array_equal(result.robustness, np.asarray(robustness(other, signals)))


def test_padding_of_the_last_chunk_keeps_the_number_of_compilations_small():
    spec = SPEC & always(S1)
    rng = np.random.default_rng(6)
    before = _chunk_kernel._cache_size()
    for n in (5, 6, 7):
        verify(spec, rng.normal(size=(n, 6, 2)), chunk=64)
    assert _chunk_kernel._cache_size() == before + 1  # all padded to 8 rows


def test_constant_spec_has_no_critical_predicate():
    from stljax.language.formula import TrueF

    result = verify(always(TrueF(), 0, 2) | S0, GOLDEN)
    assert np.isposinf(result.robustness).all()
    assert (result.critical_predicate == -1).all() and (result.critical_time >= 0).all()
    assert result.critical_label(0) == "constant"
    assert result.summary().satisfied == 3


def test_empty_input():
    result = verify(SPEC, np.zeros((0, 5, 2)))
    summary = result.summary()
    assert len(result) == 0 and summary.n == 0 and summary.minimum is None
    assert not summary.all_satisfied


def test_jax_array_input():
    result = verify(SPEC, jax.numpy.asarray(GOLDEN))
    np.testing.assert_array_equal(result.robustness, [0.5, -0.5, 0.0])


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"t": -1}, "t must be >= 0, got -1"),
        ({"t": 1.5}, "t must be an integer, got 1.5"),
        ({"chunk": 0}, "chunk must be >= 1, got 0"),
        ({"devices": []}, "devices is empty"),
        ({"until": "exclusive"}, "until must be one of"),
    ],
)
def test_bad_options(kwargs, message):
    with pytest.raises(ValueError, match=message):
        verify(SPEC, GOLDEN, **kwargs)


def test_bad_inputs():
    with pytest.raises(ValueError, match=r"shape \(N, T, n\), got shape \(4, 2\)"):
        verify(SPEC, GOLDEN[0])
    with pytest.raises(TypeError, match="trajectories must be"):
        verify(SPEC, 3.0)
    with pytest.raises(TypeError, match="formula must be a Formula"):
        verify("G(x >= 0)", GOLDEN)


def test_worst_ranks_ties_by_index_and_excludes_invalid():
    signals = np.zeros((6, 3, 2))
    signals[:, :, 0] = np.array([3.0, -1.0, 2.0, -1.0, 5.0, 0.0])[:, None]
    signals[4, 1, 0] = np.nan
    result = verify(Always(S0, 0, 2), signals)
    assert result.summary(worst=3).worst == (1, 3, 5)
    assert result.summary(worst=0).worst == ()
    assert result.summary(worst=100).worst == (1, 3, 5, 2, 0)
    with pytest.raises(ValueError, match="worst must be >= 0"):
        result.summary(worst=-1)


def test_result_arrays_are_read_only():
    result = verify(SPEC, GOLDEN)
    with pytest.raises(ValueError):
        result.robustness[0] = 1.0


def test_eventually_critical_time_is_the_earliest_maximum():
    spec = Eventually(S0, 0, 3)
    signals = _trajectory([1.0, 4.0, 2.0, 4.0], [0, 0, 0, 0])[None]
    assert verify(spec, signals).critical_time[0] == 1

"""The O(T) window primitives against brute force over every position."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import examples
from hypothesis import given
from hypothesis import settings
from hypothesis import strategies as st

from stljax.kernels import windows


def _brute_until(left, right, width, strict):
    out = []
    for s in range(len(left) - width):
        best = -np.inf
        for u in range(s, s + width + 1):
            held = left[s:u] if strict else left[s : u + 1]
            best = max(best, min(right[u], min(held, default=np.inf)))
        out.append(best)
    return np.array(out)


_values = st.sampled_from([-2.0, -1.0, -0.5, 0.0, 0.5, 1.0, 2.0, np.inf, -np.inf])
_SIZES = (1, 2, 3, 6, 11, 20, 90)  # few distinct shapes; 90 reaches the block paths


@st.composite
def _series(draw):
    n = draw(st.sampled_from(_SIZES))
    left = np.array(draw(st.lists(_values, min_size=n, max_size=n)))
    right = np.array(draw(st.lists(_values, min_size=n, max_size=n)))
    return left, right


@functools.cache
def _jitted(name, width, option):
    if name == "sliding":
        return jax.jit(lambda x: windows.sliding(x, width, option))
    if name == "until_window":
        return jax.jit(lambda l, r: windows.until_window(l, r, width, strict=option))
    return jax.jit(lambda l, r: windows.until_suffix(l, r, strict=option))


@settings(max_examples=examples(30), deadline=None)
@given(series=_series(), data=st.data(), kind=st.sampled_from(["min", "max"]))
def test_sliding_matches_brute_force(series, data, kind):
    x = np.stack(series)  # a batch of two
    n = x.shape[-1]
    widths = (1, 2, 5, 9, n // 2 + 1, n - 1, n)  # > DOUBLING_MAX_WIDTH when n = 90
    width = data.draw(st.sampled_from([w for w in widths if 1 <= w <= n]))
    got = np.asarray(_jitted("sliding", width, kind)(x))
    op = np.min if kind == "min" else np.max
    expected = [[op(row[i : i + width]) for i in range(n - width + 1)] for row in x]
    np.testing.assert_array_equal(got, np.array(expected))


@settings(max_examples=examples(30), deadline=None)
@given(series=_series(), data=st.data(), strict=st.booleans())
def test_until_window_matches_brute_force(series, data, strict):
    left, right = series
    n = len(left)
    widths = (0, 1, 4, 8, n // 2, n - 2, n - 1)
    width = data.draw(st.sampled_from([w for w in widths if 0 <= w < n]))
    got = np.asarray(_jitted("until_window", width, strict)(left, right))
    np.testing.assert_array_equal(got, _brute_until(left, right, width, strict))


@settings(max_examples=examples(20), deadline=None)
@given(series=_series(), strict=st.booleans())
def test_until_suffix_matches_brute_force(series, strict):
    left, right = series
    n = len(left)
    got = np.asarray(_jitted("until_suffix", None, strict)(left, right))
    padded_l = np.concatenate([left, np.full(n, np.inf)])
    padded_r = np.concatenate([right, np.full(n, -np.inf)])
    np.testing.assert_array_equal(got, _brute_until(padded_l, padded_r, n, strict)[:n])


def test_until_window_block_boundaries_by_hand():
    # width 1 (blocks of 2): B(s) = max(min(r[s], l[s]), min(r[s+1], l[s], l[s+1]))
    # the primitives take JAX arrays, as the kernels pass them (float32 with x64 off)
    left = jnp.asarray([5.0, 1.0, 4.0, 3.0, 2.0])
    right = jnp.asarray([0.0, 6.0, 2.0, 7.0, 1.0])
    got = np.asarray(windows.until_window(left, right, 1))
    np.testing.assert_array_equal(got, [1.0, 1.0, 3.0, 3.0])
    strict = np.asarray(windows.until_window(left, right, 1, strict=True))
    np.testing.assert_array_equal(strict, [5.0, 6.0, 4.0, 7.0])


def test_primitives_propagate_nan():
    x = jnp.asarray([[1.0, np.nan, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0]])
    got = np.asarray(windows.sliding(x, 5, "max"))
    np.testing.assert_array_equal(np.isnan(got), [[True, True, False, False]])
    left = np.ones(8)
    left[4] = np.nan
    left, right = jnp.asarray(left), jnp.full(8, 2.0)
    got = np.asarray(windows.until_window(left, right, 3))
    np.testing.assert_array_equal(np.isnan(got), [False, True, True, True, True])
    assert np.isnan(np.asarray(windows.until_suffix(left, right))[:5]).all()


@pytest.mark.parametrize("width", [0, 6])
def test_sliding_rejects_bad_widths(width):
    with pytest.raises(ValueError, match="window width must be in"):
        windows.sliding(np.zeros((1, 5)), width, "min")


def test_until_window_rejects_bad_widths():
    with pytest.raises(ValueError, match="until window width must be in"):
        windows.until_window(np.zeros(3), np.zeros(3), 3)

"""The reference's CPU-independent products and solves (``reference/_linalg.py``): exactly the
left-to-right sums they promise (so no BLAS kernel can change them), and numpy's results to
round-off."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tailwncs.reference._linalg import blas, mm, norm, solve, trace

finite = st.floats(-1e3, 1e3, allow_nan=False, allow_infinity=False)


def _loop_product(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    out = np.zeros((a.shape[0], b.shape[1]))
    for i in range(a.shape[0]):
        for j in range(b.shape[1]):
            s = a[i, 0] * b[0, j]
            for k in range(1, a.shape[1]):
                s = s + a[i, k] * b[k, j]  # Python floats: one rounding per operation, never fused
            out[i, j] = s
    return out


@settings(max_examples=60, deadline=None)
@given(st.integers(1, 5), st.integers(1, 17), st.integers(1, 5), st.data())
def test_mm_is_the_left_to_right_sum(n: int, k: int, m: int, data: st.DataObject) -> None:
    a = np.array(data.draw(st.lists(finite, min_size=n * k, max_size=n * k))).reshape(n, k)
    b = np.array(data.draw(st.lists(finite, min_size=k * m, max_size=k * m))).reshape(k, m)
    got = mm(a, b)
    assert np.array_equal(got, _loop_product(a, b))  # bit for bit
    scale = np.abs(a) @ np.abs(b)
    assert np.all(np.abs(got - a @ b) <= 4 * k * np.finfo(float).eps * scale + 1e-300)
    assert mm(a[0], b).shape == (m,) and mm(a, b[:, 0]).shape == (n,) and np.ndim(mm(a[0], b[:, 0])) == 0
    assert np.array_equal(mm(a[0], b[:, 0]), _loop_product(a[:1], b[:, :1])[0, 0])


@settings(max_examples=60, deadline=None)
@given(st.integers(1, 10), st.data())
def test_solve_matches_numpy_on_well_conditioned_systems(n: int, data: st.DataObject) -> None:
    g = np.array(data.draw(st.lists(st.floats(-1, 1), min_size=n * n, max_size=n * n))).reshape(n, n)
    a = g + n * np.eye(n)  # diagonally dominant: condition number below ~3
    b = np.array(data.draw(st.lists(finite, min_size=n, max_size=n)))
    x = solve(a, b)
    np.testing.assert_allclose(a @ x, b, rtol=0, atol=64 * n * np.finfo(float).eps * (np.abs(b).max() + 1))
    np.testing.assert_allclose(x, np.linalg.solve(a, b), rtol=1e-12, atol=1e-12 * (np.abs(x).max() + 1))
    bb = np.stack([b, 2 * b], axis=1)
    np.testing.assert_array_equal(solve(a, bb)[:, 0], x)


def test_solve_pivots_and_refuses_singular() -> None:
    a = np.array([[0.0, 1.0], [1.0, 0.0]])
    np.testing.assert_array_equal(solve(a, np.array([2.0, 3.0])), [3.0, 2.0])
    with pytest.raises(np.linalg.LinAlgError):
        solve(np.array([[1.0, 2.0], [2.0, 4.0]]), np.array([1.0, 1.0]))


def test_norm_trace_and_the_blas_switch() -> None:
    a = np.array([[3.0, 1.0], [2.0, -4.0]])
    assert norm(a) == math.sqrt(9 + 1 + 4 + 16) and trace(a) == -1.0
    with blas():
        assert mm(a, a).tolist() == (a @ a).tolist() and norm(a) == np.linalg.norm(a)
    assert np.array_equal(mm(a, a), _loop_product(a, a))  # back to the deterministic form

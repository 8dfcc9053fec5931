"""Small dense products and solves whose rounding is the same on every CPU and numpy build.

numpy's ``@``, ``np.dot``, ``np.linalg.solve`` and ``np.linalg.norm`` call BLAS/LAPACK, and
OpenBLAS picks its kernel by CPU at run time: the Haswell and SkylakeX kernels fuse multiply-adds
(FMA, one rounding) where the Sandybridge kernel rounds twice, and their accumulation order
depends on the vector width. So the same reference simulation differs in its last bits between an
AMD AVX2 machine and an Intel AVX-512 one, and a closed loop that amplifies round-off (the ARIMA
variants, where a 50-point least-squares fit moves ~1e5 times a perturbation of its data) turns
that into differences of 1e-6.

The helpers below use only elementwise numpy operations (each one correctly rounded IEEE-754
arithmetic, never fused) and sum strictly left to right over the inner index, so their result is
a function of their inputs alone. They are meant for the reference's tiny matrices (D, N <= 10, a
GPR window of 10, a 16-unit MLP layer), where speed does not matter.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]

__all__ = ["blas", "mm", "norm", "solve", "trace"]

_BLAS = False


@contextmanager
def blas(enabled: bool = True) -> Iterator[None]:
    """Within the block, the helpers call numpy's BLAS/LAPACK (``@``, ``np.linalg.solve``, ...):
    the same results to round-off, CPU-dependent in the last bits, and faster. For benchmarks."""
    global _BLAS
    saved, _BLAS = _BLAS, enabled
    try:
        yield
    finally:
        _BLAS = saved


def mm(a: ArrayLike, b: ArrayLike) -> Array:
    """``a @ b`` for 1-D and 2-D operands (numpy's rules for 1-D ones), each entry summed as
    ``a[i,0] b[0,j] + a[i,1] b[1,j] + ...`` from left to right without fused multiply-adds."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    if _BLAS:
        return np.matmul(a, b)
    if a.ndim not in (1, 2) or b.ndim not in (1, 2):
        raise ValueError(f"mm: 1-D or 2-D operands, got {a.shape} and {b.shape}")
    a2 = a[None, :] if a.ndim == 1 else a
    b2 = b[:, None] if b.ndim == 1 else b
    n = a2.shape[1]
    if b2.shape[0] != n:
        raise ValueError(f"mm: shapes {a.shape} and {b.shape} do not conform")
    if n == 0:
        out = np.zeros((a2.shape[0], b2.shape[1]))
    else:
        out = a2[:, 0:1] * b2[0:1, :]
        for k in range(1, n):
            out = out + a2[:, k : k + 1] * b2[k : k + 1, :]
    if a.ndim == 1:
        out = out[0]
    if b.ndim == 1:
        out = out[..., 0]
    return out


def trace(a: ArrayLike) -> float:
    """The sum of the diagonal, left to right."""
    if _BLAS:
        return float(np.trace(a))
    d = np.diagonal(np.asarray(a, dtype=np.float64))
    total = 0.0
    for v in d:
        total += float(v)
    return total


def norm(a: ArrayLike) -> float:
    """The Frobenius (2-) norm, the squares summed left to right (``np.linalg.norm`` uses BLAS)."""
    if _BLAS:
        return float(np.linalg.norm(a))
    total = 0.0
    for v in np.asarray(a, dtype=np.float64).ravel():
        total += float(v) * float(v)
    return float(np.sqrt(total))


def solve(a: ArrayLike, b: ArrayLike) -> Array:
    """``np.linalg.solve(a, b)`` by Gaussian elimination with partial pivoting (the largest |pivot|,
    ties to the first row), then back substitution; raises ``np.linalg.LinAlgError`` on a zero or
    non-finite pivot, as ``np.linalg.solve`` does on a singular matrix."""
    if _BLAS:
        return np.linalg.solve(a, b)
    m = np.array(a, dtype=np.float64)
    rhs = np.array(b, dtype=np.float64)
    vec = rhs.ndim == 1
    x = rhs[:, None] if vec else rhs
    n = m.shape[0]
    if m.shape != (n, n) or x.shape[0] != n:
        raise ValueError(f"solve: a square matrix and a conforming right-hand side, got {m.shape} and {rhs.shape}")
    x = x.copy()
    for col in range(n):
        piv = col + int(np.argmax(np.abs(m[col:, col])))
        if piv != col:
            m[[col, piv]] = m[[piv, col]]
            x[[col, piv]] = x[[piv, col]]
        p = m[col, col]
        if p == 0.0 or not np.isfinite(p):
            raise np.linalg.LinAlgError("Singular matrix")
        for r in range(col + 1, n):
            f = m[r, col] / p
            m[r, col:] = m[r, col:] - f * m[col, col:]
            x[r] = x[r] - f * x[col]
    for r in reversed(range(n)):
        s = x[r].copy()
        for k in range(r + 1, n):
            s = s - m[r, k] * x[k]
        x[r] = s / m[r, r]
    return x[:, 0] if vec else x

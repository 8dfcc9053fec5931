"""Numerics the core writes out rather than take from libm, numpy reference of
``crates/tailcore/src/fastmath.rs``: the same operations, so both compute the same bits."""

from __future__ import annotations

import math

__all__ = ["erfc"]


def erfc(x: float) -> float:
    """erfc by Numerical Recipes' Chebyshev fit ``erfcc`` (fractional error below 1.2e-7), the
    same operations as fastmath.rs (``math.exp`` is the C library's, as Rust's ``f64::exp``)."""
    z = abs(x)
    t = 1.0 / (1.0 + 0.5 * z)
    poly = (
        -z * z
        - 1.26551223
        + t
        * (
            1.00002368
            + t
            * (
                0.37409196
                + t
                * (
                    0.09678418
                    + t
                    * (
                        -0.18628806
                        + t * (0.27886807 + t * (-1.13520398 + t * (1.48851587 + t * (-0.82215223 + t * 0.17087277))))
                    )
                )
            )
        )
    )
    r = t * math.exp(poly)
    return r if x >= 0.0 else 2.0 - r

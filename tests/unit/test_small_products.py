"""The law's small products in scalar arithmetic (autopilot/geometry.py) against numpy's `@`:
the same values to the rounding of a sum, for the shapes the law uses (3-vectors, 3×3
rotations and their transposed views, the fins' 3×4 effectiveness), any finite entries."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from autopilot.geometry import col_dot, dot, dot3, mat_mul, mat_t_vec, mat_vec

pytestmark = pytest.mark.unit

entry = st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False)


def close(got, want, a, b) -> None:
    """Within a few ulps of the magnitude of the terms summed (the order of a sum may differ)."""
    scale = np.abs(a).max(initial=0.0) * np.abs(b).max(initial=0.0) * max(a.shape[-1], 1)
    np.testing.assert_allclose(got, want, rtol=0, atol=8 * np.finfo(float).eps * max(scale, 1e-300))


@settings(max_examples=60, derandomize=True, database=None, deadline=None)
@given(arrays(float, 3, elements=entry), arrays(float, 3, elements=entry))
def test_dot3_and_dot_are_the_inner_product(a, b):
    close(dot3(a, b), a @ b, a, b)
    close(dot(a, b), a @ b, a, b)


@settings(max_examples=60, derandomize=True, database=None, deadline=None)
@given(arrays(float, (3, 3), elements=entry), arrays(float, 3, elements=entry), st.integers(0, 2))
def test_matrix_vector_products_and_a_column(M, v, j):
    close(mat_vec(M, v), M @ v, M, v)
    close(mat_t_vec(M, v), M.T @ v, M, v)
    close(mat_vec(M.T, v), M.T @ v, M, v)         # a transposed (strided) view
    close(col_dot(M, j, v), M[:, j] @ v, M, v)


@settings(max_examples=60, derandomize=True, database=None, deadline=None)
@given(arrays(float, (3, 4), elements=entry), arrays(float, 4, elements=entry), arrays(float, 3, elements=entry))
def test_the_fins_three_by_four_products(B, d, y):
    close(mat_vec(B, d), B @ d, B, d)
    close(mat_t_vec(B, y), B.T @ y, B, y)
    close(mat_mul(B, B.T), B @ B.T, B, B)
    close(mat_mul(B.T, B), B.T @ B, B, B)
    assert mat_mul(B, B.T).shape == (3, 3) and mat_t_vec(B, y).shape == (4,)

"""autopilot/vec3.py: Vec3's arithmetic is numpy's on 3-arrays, bit for bit, for any float64
components (inf and nan included), with arrays and scalars as the other operand; it reaches
Python as a float64 array; its helpers equal geometry's array helpers bit for bit."""

from __future__ import annotations

import operator

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from numba import njit

from autopilot import geometry
from autopilot.vec3 import (add_x, as_vec3, finite3, load3, rot, rot_t, row3, store3, to_array, vcross,
                            vdot, vec3, vnorm)

pytestmark = pytest.mark.unit

anyfloat = st.floats(allow_nan=True, allow_infinity=True, width=64)
vectors = arrays(np.float64, 3, elements=anyfloat)
finite = st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False)
settle = settings(max_examples=80, derandomize=True, database=None, deadline=None)


def same_bits(got, want) -> None:
    """Equal as stored: the same float64 bit patterns, the sign of zero included; a nan where
    numpy has a nan (which of two nan operands' payloads survives is the compiler's choice)."""
    got, want = np.atleast_1d(np.asarray(got, dtype=np.float64)), np.atleast_1d(np.asarray(want, dtype=np.float64))
    assert got.shape == want.shape
    nan = np.isnan(want)
    assert np.array_equal(np.isnan(got), nan), (got, want)
    assert got[~nan].tobytes() == want[~nan].tobytes(), (got, want)


@njit
def _vv(op, a, b):
    """op on two Vec3 built from arrays, back as an array."""
    x, y = vec3(a[0], a[1], a[2]), vec3(b[0], b[1], b[2])
    if op == 0:
        return to_array(x + y)
    if op == 1:
        return to_array(x - y)
    if op == 2:
        return to_array(x * y)
    return to_array(x / y)


@njit
def _mixed(op, a, b):
    """op on a Vec3 (from a) with the array b on the right, then on the left."""
    x = vec3(a[0], a[1], a[2])
    if op == 0:
        return to_array(x + b), to_array(b + x)
    if op == 1:
        return to_array(x - b), to_array(b - x)
    if op == 2:
        return to_array(x * b), to_array(b * x)
    return to_array(x / b), to_array(b / x)


@njit
def _scalar(op, a, s):
    x = vec3(a[0], a[1], a[2])
    if op == 0:
        return to_array(x * s), to_array(s * x)
    return to_array(x / s), to_array(-x)


OPS = (operator.add, operator.sub, operator.mul, operator.truediv)


@settle
@given(vectors, vectors)
def test_vec3_with_vec3_is_numpys_elementwise_arithmetic(a, b):
    with np.errstate(all="ignore"):
        for k, op in enumerate(OPS):
            same_bits(_vv(k, a, b), op(a, b))


@settle
@given(vectors, vectors)
def test_vec3_with_an_array_on_either_side_is_numpys_arithmetic(a, b):
    with np.errstate(all="ignore"):
        for k, op in enumerate(OPS):
            right, left = _mixed(k, a, b)
            same_bits(right, op(a, b))
            same_bits(left, op(b, a))


@settle
@given(vectors, anyfloat)
def test_scaling_dividing_and_negating_are_numpys(a, s):
    with np.errstate(all="ignore"):
        right, left = _scalar(0, a, s)
        same_bits(right, a * s)
        same_bits(left, s * a)
        quotient, negated = _scalar(1, a, s)
        same_bits(quotient, a / s)
        same_bits(negated, -a)


def test_division_by_zero_is_ieees_as_numpys_not_an_exception():
    with np.errstate(all="ignore"):
        a = np.array([1.0, -1.0, 0.0])
        same_bits(_scalar(1, a, 0.0)[0], a / 0.0)
        same_bits(_vv(3, a, np.zeros(3)), a / np.zeros(3))


def test_an_array_of_another_length_is_refused_not_read_past_its_end():
    with pytest.raises(ValueError, match="array of 3"):
        _mixed(0, np.ones(3), np.ones(2))
    with pytest.raises(ValueError, match="array of 3"):
        _mixed(2, np.ones(3), np.ones(4))


@njit
def _index(v, i):
    return v[i]


@njit
def _indices(a):
    v = vec3(a[0], a[1], a[2])
    return v[0], v[1], v[2], v[-1], v[-3], _index(v, 1)


def test_indexing_by_constant_variable_and_negative_index():
    assert _indices(np.array([1.5, -2.5, 3.5])) == (1.5, -2.5, 3.5, 3.5, 1.5, -2.5)


@njit
def _make(x, y, z):
    return vec3(x, y, z)


def test_a_vec3_reaching_python_is_a_float64_array():
    v = _make(1, 2.5, -3.0)                  # integers are converted, as numpy's would be
    assert isinstance(v, np.ndarray) and v.dtype == np.float64 and v.shape == (3,)
    assert v.tolist() == [1.0, 2.5, -3.0]


@njit
def _round_trip(a, out):
    store3(out, 2, load3(a, 1))
    return to_array(as_vec3(a)), to_array(add_x(as_vec3(a), 0.25))


def test_load_store_and_add_x():
    a = np.array([9.0, 1.0, 2.0, 3.0])
    out = np.zeros(6)
    whole, shifted = _round_trip(a, out)
    assert out.tolist() == [0.0, 0.0, 1.0, 2.0, 3.0, 0.0]
    assert whole.tolist() == [9.0, 1.0, 2.0] and shifted.tolist() == [9.25, 1.0, 2.0]


@njit
def _helpers(a, b, M):
    x, y = as_vec3(a), as_vec3(b)
    return (vdot(x, y), to_array(vcross(x, y)), vnorm(x), to_array(rot(M, x)), to_array(rot_t(M, x)),
            to_array(row3(M, 1)), finite3(x))


@settle
@given(arrays(np.float64, 3, elements=finite), arrays(np.float64, 3, elements=finite),
       arrays(np.float64, (3, 3), elements=finite))
def test_helpers_equal_geometrys_array_helpers_bit_for_bit(a, b, M):
    d, c, n, Mv, Mtv, r, ok = _helpers(a, b, M)
    same_bits(d, geometry.dot3(a, b))
    same_bits(c, geometry.cross(a, b))
    same_bits(n, geometry.norm(a))
    same_bits(Mv, geometry.mat_vec(M, a))
    same_bits(Mtv, geometry.mat_t_vec(M, a))
    same_bits(r, M[1, :])
    assert ok


def test_finite3_sees_each_component():
    for i in range(3):
        for bad in (np.nan, np.inf, -np.inf):
            a = np.ones(3)
            a[i] = bad
            assert not _helpers(a, np.ones(3), np.eye(3))[-1]

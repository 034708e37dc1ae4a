"""Vec3: a 3-vector held by value in compiled code, for the control law's arithmetic.

Why: numba puts every np.ndarray on the heap and counts references to it, so each 3-vector
temporary of the law (`a * e1u - k_u * w`: three of them) cost a malloc, a free and several
atomic reference counts, ~70 % of a campaign case (docs/BENCHMARKS.md, "Campaigns"). Vec3 is
a numba struct of three float64s, passed and returned in registers, with numpy's 3-vector
arithmetic: `+`, `-`, unary `-`, `*` and `/` by a scalar, element-wise `*` and `/` by another
Vec3 (a diagonal gain times a vector), `v[i]`. Each operation is numpy's, element by element in
the same order, so a kernel moved from arrays to Vec3 computes the same bits.

Where one operand is a Vec3 the other may be a 1-D array of three (the result is a Vec3), and a
Vec3 returned to Python is a float64 array of shape (3,): the kernels stay callable with plain
arrays, from tests and from the simulator's side. Compiled code only (there is no Python Vec3).
"""

from __future__ import annotations

import math
import operator

import numpy as np
from numba import njit, types
from numba.core import cgutils
from numba.core.imputils import lower_builtin
from numba.core.typing.templates import AbstractTemplate, infer_global, signature
from numba.extending import box, intrinsic, make_attribute_wrapper, models, register_model


class Vec3Type(types.Type):
    def __init__(self):
        super().__init__(name="Vec3")


vec3_type = Vec3Type()


@register_model(Vec3Type)
class _Vec3Model(models.StructModel):
    def __init__(self, dmm, fe_type):
        super().__init__(dmm, fe_type, [("x", types.float64), ("y", types.float64), ("z", types.float64)])


make_attribute_wrapper(Vec3Type, "x", "x")
make_attribute_wrapper(Vec3Type, "y", "y")
make_attribute_wrapper(Vec3Type, "z", "z")


@intrinsic
def vec3(typingctx, x, y, z):
    """The Vec3 (x, y, z); the components are converted to float64 as numpy's would be."""
    sig = vec3_type(types.float64, types.float64, types.float64)

    def codegen(context, builder, signature, args):
        v = cgutils.create_struct_proxy(vec3_type)(context, builder)
        v.x, v.y, v.z = args
        return v._getvalue()
    return sig, codegen


def _as_array(components):
    return np.array(components, dtype=np.float64)


@box(Vec3Type)
def _box(typ, val, c):
    """A Vec3 reaching Python becomes np.array([x, y, z])."""
    v = cgutils.create_struct_proxy(typ)(c.context, c.builder, value=val)
    items = [c.pyapi.float_from_double(v.x), c.pyapi.float_from_double(v.y), c.pyapi.float_from_double(v.z)]
    tup = c.pyapi.tuple_pack(items)
    for item in items:
        c.pyapi.decref(item)
    fn = c.pyapi.unserialize(c.pyapi.serialize_object(_as_array))
    out = c.pyapi.call_function_objargs(fn, [tup])
    c.pyapi.decref(fn)
    c.pyapi.decref(tup)
    return out


def _vec(t) -> bool:
    return isinstance(t, Vec3Type)


def _arr(t) -> bool:
    return isinstance(t, types.Array) and t.ndim == 1 and isinstance(t.dtype, (types.Float, types.Integer))


def _num(t) -> bool:
    return isinstance(t, (types.Float, types.Integer))


def _operand(t) -> bool:
    return _vec(t) or _arr(t) or _num(t)


# The operators are typed and lowered as numba's own arithmetic is (a typing template and a
# code generator per operator), not as @overload implementations: each becomes three LLVM
# float instructions in the caller, with no function to compile and inline per use (an
# @overload per operator tripled the law's compile time). Division is IEEE's, as numpy's on
# arrays (x/0 is ±inf or nan), not Python's ZeroDivisionError of numba's scalar `/`.

def _components(context, builder, ty, val):
    """The three float64 components of an operand: a Vec3's, a 1-D array's three elements
    (ValueError for an array of another length, as numpy's broadcasting would refuse it), or a
    scalar thrice."""
    if _vec(ty):
        v = cgutils.create_struct_proxy(ty)(context, builder, value=val)
        return [v.x, v.y, v.z]
    if _arr(ty):
        ary = context.make_array(ty)(context, builder, val)
        (n,) = cgutils.unpack_tuple(builder, ary.shape, 1)
        with builder.if_then(builder.icmp_signed("!=", n, context.get_constant(types.intp, 3)), likely=False):
            context.call_conv.return_user_exc(builder, ValueError, ("a Vec3 operation needs an array of 3",))
        out = []
        for i in range(3):
            ptr = cgutils.get_item_pointer(context, builder, ty, ary, [context.get_constant(types.intp, i)])
            out.append(context.cast(builder, builder.load(ptr), ty.dtype, types.float64))
        return out
    x = context.cast(builder, val, ty, types.float64)
    return [x, x, x]


def _make(context, builder, comps):
    v = cgutils.create_struct_proxy(vec3_type)(context, builder)
    v.x, v.y, v.z = comps
    return v._getvalue()


def _binary(op, instruction, allow):
    """Type and lower `op` on the operand pairs `allow(a, b)` accepts, element by element."""

    @infer_global(op)
    class _Typing(AbstractTemplate):
        def generic(self, args, kws):
            if len(args) == 2 and not kws and allow(*args):
                return signature(vec3_type, *args)

    def lower(context, builder, sig, args):
        a = _components(context, builder, sig.args[0], args[0])
        b = _components(context, builder, sig.args[1], args[1])
        return _make(context, builder, [getattr(builder, instruction)(x, y) for x, y in zip(a, b)])

    for a, b in ((Vec3Type, Vec3Type), (Vec3Type, types.Array), (types.Array, Vec3Type),
                 (Vec3Type, types.Number), (types.Number, Vec3Type)):
        lower_builtin(op, a, b)(lower)


def _vectors(a, b) -> bool:
    """Vec3 with Vec3, or with a 1-D array on either side."""
    return (_vec(a) and (_vec(b) or _arr(b))) or (_arr(a) and _vec(b))


def _scaled(a, b) -> bool:
    """Either of _vectors, or a Vec3 with a scalar on either side."""
    return _vectors(a, b) or (_vec(a) and _num(b)) or (_num(a) and _vec(b))


_binary(operator.add, "fadd", _vectors)
_binary(operator.sub, "fsub", _vectors)
_binary(operator.mul, "fmul", _scaled)
_binary(operator.truediv, "fdiv", lambda a, b: _vectors(a, b) or (_vec(a) and _num(b)))


@infer_global(operator.neg)
class _NegTyping(AbstractTemplate):
    def generic(self, args, kws):
        if len(args) == 1 and not kws and _vec(args[0]):
            return signature(vec3_type, args[0])


@lower_builtin(operator.neg, Vec3Type)
def _neg(context, builder, sig, args):
    return _make(context, builder, [builder.fneg(x) for x in _components(context, builder, sig.args[0], args[0])])


@infer_global(operator.getitem)
class _GetitemTyping(AbstractTemplate):
    def generic(self, args, kws):
        if len(args) == 2 and not kws and _vec(args[0]) and isinstance(args[1], types.Integer):
            return signature(types.float64, *args)


@lower_builtin(operator.getitem, Vec3Type, types.Integer)
def _getitem(context, builder, sig, args):
    """v[i] (i in 0..2, or −3..−1 from the end): a constant index picks its component, a
    variable one selects it."""
    x, y, z = _components(context, builder, sig.args[0], args[0])
    i = context.cast(builder, args[1], sig.args[1], types.intp)
    three = context.get_constant(types.intp, 3)
    i = builder.select(builder.icmp_signed("<", i, context.get_constant(types.intp, 0)), builder.add(i, three), i)
    is0 = builder.icmp_signed("==", i, context.get_constant(types.intp, 0))
    is1 = builder.icmp_signed("==", i, context.get_constant(types.intp, 1))
    return builder.select(is0, x, builder.select(is1, y, z))


@njit(cache=True)
def as_vec3(a):
    """The Vec3 of a 3-vector (a Vec3 or a 1-D array of three)."""
    return vec3(a[0], a[1], a[2])


@njit(cache=True)
def load3(a, i):
    """The Vec3 a[i:i+3] of a packed array."""
    return vec3(a[i], a[i + 1], a[i + 2])


@njit(cache=True)
def store3(a, i, v):
    """a[i:i+3] = v."""
    a[i] = v[0]
    a[i + 1] = v[1]
    a[i + 2] = v[2]


@njit(cache=True)
def to_array(v):
    """A new float64 array of a 3-vector."""
    out = np.empty(3)
    store3(out, 0, v)
    return out


@njit(cache=True)
def add_x(v, dx):
    """v + dx e1 with v's y and z untouched (`v[0] += dx` of an array)."""
    return vec3(v[0] + dx, v[1], v[2])


@njit(cache=True)
def vdot(a, b):
    """aᵀb, summed left to right as geometry.dot3."""
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


@njit(cache=True)
def vcross(a, b):
    """a × b, as geometry.cross."""
    return vec3(a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


@njit(cache=True)
def vnorm(a):
    """|a|, as geometry.norm."""
    return math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])


@njit(cache=True)
def row3(M, i):
    """Row i of a 3×3 matrix (Rᵀe_{i+1}: M[i, :] without a view)."""
    return vec3(M[i, 0], M[i, 1], M[i, 2])


@njit(cache=True)
def rot(R, v):
    """R v of a 3×3 matrix, each row summed from 0.0 left to right as geometry.mat_vec."""
    return vec3(0.0 + R[0, 0] * v[0] + R[0, 1] * v[1] + R[0, 2] * v[2],
                0.0 + R[1, 0] * v[0] + R[1, 1] * v[1] + R[1, 2] * v[2],
                0.0 + R[2, 0] * v[0] + R[2, 1] * v[1] + R[2, 2] * v[2])


@njit(cache=True)
def rot_t(R, v):
    """Rᵀ v of a 3×3 matrix (NED to body for a rotation), as geometry.mat_t_vec."""
    return vec3(0.0 + R[0, 0] * v[0] + R[1, 0] * v[1] + R[2, 0] * v[2],
                0.0 + R[0, 1] * v[0] + R[1, 1] * v[1] + R[2, 1] * v[2],
                0.0 + R[0, 2] * v[0] + R[1, 2] * v[1] + R[2, 2] * v[2])


@njit(cache=True)
def finite3(v):
    """Every component a number."""
    return math.isfinite(v[0]) and math.isfinite(v[1]) and math.isfinite(v[2])

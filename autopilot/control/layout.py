"""Packed layouts: named fields laid end to end in one float64 array, offsets computed from the list.

The compiled control ticks take their parameters, state and diagnostics as flat float64 arrays
(numba unboxes one array in well under a µs, a tuple of NamedTuples in tens of µs). Each array
is declared once, as a `Layout` built from a field list (for parameters, from the NamedTuples'
own fields with `Layout.of`), and every reader and writer takes its offsets from it:

    STATE = Layout([("I", 3, "m"), ("I_dot", 3, "m/s"), ("phase", 1)])
    STATE.slice("I_dot")           # slice(3, 6), for Python writers
    _S = STATE.indices()           # at module level: _S.I_dot == slice(3, 6), _S.phase == 6
    S[_S.I_dot]                    # in compiled code: numba freezes module globals as constants
    STATE.pack({...}), STATE.unpack(x)

A layout declared in another file than the kernels that index it is safe to change: numba's
cache directory follows every kernel source (autopilot/__init__.py).
"""

from __future__ import annotations

import typing
from collections import namedtuple
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

VECTOR_SIZE = 3
"""Every np.ndarray field of the control laws' NamedTuples is a 3-vector (body or NED axes)."""

AXES = ("x", "y", "z")


@dataclass(frozen=True)
class Field:
    """One named block of a layout: `size` floats, or a nested `layout`.

    kind: how a scalar is stored and read back: float, bool (0/1), int, or a tuple of choices
    (a str stored as its index). columns/units: one per float (tick-log columns); by default
    `name` for a scalar, name_x/_y/_z for a 3-vector, name.sub for a nested layout.
    """

    name: str
    size: int = 1
    unit: str | tuple[str, ...] = ""
    kind: Any = float
    columns: tuple[str, ...] = ()
    layout: Layout | None = None

    def __post_init__(self):
        if self.layout is not None:
            object.__setattr__(self, "size", self.layout.size)
        if self.size < 1:
            raise ValueError(f"layout field {self.name!r}: size must be at least 1, got {self.size}")
        if not self.columns:
            object.__setattr__(self, "columns", self._default_columns())
        if len(self.columns) != self.size:
            raise ValueError(f"layout field {self.name!r}: {len(self.columns)} column names for {self.size} values")
        units = self.unit
        if isinstance(units, str):
            units = self.layout.units if self.layout is not None and not units else (units,) * self.size
        if len(units) != self.size:
            raise ValueError(f"layout field {self.name!r}: {len(units)} units for {self.size} values")
        object.__setattr__(self, "unit", tuple(units))

    def _default_columns(self) -> tuple[str, ...]:
        if self.layout is not None:
            return tuple(f"{self.name}.{c}" for c in self.layout.columns)
        if self.size == 1:
            return (self.name,)
        if self.size == len(AXES):
            return tuple(f"{self.name}_{a}" for a in AXES)
        return tuple(f"{self.name}_{i}" for i in range(self.size))


FieldSpec = Field | tuple


def _as_field(spec: FieldSpec) -> Field:
    if isinstance(spec, Field):
        return spec
    name, what, *rest = spec
    if isinstance(what, Layout):
        return Field(name, layout=what, unit=rest[0] if rest else "")
    return Field(name, int(what), *rest)


class Layout:
    """An ordered list of fields packed end to end; `cls` (a NamedTuple class) is what `unpack`
    rebuilds (a dict when None)."""

    def __init__(self, fields: Sequence[FieldSpec], cls: type | None = None):
        self.fields: tuple[Field, ...] = tuple(_as_field(f) for f in fields)
        self.cls = cls
        self._offsets: dict[str, int] = {}
        offset = 0
        for f in self.fields:
            if f.name in self._offsets:
                raise ValueError(f"layout field {f.name!r} is declared twice")
            self._offsets[f.name] = offset
            offset += f.size
        self.size = offset
        self.columns: tuple[str, ...] = tuple(c for f in self.fields for c in f.columns)
        self.units: tuple[str, ...] = tuple(u for f in self.fields for u in f.unit)

    @classmethod
    def of(cls, nt: type, choices: Mapping[str, tuple] | None = None) -> Layout:
        """The layout of a NamedTuple class from its own fields and type hints: a nested
        NamedTuple becomes a nested layout, np.ndarray a 3-vector, bool/int/float one float,
        a str one of `choices[name]`. Adding a field to the class adds it here."""
        hints = typing.get_type_hints(nt)
        choices = dict(choices or {})
        fields = []
        for name in nt._fields:
            hint = hints[name]
            if isinstance(hint, type) and issubclass(hint, tuple) and hasattr(hint, "_fields"):
                fields.append(Field(name, layout=Layout.of(hint)))
            elif hint is np.ndarray:
                fields.append(Field(name, VECTOR_SIZE))
            elif hint in (float, bool, int):
                fields.append(Field(name, 1, kind=hint))
            elif hint is str and name in choices:
                fields.append(Field(name, 1, kind=tuple(choices.pop(name))))
            else:
                raise TypeError(f"{nt.__name__}.{name}: a packed layout cannot hold a {hint!r} "
                                f"(a str needs its choices)")
        if choices:
            raise ValueError(f"{nt.__name__} has no str field {', '.join(choices)}")
        return cls(fields, nt)

    def __len__(self) -> int:
        return self.size

    def __repr__(self) -> str:
        return f"Layout({', '.join(f'{f.name}:{f.size}' for f in self.fields)})"

    # -- where each field lives ---------------------------------------------------------
    def field(self, name: str) -> Field:
        """The field at `name`; a dotted name ("join.phase") reaches into nested layouts."""
        return self._locate(name)[1]

    def offset(self, name: str) -> int:
        return self._locate(name)[0]

    def slice(self, name: str) -> slice:
        start, f = self._locate(name)
        return slice(start, start + f.size)

    def index(self, name: str) -> int | slice:
        """What compiled code indexes with: an int for a scalar, a slice for a block."""
        start, f = self._locate(name)
        return start if f.size == 1 and f.layout is None else slice(start, start + f.size)

    def indices(self, prefix: str | None = None):
        """A namedtuple of `index(f)` for every top-level field (of the nested layout at
        `prefix`, with offsets into the whole array), to bind at module level for kernels."""
        if prefix is None:
            base, fields = 0, self.fields
        else:
            base, f = self._locate(prefix)
            if f.layout is None:
                raise KeyError(f"layout field {prefix!r} is not a nested layout")
            fields = f.layout.fields
        names = [f.name for f in fields]
        values = []
        start = base
        for f in fields:
            values.append(start if f.size == 1 and f.layout is None else slice(start, start + f.size))
            start += f.size
        return namedtuple("Indices", names)(*values)

    def offsets(self, prefix: str | None = None):
        """A namedtuple of every top-level field's first position (of the nested layout at
        `prefix`, into the whole array): where vec3.load3 and store3 read and write a block."""
        idx = self.indices(prefix)
        return type(idx)(*(i.start if isinstance(i, slice) else i for i in idx))

    def column(self, name: str) -> int:
        """Position of the column `name` (one float) in the array."""
        try:
            return self.columns.index(name)
        except ValueError:
            raise KeyError(f"no column {name!r} in {self!r}") from None

    def _locate(self, name: str) -> tuple[int, Field]:
        head, _, rest = name.partition(".")
        if head not in self._offsets:
            raise KeyError(f"no field {head!r} in {self!r}")
        f = self.fields[list(self._offsets).index(head)]
        start = self._offsets[head]
        if not rest:
            return start, f
        if f.layout is None:
            raise KeyError(f"layout field {head!r} has no sub-field {rest!r}")
        sub_start, sub = f.layout._locate(rest)
        return start + sub_start, sub

    # -- pack and unpack (Python side) --------------------------------------------------
    def pack(self, values: Any, out: np.ndarray | None = None) -> np.ndarray:
        """One float64 array of `values` (a NamedTuple, an object or a mapping by field name)."""
        x = np.empty(self.size) if out is None else out
        start = 0
        for f in self.fields:
            v = values[f.name] if isinstance(values, Mapping) else getattr(values, f.name)
            if f.layout is not None:
                f.layout.pack(v, x[start:start + f.size])
            elif f.size == 1:
                x[start] = _encode(f, v)
            else:
                a = np.asarray(v, dtype=np.float64)
                if a.shape != (f.size,):
                    raise ValueError(f"layout field {f.name!r} holds {f.size} values, got shape {a.shape}")
                x[start:start + f.size] = a
            start += f.size
        return x

    def unpack(self, x: np.ndarray):
        """The values of a packed array: `cls(**fields)`, or a dict of them."""
        if len(x) != self.size:
            raise ValueError(f"{self!r} packs {self.size} values, got an array of {len(x)}")
        out = {}
        start = 0
        for f in self.fields:
            block = x[start:start + f.size]
            if f.layout is not None:
                out[f.name] = f.layout.unpack(block)
            elif f.size == 1:
                out[f.name] = _decode(f, block[0])
            else:
                out[f.name] = np.array(block, dtype=np.float64)
            start += f.size
        return self.cls(**out) if self.cls is not None else out


def _encode(f: Field, v) -> float:
    if isinstance(f.kind, tuple):
        if v not in f.kind:
            raise ValueError(f"layout field {f.name!r}: {v!r} is not one of {', '.join(map(str, f.kind))}")
        return float(f.kind.index(v))
    return float(v)


def _decode(f: Field, v: float):
    if isinstance(f.kind, tuple):
        return f.kind[int(v)]
    if f.kind is bool:
        return bool(v != 0.0)
    if f.kind is int:
        return int(v)
    return float(v)

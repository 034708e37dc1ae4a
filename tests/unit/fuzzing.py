"""What the fuzz tests (tests/unit/test_fuzz_*.py) share: the budgets, the hang watchdog, and
hypothesis strategies for MAVLink messages built from pymavlink's own field table.

Budgets are hypothesis settings profiles, chosen by the environment variable AUV_FUZZ_PROFILE:

- ``ci`` (the default): a few dozen to a few hundred cases per test, derandomized (the same
  cases on every run: the suite stays deterministic), no example database, no deadline (a
  loaded CI machine must not fail a test for being slow; the watchdog below still catches a hang);
- ``fuzz``: AUV_FUZZ_EXAMPLES cases per test (10⁵ by default), random, a 2 s deadline per
  case (a pathologically slow input fails as DeadlineExceeded), the failing case printed as a
  reproduction blob. The command and its figures are in docs/RELIABILITY.md, "Fuzzing".

Every case also runs under `watchdog`: a case still running after HANG_S seconds raises `Hang`
(SIGALRM), so a hang is a failure with its input, never a stuck test run.
"""

from __future__ import annotations

import contextlib
import functools
import math
import os
import signal
from datetime import timedelta

from hypothesis import HealthCheck, currently_in_test_context, event, settings
from hypothesis import strategies as st

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as M  # noqa: E402

PROFILE = os.environ.get("AUV_FUZZ_PROFILE", "ci")
FUZZ_EXAMPLES = int(float(os.environ.get("AUV_FUZZ_EXAMPLES", "1e5")))
HANG_S = 10.0

settings.register_profile("ci", derandomize=True, database=None, deadline=None, print_blob=False,
                          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
settings.register_profile("fuzz", derandomize=False, database=None, deadline=timedelta(seconds=2),
                          print_blob=True, max_examples=FUZZ_EXAMPLES,
                          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
if PROFILE not in ("ci", "fuzz"):
    raise RuntimeError(f"AUV_FUZZ_PROFILE must be 'ci' or 'fuzz', got {PROFILE!r}")
settings.load_profile(PROFILE)


def budget(ci: int, **kwargs) -> settings:
    """The settings of one fuzz test: `ci` cases in CI, FUZZ_EXAMPLES under the fuzz profile."""
    return settings(max_examples=ci if PROFILE == "ci" else FUZZ_EXAMPLES, **kwargs)


def note(what: str) -> None:
    """A statistics event (--hypothesis-show-statistics); nothing when a case is replayed by hand."""
    if currently_in_test_context():
        event(what)


class Hang(Exception):
    """A case ran longer than HANG_S seconds."""


@contextlib.contextmanager
def watchdog(seconds: float = HANG_S):
    """Raise Hang in the main thread if the block runs longer than `seconds`."""
    def expired(signum, frame):
        raise Hang(f"a single case ran longer than {seconds:g} s: a hang")

    previous = signal.signal(signal.SIGALRM, expired)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0.0)
        signal.signal(signal.SIGALRM, previous)


def guarded(test):
    """Decorator (under @given): each case runs under the watchdog."""
    @functools.wraps(test)
    def run(*args, **kwargs):
        with watchdog():
            return test(*args, **kwargs)
    return run


# -- MAVLink ------------------------------------------------------------------------------------
GCS = (255, 190)
VEHICLE = (1, 1)


def wire(msg, src=GCS) -> object:
    """`msg` through a real MAVLink 2 encode and decode, as a link hands it over (source ids set)."""
    buf = msg.pack(M.MAVLink(None, srcSystem=src[0], srcComponent=src[1]))
    return M.MAVLink(None).decode(bytearray(buf))


def packs(msg) -> bytes:
    """What a link would do with a reply: pack it (struct.error or ValueError if a field cannot go on the wire)."""
    return msg.pack(M.MAVLink(None, srcSystem=VEHICLE[0], srcComponent=VEHICLE[1]))


#: float32 values with the interesting ones often: NaN, ±inf, ±0, huge, tiny, ±1.
floats32 = st.one_of(
    st.sampled_from([math.nan, math.inf, -math.inf, 0.0, -0.0, 1.0, -1.0, 0.5, 3.4e38, -3.4e38, 1e-45, 65535.0,
                     2.0 ** 31, -(2.0 ** 31), 1e7, -1e7]),
    st.floats(width=32),
)

_INT_RANGES = {"int8_t": (-2 ** 7, 2 ** 7 - 1), "uint8_t": (0, 2 ** 8 - 1), "int16_t": (-2 ** 15, 2 ** 15 - 1),
               "uint16_t": (0, 2 ** 16 - 1), "int32_t": (-2 ** 31, 2 ** 31 - 1), "uint32_t": (0, 2 ** 32 - 1),
               "int64_t": (-2 ** 63, 2 ** 63 - 1), "uint64_t": (0, 2 ** 64 - 1)}


@functools.cache
def integers_of(kind: str) -> st.SearchStrategy[int]:
    """Any value of a MAVLink integer type, its ends and small values often."""
    lo, hi = _INT_RANGES[kind]
    return st.one_of(st.sampled_from(sorted({lo, hi, 0, 1, min(hi, 2), max(lo, -1)})), st.integers(lo, hi))


@functools.cache
def field_values(kind: str, length: int) -> st.SearchStrategy:
    """Any value pymavlink can pack into a field of type `kind` (an array when `length`)."""
    if kind == "char":
        return st.binary(max_size=length or 1)
    scalar = floats32 if kind == "float" else st.floats(allow_nan=True) if kind == "double" else integers_of(kind)
    if length:
        return st.lists(scalar, min_size=length, max_size=length)
    return scalar


def messages(cls, **fixed) -> st.SearchStrategy:
    """Messages of pymavlink class `cls` with every field arbitrary (within its wire type) except `fixed`.

    The same arguments give the same strategy object: a test that picks a class per case
    (`sampled_from(classes).flatmap(messages)`) would otherwise build and validate a strategy of
    every field each case, which was most of the slowest targets' time. Unhashable fixed values
    get a strategy of their own."""
    key = tuple(sorted(fixed.items()))
    try:
        hash(key)
    except TypeError:
        return _messages(cls, key)
    return _cached_messages(cls, key)


def _messages(cls, fixed: tuple) -> st.SearchStrategy:
    fixed = dict(fixed)
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths))     # array_lengths go in wire order
    fields = {}
    for name, kind in zip(cls.fieldnames, cls.fieldtypes):
        fields[name] = st.just(fixed[name]) if name in fixed else field_values(kind, lengths[name])
    return st.fixed_dictionaries(fields).map(lambda values: cls(**values))


_cached_messages = functools.cache(_messages)


#: a source (system, component): a ground station's, the vehicle's own, or any.
sources = st.one_of(st.sampled_from([GCS, (250, 1), (1, 1), (0, 0)]),
                    st.tuples(st.integers(0, 255), st.integers(0, 255)))
#: a target (system, component): ours, broadcast, or another vehicle.
targets = st.one_of(st.sampled_from([(1, 1), (0, 0), (1, 0), (0, 1)]),
                    st.tuples(st.integers(0, 255), st.integers(0, 255)))

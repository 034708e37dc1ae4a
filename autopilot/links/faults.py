"""A seeded fault injector for the vehicle bus: what one end sends is lost, duplicated,
reordered, delayed and corrupted on purpose (docs/sim-link.md, "Faults").

    auv-sim run --faults loss=0.3,delay_ms=50,jitter_ms=20,seed=7 ...
    auv-autopilot --faults corrupt=0.01,duplicate=0.05 ...

It works on the encoded bytes, between a transport's encoder and its wire, so both transports
get the same faults and a corrupted MAVLink frame meets pymavlink's CRC, a corrupted Zenoh
payload the payload's CRC-32. Every decision for a frame is drawn from a generator seeded with
(seed, the frame's time stamp, how often this end has sent that frame), so a lockstep run
gets the same faults on every repeat, however the wall clock paces the re-sends.

Delays are kept by one timer thread per injector; a delayed payload is handed to the wire from
it (the transports' wire writes are thread-safe for this: see `FaultyWire.send`).
"""

from __future__ import annotations

import argparse
import heapq
import random
import threading
import time
from dataclasses import dataclass, fields
from typing import Callable

REORDER_HOLD_S = 0.2        # a payload held back for reordering goes out at most this late
MAX_DELAY_MS = 3_600_000.0  # an hour: beyond any link worth simulating, well within what a timer can wait


@dataclass(frozen=True)
class FaultSpec:
    """Probabilities per sent frame, and the delay (ms) and its uniform jitter (±ms); jitter
    never reorders (a payload waits for the one before it), only `reorder` does."""

    loss: float = 0.0
    duplicate: float = 0.0
    reorder: float = 0.0
    delay_ms: float = 0.0
    jitter_ms: float = 0.0
    corrupt: float = 0.0
    seed: int = 0

    @classmethod
    def parse(cls, text: str) -> "FaultSpec":
        """'loss=0.3,duplicate=0.05,reorder=0.05,delay_ms=50,jitter_ms=20,corrupt=0.01,seed=7'
        (any subset); ValueError naming the part that is wrong."""
        names = {f.name for f in fields(cls)}
        values: dict[str, float | int] = {}
        for part in (p.strip() for p in text.split(",") if p.strip()):
            key, sep, raw = part.partition("=")
            key = key.strip()
            if not sep or key not in names:
                raise ValueError(f"fault {part!r}: expected NAME=VALUE with NAME one of {', '.join(sorted(names))}")
            if key in values:
                raise ValueError(f"fault {key!r} given twice")
            try:
                values[key] = int(raw) if key == "seed" else float(raw)
            except ValueError:
                raise ValueError(f"fault {key}={raw.strip()!r}: not a number") from None
        spec = cls(**values)
        for key in ("loss", "duplicate", "reorder", "corrupt"):
            if not 0.0 <= getattr(spec, key) <= 1.0:
                raise ValueError(f"fault {key}={getattr(spec, key):g}: a probability must be in [0, 1]")
        if not 0.0 <= spec.delay_ms <= MAX_DELAY_MS or not 0.0 <= spec.jitter_ms <= spec.delay_ms:
            raise ValueError(f"fault delay_ms={spec.delay_ms:g}, jitter_ms={spec.jitter_ms:g}: "
                             f"need 0 <= delay_ms <= {MAX_DELAY_MS:g} and 0 <= jitter_ms <= delay_ms")
        return spec

    @property
    def active(self) -> bool:
        return any(getattr(self, k) > 0 for k in ("loss", "duplicate", "reorder", "delay_ms", "corrupt"))

    def __str__(self) -> str:
        """The spec as `parse` reads it back identically (the seed in full, each float exactly)."""
        return ",".join(f"{f.name}={_exact(getattr(self, f.name))}" for f in fields(self) if getattr(self, f.name))


def _exact(value: float | int) -> str:
    if isinstance(value, int):
        return str(value)
    short = f"{value:g}"
    return short if float(short) == value else repr(value)


def fault_spec(text: str) -> FaultSpec:
    """argparse type of --faults: a clear message naming the part that is wrong."""
    try:
        return FaultSpec.parse(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


FAULTS_HELP = ("inject faults into what this end sends on the vehicle bus, e.g. "
               "loss=0.3,duplicate=0.05,reorder=0.05,delay_ms=50,jitter_ms=20,corrupt=0.01,seed=7 "
               "(any subset; docs/sim-link.md, \"Faults\")")

FAULT_COUNTERS = ("lost", "duplicated", "reordered", "delayed", "corrupted")


class FaultyWire:
    """Between an encoder and a wire: `send(key, payload)` passes `payload` to `wire`, perhaps
    not at all, twice, later, after the next one, or with bits flipped. `key` identifies the
    frame (its time stamp). Counts in `stats` (FAULT_COUNTERS, prefixed "fault_")."""

    def __init__(self, spec: FaultSpec, wire: Callable[[bytes], None], stats: dict[str, int]):
        self.spec, self._wire, self.stats = spec, wire, stats
        for name in FAULT_COUNTERS:
            stats.setdefault(f"fault_{name}", 0)
        self._sent: dict[int, int] = {}            # frame key → times this end has sent it
        self._held: tuple[float, bytes] | None = None   # (deadline, payload) held back to reorder
        self._lock = threading.Lock()              # one wire write at a time (caller or timer)
        self._timer = _Timer(self._emit) if spec.delay_ms > 0 or spec.reorder > 0 else None
        self._last_due = 0.0                       # monotonic time the latest delayed payload goes out

    def _rng(self, key: int) -> random.Random:
        n = self._sent.get(key, 0)
        self._sent[key] = n + 1
        if len(self._sent) > 4096:                 # only recent frames are re-sent
            for old in sorted(self._sent)[:2048]:
                del self._sent[old]
        return random.Random(hash((self.spec.seed, key, n)))

    def send(self, key: int, payload: bytes) -> None:
        spec = self.spec
        rng = self._rng(key)
        loss, dup, reorder, corrupt, jitter = rng.random(), rng.random(), rng.random(), rng.random(), rng.random()
        if loss < spec.loss:
            self.stats["fault_lost"] += 1
            return
        if corrupt < spec.corrupt:
            payload = _flip_bits(payload, rng)
            self.stats["fault_corrupted"] += 1
        copies = 2 if dup < spec.duplicate else 1
        if copies == 2:
            self.stats["fault_duplicated"] += 1
        delay = (spec.delay_ms + spec.jitter_ms * (2.0 * jitter - 1.0)) * 1e-3
        for _ in range(copies):
            if reorder < spec.reorder and self._hold(payload, delay):
                continue
            if delay > 0:
                self.stats["fault_delayed"] += 1
                # a link's queue varies the latency but keeps the order: a payload never goes out
                # before one sent earlier (reordering is `reorder`'s alone)
                self._last_due = max(time.monotonic() + delay, self._last_due)
                self._timer.at(self._last_due, payload)
            else:
                self._emit(payload)

    def _hold(self, payload: bytes, delay: float) -> bool:
        """Keep `payload` back until the next one has gone out (or REORDER_HOLD_S); False if
        another is held already."""
        with self._lock:
            if self._held is not None:
                return False
            deadline = time.monotonic() + max(delay, 0.0) + REORDER_HOLD_S
            self._held = (deadline, payload)
        self.stats["fault_reordered"] += 1
        self._timer.at(deadline, None)
        return True

    def _emit(self, payload: bytes | None) -> None:
        """Hand a payload to the wire (None: only the held one, if its time has come); a held
        payload goes out right after the next one, which overtakes it."""
        with self._lock:
            if payload is not None:
                self._wire(payload)
            held = self._held
            if held is not None and (payload is not None or time.monotonic() >= held[0]):
                self._held = None
                self._wire(held[1])

    def close(self) -> None:
        if self._timer is not None:
            self._timer.close()


def _flip_bits(payload: bytes, rng: random.Random) -> bytes:
    """One to three bits flipped anywhere in the encoded frame."""
    data = bytearray(payload)
    for _ in range(rng.randint(1, 3)):
        bit = rng.randrange(len(data) * 8)
        data[bit // 8] ^= 1 << (bit % 8)
    return bytes(data)


class _Timer:
    """One thread that calls `emit(payload)` at each scheduled time, in time order."""

    def __init__(self, emit: Callable[[bytes | None], None]):
        self._emit = emit
        self._heap: list[tuple[float, int, bytes | None]] = []
        self._n = 0
        self._cond = threading.Condition()
        self._closed = False
        self._thread = threading.Thread(target=self._run, name="vehicle-bus faults", daemon=True)
        self._thread.start()

    def at(self, when: float, payload: bytes | None) -> None:
        with self._cond:
            self._n += 1
            heapq.heappush(self._heap, (when, self._n, payload))
            self._cond.notify()

    def _run(self) -> None:
        while True:
            with self._cond:
                while not self._closed and (not self._heap or self._heap[0][0] > time.monotonic()):
                    self._cond.wait(None if not self._heap else max(0.0, self._heap[0][0] - time.monotonic()))
                if self._closed:
                    return
                _, _, payload = heapq.heappop(self._heap)
            try:
                self._emit(payload)
            except OSError:
                pass                              # the link went away meanwhile: as a lost frame

    def close(self) -> None:
        with self._cond:
            self._closed = True
            self._cond.notify()
        self._thread.join(timeout=1.0)

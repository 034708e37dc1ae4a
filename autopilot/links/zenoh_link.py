"""Vehicle bus over Eclipse Zenoh: peer mode, explicit endpoints, multicast scouting off.

The vehicle (simulator or a real vehicle's bus adapter) LISTENS on the endpoint, the
autopilot CONNECTS to it; the connecting side retries in the background until the
listener exists, and reconnects when a restarted vehicle listens again.

Key expressions, per vehicle id N:
    auv/N/state      StateFrame, published by the vehicle
    auv/N/actuators  ActuatorFrame, published by the autopilot

Payloads are packed little-endian structs (no Zenoh encoding metadata is relied on), sealed
by a CRC-32 (zlib's) of the bytes before it; offsets in bytes, all floats IEEE-754 float64:

StateFrame, 124 bytes, struct "<BBB5xq13d" + u32 CRC:
     0  u8      version = 2
     1  u8      epoch (0-255)
     2  u8      flags: bit 0 = lockstep; other bits must be 0
     3  5 B     padding, zero
     8  i64     time_usec, µs
    16  3 f64   xi, m, NED position
    40  4 f64   q (w, x, y, z), body->NED
    72  3 f64   V, m/s, body FRD
    96  3 f64   Omega, rad/s, body FRD
   120  u32     CRC-32 of bytes 0–119

ActuatorFrame, 52 bytes, struct "<BB6xq4d" + u32 CRC:
     0  u8      version = 2
     1  u8      flags: bit 0 = armed; other bits must be 0
     2  6 B     padding, zero
     8  i64     time_usec, µs (the StateFrame.time_usec this answers)
    16  f64     thrust, T / T_max
    24  3 f64   torque, Γ_i / Γ_max,i, body FRD
    48  u32     CRC-32 of bytes 0–47

ActuatorFrame of a finned vehicle (with outputs), 148 bytes, struct "<BB6xq16d" + u32 CRC:
     0  u8      version = 2
     1  u8      flags: bit 0 = armed, bit 1 = channels (set); other bits must be 0
     2  6 B     padding, zero
     8  i64     time_usec, µs
    16  16 f64  the output channels, normalised (docs/sim-link.md, "Actuator channels")
   144  u32     CRC-32 of bytes 0–143

A payload of the wrong size or CRC, an unknown version or flag bit, or a non-finite float is
dropped and counted in `stats` (see docs/zenoh-link.md). Received frames go into a
bounded queue; one byte per queued frame is written to a socket pair so that
`fileno()` is readable exactly while `recv` has data (asyncio's add_reader). Busy-polled
(`busy_poll`), samples wait in Zenoh's ring channel and recv takes them in a spin instead.
"""

from __future__ import annotations

import collections
import errno
import json
import math
import os
import re
import select
import socket
import stat
import struct
import threading
import time
import zlib

import numpy as np
import zenoh

from autopilot.frames import ActuatorFrame, StateFrame
from autopilot.links.faults import FaultSpec, FaultyWire
from autopilot.links.vehicle_bus import PollWindow, Transport

VERSION = 2
STATE_STRUCT = struct.Struct("<BBB5xq13d")
ACTUATOR_STRUCT = struct.Struct("<BB6xq4d")
CHANNELS_STRUCT = struct.Struct("<BB6xq16d")
CRC_STRUCT = struct.Struct("<I")
STATE_FLAG_LOCKSTEP = 0x01
ACTUATOR_FLAG_ARMED = 0x01
ACTUATOR_FLAG_CHANNELS = 0x02
QUEUE_LENGTH = 256          # frames; the oldest is dropped (and counted) when full
CONNECT_RETRY_INIT_MS = 50  # first reconnect attempt after a failed connect
CONNECT_RETRY_MAX_MS = 500  # so a late or restarted vehicle is found within about 0.5 s
SEND_BLOCK_MAX_US = 1_000_000  # a send blocked this long by a peer that stopped reading closes the link
# Zenoh's low-latency unicast transport (which needs QoS off): a sample is written to the link
# by the thread that puts it, not queued for Zenoh's TX pipeline. Negotiated: a peer without
# it still connects, on the ordinary transport.
LOW_LATENCY = (("transport/unicast/lowlatency", "true"), ("transport/unicast/qos/enabled", "false"))
# Zenoh's RX runtime has two worker threads by default; with one, a sample is read off the
# link and delivered by the same thread instead of being handed between the two. Together with
# LOW_LATENCY this halves a lockstep round trip (docs/BENCHMARKS.md, "Zenoh's own threads").
# Read by Zenoh once per process, when its first link comes up; a value the user set wins.
ZENOH_RUNTIME = "(rx: (worker_threads: 1))"

_ENDPOINT = re.compile(r"^[a-z][a-z0-9-]*/\S+$")


def seal(body: bytes) -> bytes:
    """`body` with its CRC-32 appended: a flipped bit anywhere makes the payload malformed."""
    return body + CRC_STRUCT.pack(zlib.crc32(body))


def _floats(v) -> list:
    """A vector's values as Python floats (float64): what struct packs fastest."""
    return np.asarray(v, dtype=np.float64).tolist()


def encode_state(frame: StateFrame) -> bytes:
    """StateFrame -> 124-byte payload (layout in the module docstring)."""
    return seal(STATE_STRUCT.pack(
        VERSION, frame.epoch, STATE_FLAG_LOCKSTEP if frame.lockstep else 0, frame.time_usec,
        *_floats(frame.xi), *_floats(frame.q), *_floats(frame.V), *_floats(frame.Omega)))


def encode_actuators(frame: ActuatorFrame) -> bytes:
    """ActuatorFrame -> 52-byte payload, or 148 bytes with output channels (module docstring)."""
    armed = ACTUATOR_FLAG_ARMED if frame.armed else 0
    if frame.outputs is not None:
        return seal(CHANNELS_STRUCT.pack(VERSION, armed | ACTUATOR_FLAG_CHANNELS, frame.time_usec,
                                         *frame.channels))
    return seal(ACTUATOR_STRUCT.pack(VERSION, armed, frame.time_usec, float(frame.thrust), *_floats(frame.torque)))


class MalformedPayload(ValueError):
    """A payload that does not follow the layout; `reason` names the stats counter."""

    def __init__(self, reason: str, message: str):
        super().__init__(message)
        self.reason = reason


def _check_header(data: bytes, layout: struct.Struct, what: str, allowed_flags: int) -> tuple:
    size = layout.size + CRC_STRUCT.size
    if len(data) != size:
        raise MalformedPayload("malformed_size", f"{what} payload is {len(data)} bytes, expected {size}")
    body = data[:layout.size]
    if CRC_STRUCT.unpack_from(data, layout.size)[0] != zlib.crc32(body):
        raise MalformedPayload("malformed_crc", f"{what} payload fails its CRC-32")
    fields = layout.unpack(body)
    if fields[0] != VERSION:
        raise MalformedPayload("malformed_version", f"{what} payload version {fields[0]}, expected {VERSION}")
    flags = fields[2] if what == "state" else fields[1]
    if flags & ~allowed_flags:
        raise MalformedPayload("malformed_flags", f"{what} payload has unknown flag bits 0x{flags:02x}")
    return fields


def decode_state(data: bytes) -> StateFrame:
    """124-byte payload -> StateFrame; raises MalformedPayload."""
    _, epoch, flags, time_usec, *f = _check_header(data, STATE_STRUCT, "state", STATE_FLAG_LOCKSTEP)
    if not all(math.isfinite(x) for x in f):
        raise MalformedPayload("malformed_nonfinite", "state payload has a non-finite value")
    a = np.array(f, dtype=np.float64)
    return StateFrame(time_usec=time_usec, epoch=epoch, xi=a[0:3], q=a[3:7], V=a[7:10],
                      Omega=a[10:13], lockstep=bool(flags & STATE_FLAG_LOCKSTEP))


def decode_actuators(data: bytes) -> ActuatorFrame:
    """52- or 148-byte payload -> ActuatorFrame; raises MalformedPayload."""
    channels = len(data) == CHANNELS_STRUCT.size + CRC_STRUCT.size
    layout = CHANNELS_STRUCT if channels else ACTUATOR_STRUCT
    allowed = ACTUATOR_FLAG_ARMED | (ACTUATOR_FLAG_CHANNELS if channels else 0)
    _, flags, time_usec, *f = _check_header(data, layout, "actuators", allowed)
    if channels and not flags & ACTUATOR_FLAG_CHANNELS:
        raise MalformedPayload("malformed_flags", "a 148-byte actuators payload must set the channels flag")
    if not all(math.isfinite(x) for x in f):
        raise MalformedPayload("malformed_nonfinite", "actuators payload has a non-finite value")
    return ActuatorFrame(time_usec=time_usec, thrust=f[0], torque=np.array(f[1:4], dtype=np.float64),
                         armed=bool(flags & ACTUATOR_FLAG_ARMED),
                         outputs=np.array(f, dtype=np.float64) if channels else None)


def key_expressions(vehicle_id: int) -> tuple[str, str]:
    """(state key, actuators key) for one vehicle."""
    return f"auv/{vehicle_id}/state", f"auv/{vehicle_id}/actuators"


class ZenohConfigError(ValueError):
    """A --zenoh-config file that cannot be used (the message names the file and the key)."""


# Files a Zenoh configuration may name for authentication (docs/zenoh-link.md, "Authentication"),
# and those that hold a secret: readable by their owner only, as ssh demands of a private key.
CREDENTIAL_FILES = ("transport/auth/usrpwd/dictionary_file", "transport/link/tls/root_ca_certificate",
                    "transport/link/tls/listen_certificate", "transport/link/tls/listen_private_key",
                    "transport/link/tls/connect_certificate", "transport/link/tls/connect_private_key")
SECRET_FILES = frozenset({"transport/auth/usrpwd/dictionary_file", "transport/link/tls/listen_private_key",
                          "transport/link/tls/connect_private_key"})


def _private(path: str) -> bool:
    return not os.stat(path).st_mode & (stat.S_IRWXG | stat.S_IRWXO)


def load_zenoh_config(path: str | os.PathLike) -> zenoh.Config:
    """Zenoh's own configuration file (JSON5), checked: Zenoh's parser names a bad key and its
    line; every credential file it names must be readable, the secret ones and a file holding a
    password by their owner only. ZenohConfigError otherwise."""
    path = os.fspath(path)
    try:
        with open(path, "rb"):
            pass
        config = zenoh.Config.from_file(path)
    except OSError as exc:
        raise ZenohConfigError(f"{path}: cannot read the Zenoh configuration ({exc.strerror or exc})") from None
    except zenoh.ZError as exc:
        raise ZenohConfigError(f"{path}: not a valid Zenoh configuration: {str(exc).split(' at /')[0]}") from None
    for key in CREDENTIAL_FILES:
        name = json.loads(config.get_json(key))
        if not name:
            continue
        try:
            with open(name, "rb"):
                pass
        except OSError as exc:
            raise ZenohConfigError(f"{path}: {key} = {name!r} cannot be read ({exc.strerror or exc})") from None
        if key in SECRET_FILES and not _private(name):
            raise ZenohConfigError(f"{path}: {key} = {name!r} is readable by others; chmod 600 {name}")
    if json.loads(config.get_json("transport/auth/usrpwd/password")) and not _private(path):
        raise ZenohConfigError(f"{path} holds a password and is readable by others; chmod 600 {path}")
    return config


def open_session(config: zenoh.Config) -> zenoh.Session:
    """zenoh.open, with the vehicle bus's runtime (ZENOH_RUNTIME) unless the environment names
    one. Zenoh panics on a ZENOH_RUNTIME it cannot parse: that is an OSError naming it."""
    runtime = os.environ.setdefault("ZENOH_RUNTIME", ZENOH_RUNTIME)
    try:
        return zenoh.open(config)
    except BaseException as exc:    # pyo3's PanicException is not an Exception
        if type(exc).__name__ != "PanicException":
            raise
        raise OSError(f"Zenoh would not start with ZENOH_RUNTIME={runtime!r} from the environment (it takes "
                      f"RON such as {ZENOH_RUNTIME!r}): {str(exc).splitlines()[0][:200]}") from None


def session_config(url: str, role: str, base: str | os.PathLike | None = None) -> zenoh.Config:
    """Peer-mode config with only the given endpoint: listen (vehicle) or connect (autopilot),
    laid over the Zenoh configuration file `base` (authentication, TLS) when given: mode,
    scouting, endpoints and the low-latency transport are always ours."""
    config = load_zenoh_config(base) if base is not None else zenoh.Config()
    config.insert_json5("mode", '"peer"')
    config.insert_json5("scouting/multicast/enabled", "false")
    config.insert_json5("scouting/gossip/enabled", "false")
    config.insert_json5("scouting/delay", "0")  # nothing to scout: do not wait in open()
    # BLOCK, not DROP: DROP discards a frame when Zenoh's TX thread is late by 1 ms (seen on a
    # loaded machine); a send blocks only while the peer stops reading, at most this long.
    config.insert_json5("transport/link/tx/queue/congestion_control/block/wait_before_close",
                        str(SEND_BLOCK_MAX_US))
    for key, value in LOW_LATENCY:
        config.insert_json5(key, value)
    if role == "vehicle":
        config.insert_json5("listen/endpoints", json.dumps([url]))
        config.insert_json5("connect/endpoints", "[]")
    else:
        config.insert_json5("listen/endpoints", "[]")
        config.insert_json5("connect/endpoints", json.dumps([url]))
        config.insert_json5("connect/timeout_ms", "-1")          # keep retrying in the background
        config.insert_json5("connect/exit_on_failure", "false")  # open() returns at once
        config.insert_json5("connect/retry", json.dumps({
            "period_init_ms": CONNECT_RETRY_INIT_MS, "period_max_ms": CONNECT_RETRY_MAX_MS,
            "period_increase_factor": 2}))
    return config


class ZenohTransport(Transport):
    """One end of the vehicle bus over Zenoh; `role` is "vehicle" or "autopilot"."""

    def __init__(self, url: str, role: str, vehicle_id: int = 1, faults: FaultSpec | None = None,
                 zenoh_config: str | os.PathLike | None = None, busy_poll: bool = False,
                 poll_window: float = 0.0):
        """`busy_poll`: samples wait in Zenoh's own ring channel and recv takes them from there
        in a spin (one core): no Python callback on Zenoh's thread, no wake-up through the
        socket pair; fileno() is then None (nothing to watch). `poll_window` (s): samples wait
        in the ring channel too and recv polls it for at most this long; only then does a
        reader thread take the next sample from the channel and wake the socket pair with it
        (`before_wait`), so a frame caught in the window crosses no thread of ours."""
        if role not in ("vehicle", "autopilot"):
            raise ValueError(f"Zenoh link role must be 'vehicle' or 'autopilot', not {role!r}")
        if not isinstance(vehicle_id, int) or vehicle_id < 0:
            raise ValueError(f"vehicle_id must be a non-negative integer, not {vehicle_id!r}")
        if not _ENDPOINT.match(url):
            raise ValueError(f"Zenoh endpoint {url!r} is not of the form <proto>/<address>, "
                             "e.g. tcp/127.0.0.1:7447")
        self.url, self.role, self.vehicle_id = url, role, vehicle_id
        self.stats = {"tx": 0, "rx": 0, "malformed": 0, "malformed_size": 0, "malformed_crc": 0,
                      "malformed_version": 0, "malformed_flags": 0, "malformed_nonfinite": 0, "queue_overflow": 0,
                      "woken": 0}     # frames handed over through the socket pair (not taken in a window)
        state_key, actuators_key = key_expressions(vehicle_id)
        if role == "vehicle":
            pub_key, sub_key, self._decode = state_key, actuators_key, decode_actuators
        else:
            pub_key, sub_key, self._decode = actuators_key, state_key, decode_state
        self._lock = threading.Lock()
        self._queue: collections.deque = collections.deque()
        self._closed = False
        self._armed = self._reading = False     # poll-window mode: reader thread asked to read / inside recv
        self._rsock, self._wsock = socket.socketpair()
        self._rsock.setblocking(False)
        self._wsock.setblocking(False)
        try:
            config = session_config(url, role, zenoh_config)
        except ZenohConfigError:
            self._rsock.close()
            self._wsock.close()
            raise
        try:
            self._session = open_session(config)
        except zenoh.ZError as e:
            self._rsock.close()
            self._wsock.close()
            if "Address already in use" in str(e):
                raise OSError(errno.EADDRINUSE, f"Zenoh vehicle link cannot listen on {url}: address already "
                              "in use (is another simulator or vehicle bus running on it?)") from e
            raise OSError(f"could not open the Zenoh {role} link on {url}: {e}") from e
        self._publisher = self._session.declare_publisher(
            pub_key, express=True, congestion_control=zenoh.CongestionControl.BLOCK)
        self.busy_poll = busy_poll
        self._window = PollWindow(poll_window) if poll_window > 0.0 and not busy_poll else None
        if busy_poll or self._window is not None:
            self._subscriber = self._session.declare_subscriber(sub_key, zenoh.handlers.RingChannel(QUEUE_LENGTH))
        else:
            self._subscriber = self._session.declare_subscriber(sub_key, self._on_sample)
        self._reader: threading.Thread | None = None
        if self._window is not None:
            self._wake = threading.Condition(self._lock)
            self._armed = True          # until the owner first polls, as if it slept
            self._reader = threading.Thread(target=self._read_when_armed, name=f"zenoh-{role}-reader", daemon=True)
            self._reader.start()
        self._faults = FaultyWire(faults, self._put, self.stats) if faults is not None and faults.active else None

    def _on_sample(self, sample: zenoh.Sample) -> None:
        """Zenoh thread: decode, queue, and wake the reader with one byte per queued frame."""
        self._deliver(sample.payload.to_bytes())

    def _deliver(self, payload: bytes) -> None:
        try:
            frame = self._decode(payload)
        except MalformedPayload as e:
            with self._lock:
                self.stats["malformed"] += 1
                self.stats[e.reason] += 1
            return
        with self._lock:
            self._reading = False   # with the frame queued: a poll of the channel now takes the next one
            if self._closed:
                return
            self.stats["rx"] += 1
            self.stats["woken"] += 1
            if len(self._queue) >= QUEUE_LENGTH:
                self._queue.popleft()  # its wake-up byte now stands for the new frame
                self._queue.append(frame)
                self.stats["queue_overflow"] += 1
                return
            self._queue.append(frame)
            self._wsock.send(b"\0")

    def send(self, frame: StateFrame | ActuatorFrame) -> None:
        if self.role == "vehicle":
            if not isinstance(frame, StateFrame):
                raise TypeError(f"the vehicle end sends StateFrame, not {type(frame).__name__}")
            payload = encode_state(frame)
        else:
            if not isinstance(frame, ActuatorFrame):
                raise TypeError(f"the autopilot end sends ActuatorFrame, not {type(frame).__name__}")
            payload = encode_actuators(frame)
        if self._closed:
            raise OSError(f"Zenoh {self.role} link on {self.url} is closed")
        if self._faults is not None:
            self._faults.send(frame.time_usec, payload)
        else:
            self._put(payload)

    def _put(self, payload: bytes) -> None:
        if self._closed:
            return
        self._publisher.put(payload)
        self.stats["tx"] += 1

    def _pop(self) -> StateFrame | ActuatorFrame | None:
        with self._lock:
            return self._dequeue()

    def _dequeue(self) -> StateFrame | ActuatorFrame | None:
        """The oldest queued frame, its wake-up byte read with it (the lock held); None if none."""
        if self._closed or not self._queue:
            return None
        self._rsock.recv(1)
        return self._queue.popleft()

    def _take(self) -> StateFrame | ActuatorFrame | None:
        """Poll-window mode: the reader thread's frame if it queued one, else the ring channel's
        next sample, decoded here; nothing while the thread is inside the channel's recv (it
        holds the channel, and the sample after its own would come out first)."""
        with self._lock:
            frame = self._dequeue()
            if frame is not None or self._reading or self._closed or (sample := self._subscriber.try_recv()) is None:
                return frame
            return self._counted(sample)

    def _counted(self, sample: zenoh.Sample) -> StateFrame | ActuatorFrame | None:
        """A sample taken from the ring channel on the caller's thread, decoded and counted."""
        try:
            frame = self._decode(sample.payload.to_bytes())
        except MalformedPayload as e:
            self.stats["malformed"] += 1
            self.stats[e.reason] += 1
            return None
        self.stats["rx"] += 1
        return frame

    def _read_when_armed(self) -> None:
        """Poll-window mode's reader thread: once armed, block in the ring channel's recv for
        one sample and queue it, waking the socket pair, as the callback does for every sample."""
        recv = self._subscriber.recv
        while True:
            with self._wake:
                while not (self._armed or self._closed):
                    self._wake.wait()
                if self._closed:
                    return
                self._armed, self._reading = False, True
            while self._reading:        # until a frame is queued: a malformed sample is counted, not woken for
                try:
                    sample = recv()
                except zenoh.ZError:    # the session closed
                    return
                self._deliver(sample.payload.to_bytes())

    def before_wait(self) -> None:
        if self._reader is None:
            return
        with self._wake:
            if not (self._reading or self._queue or self._closed):
                self._armed = True
                self._wake.notify()

    def _spin(self, timeout: float) -> StateFrame | ActuatorFrame | None:
        """Busy-poll: the next valid sample of the ring channel, spinning at most `timeout` s."""
        try_recv = self._subscriber.try_recv
        deadline = None
        while not self._closed:
            sample = try_recv()
            if sample is not None:
                if (frame := self._counted(sample)) is not None:
                    return frame
                continue
            if timeout <= 0:
                return None
            os.sched_yield()        # an idle core returns at once; a loaded one runs the other end meanwhile
            now = time.monotonic()
            if deadline is None:
                deadline = now + timeout
            elif now >= deadline:
                return None
        return None

    def recv(self, timeout: float) -> StateFrame | ActuatorFrame | None:
        if self.busy_poll:
            return self._spin(timeout)
        take = self._pop if self._window is None else self._take
        frame = take()
        if frame is not None or timeout <= 0:
            return frame
        deadline = time.monotonic() + timeout
        if self._window is not None:
            frame = self._window.wait(take, deadline)
            if frame is not None:
                return frame
            self.before_wait()
        while (remaining := deadline - time.monotonic()) > 0:
            select.select([self._rsock], [], [], remaining)
            frame = self._pop()
            if frame is not None:
                return frame
        return None

    def fileno(self) -> int | None:
        return None if self.busy_poll else self._rsock.fileno()

    def matched(self) -> bool:
        """Whether the other end has subscribed to what this end publishes, so a first
        lockstep frame is not sent into the void."""
        return not self._closed and self._publisher.matching_status.matching

    def close(self) -> None:
        if self._faults is not None:
            self._faults.close()
        with self._lock:
            if self._closed:
                return
            self._closed = True
            if self._reader is not None:
                self._wake.notify()
        if self._reader is None:        # the reader thread may be inside the channel's recv:
            self._subscriber.undeclare()  # the session's close ends that recv, and undeclares
        self._publisher.undeclare()
        self._session.close()
        if self._reader is not None:
            self._reader.join(timeout=1.0)
        self._rsock.close()
        self._wsock.close()

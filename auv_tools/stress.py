"""Hostile traffic for the reliability tests and figures (docs/RELIABILITY.md): a seeded flood
of garbage UDP datagrams toward a GCS link. Half the datagrams start with a MAVLink 2 magic
byte, so they reach the parser instead of being dropped at the first byte; the rest are plain
noise. Lengths are 1..280 bytes (a MAVLink 2 frame is at most 280). Each datagram may come from
its own source port, as from many hosts: a `udpin` link that took every sender for a ground
station would then send its telemetry to thousands of addresses."""

from __future__ import annotations

import random
import socket
import time

MAVLINK2_MAGIC = 0xFD


def garbage_datagrams(count: int, seed: int):
    """`count` seeded garbage datagrams."""
    rng = random.Random(seed)
    for i in range(count):
        data = bytearray(rng.randbytes(rng.randint(1, 280)))
        if i % 2 == 0:
            data[0] = MAVLINK2_MAGIC
        yield bytes(data)


def flood_udp(host: str, port: int, count: int = 20_000, *, seed: int = 1, duration: float = 0.0,
              sources: int = 1) -> float:
    """Send `count` garbage datagrams to host:port from `sources` source ports in turn, spread
    evenly over `duration` s of wall time (0: as fast as the sockets go); the seconds it took."""
    socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(max(1, sources))]
    t0 = time.monotonic()
    try:
        for i, data in enumerate(garbage_datagrams(count, seed)):
            if duration > 0:
                wait = t0 + duration * i / count - time.monotonic()
                if wait > 0:
                    time.sleep(wait)
            try:
                socks[i % len(socks)].sendto(data, (host, port))
            except (BlockingIOError, ConnectionRefusedError):
                pass
    finally:
        for sock in socks:
            sock.close()
    return time.monotonic() - t0

"""A vehicle-role Zenoh peer in its own process, for tests/sitl/test_zenoh_link.py.

Listens on --url, waits until the autopilot has subscribed, publishes the frames of
`state_frames(--seed)`, then prints every ActuatorFrame it receives (floats as float.hex,
so the test compares bits) as JSON lines until --count arrived or --timeout s passed, and
finally a line with its link stats.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

from autopilot.frames import ActuatorFrame, StateFrame
from autopilot.links.zenoh_link import ZenohTransport

EDGE_VALUES = [0.0, -0.0, 5e-324, -1.7976931348623157e308, 0.1, 1 / 3, 2.0 ** -1074 * 3, 123456.789]


def state_frames(seed: int, n: int) -> list[StateFrame]:
    """Deterministic frames including edge-case floats and a time stamp beyond 2**53."""
    rng = np.random.default_rng(seed)
    frames = []
    for i in range(n):
        v = rng.normal(size=13) * 10.0 ** rng.integers(-300, 300, size=13)
        v[: len(EDGE_VALUES)] = np.roll(EDGE_VALUES, i)
        frames.append(StateFrame(time_usec=2**53 + 1 + i * 2500, epoch=(250 + i) % 256, xi=v[0:3],
                                 q=v[3:7], V=v[7:10], Omega=v[10:13], lockstep=bool(i % 2)))
    return frames


def hex_fields(frame: StateFrame | ActuatorFrame) -> dict:
    """A frame as JSON-able fields whose floats are exact (float.hex)."""
    out = {}
    for name, value in vars(frame).items():
        if isinstance(value, np.ndarray):
            out[name] = [float(x).hex() for x in value]
        elif isinstance(value, float):
            out[name] = value.hex()
        else:
            out[name] = value
    return out


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--url", required=True)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--states", type=int, default=20)
    ap.add_argument("--count", type=int, default=20)
    ap.add_argument("--timeout", type=float, default=10.0)
    args = ap.parse_args()
    with ZenohTransport(args.url, "vehicle", vehicle_id=3) as link:
        print(json.dumps({"listening": True}), flush=True)
        deadline = time.monotonic() + args.timeout
        while not link.matched():
            if time.monotonic() > deadline:
                print(json.dumps({"error": "autopilot never subscribed"}), flush=True)
                return 1
            time.sleep(0.002)
        for frame in state_frames(args.seed, args.states):
            link.send(frame)
        received = 0
        while received < args.count and time.monotonic() < deadline:
            frame = link.recv(0.05)
            if frame is not None:
                received += 1
                print(json.dumps({"actuators": hex_fields(frame)}), flush=True)
        print(json.dumps({"stats": link.stats}), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())

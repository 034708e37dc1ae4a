"""The floor of any two-process lockstep on this machine (docs/BENCHMARKS.md, "Lockstep speed").

A bare ping-pong between two processes with nothing else in it. MAVLink, on loopback UDP: this
process packs an ODOMETRY (pymavlink) and sends it; a child parses it, packs a
HIL_ACTUATOR_CONTROLS carrying the same time_usec and sends it back; this process parses the
answer. Zenoh (`--link zenoh`), over a Zenoh session of the vehicle bus's own settings
(autopilot.links.zenoh_link.session_config; this process listens, the child connects): the
same with the bus's state and actuator payloads (encode_state / decode_state …), put on the
bus's key expressions, taken from a subscriber's FIFO channel. Back to back,
`--count` round trips after a warm-up; p50 / p99 / mean of the round trip, and the speed-up a
lockstep at `--rate` Hz could reach if it cost nothing else: period / mean round trip (a
lockstep's speed is the mean of its steps: on a loaded machine the tail counts), and period / p50.

- blocking: both ends sleep in recv (auv-sim run and auv-autopilot with --poll-window-us 0);
- window: both ends poll the non-blocking socket for up to 500 µs (POLL_WINDOW_US), yielding
  the CPU between reads, then sleep in select, with the same back-off (PollWindow) as
  lockstep's default poll window;
- busy: both sockets non-blocking, polled in a spin that yields the CPU (sched_yield) between
  reads, as --busy-poll does: on an idle core the yield returns at once, on a loaded machine it
  lets the other end (and everyone else) run instead of spinning out its time slice.

    .venv/bin/python benchmarks/bench_floor.py                 # 3000 round trips per mode, both links
    .venv/bin/python benchmarks/bench_floor.py --count 500 --mode busy --link zenoh
"""

from __future__ import annotations

import argparse
import os
import select
import socket
import subprocess
import sys
import time

import numpy as np

from autopilot.links.vehicle_bus import POLL_WINDOW_US, PollWindow
from autopilot.mav import mavlink2

MODES = ("blocking", "window", "busy")
LINKS = ("mavlink", "zenoh")
NAN21 = [float("nan")] + [0.0] * 20
ZERO12 = [0.0] * 12


def _recvfrom(sock: socket.socket, mode: str, window: PollWindow) -> tuple[bytes, tuple]:
    """The next datagram, waiting as `mode` says (the socket is blocking only in "blocking")."""
    if mode == "blocking":
        return sock.recvfrom(2048)

    def take():
        try:
            return sock.recvfrom(2048)
        except BlockingIOError:
            return None

    while (got := take()) is None:
        if mode == "busy":
            os.sched_yield()
        elif (got := window.wait(take, float("inf"))) is not None:
            return got
        else:
            select.select([sock], [], [])
    return got


def _codec(component: int) -> mavlink2.MAVLink:
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=component)
    mav.robust_parsing = True
    return mav


def echo(port: int, mode: str) -> int:
    """Child: answer every ODOMETRY on 127.0.0.1:`port` with a HIL_ACTUATOR_CONTROLS, until a
    datagram of one byte."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", port))
    sock.setblocking(mode == "blocking")
    mav = _codec(mavlink2.MAV_COMP_ID_AUTOPILOT1)
    controls = [0.5, 0.1, -0.1, 0.0] + ZERO12
    window = PollWindow(POLL_WINDOW_US * 1e-6)
    while True:
        data, peer = _recvfrom(sock, mode, window)
        if len(data) == 1:
            return 0
        for m in mav.parse_buffer(data) or ():
            if m.get_msgId() == mavlink2.MAVLINK_MSG_ID_ODOMETRY:
                out = mav.hil_actuator_controls_encode(m.time_usec, controls, mavlink2.MAV_MODE_FLAG_SAFETY_ARMED,
                                                       mavlink2.HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP)
                sock.sendto(out.pack(mav), peer)


def ping_pong(mode: str, count: int, warm_up: int = 300) -> np.ndarray:
    """Round trips (s) of `count` ODOMETRY → HIL_ACTUATOR_CONTROLS exchanges with a child."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    child = subprocess.Popen([sys.executable, __file__, "_echo", str(port), mode])
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.connect(("127.0.0.1", port))
    mav = _codec(mavlink2.MAV_COMP_ID_VISUAL_INERTIAL_ODOMETRY)
    q = [1.0, 0.0, 0.0, 0.0]
    try:
        sock.settimeout(0.05)
        deadline = time.monotonic() + 30.0
        while True:                         # until the child is up and answering
            sock.send(_odometry(mav, 0, q))
            try:
                sock.recv(2048)
                break
            except (TimeoutError, ConnectionRefusedError):
                if time.monotonic() > deadline:
                    raise RuntimeError("the echo process did not answer within 30 s") from None
        sock.settimeout(None)
        sock.setblocking(mode == "blocking")
        samples = np.empty(count)
        window = PollWindow(POLL_WINDOW_US * 1e-6)
        for k in range(-warm_up, count):
            t0 = time.perf_counter()
            sock.send(_odometry(mav, k + warm_up + 1, q))
            while True:
                msgs = mav.parse_buffer(_recvfrom(sock, mode, window)[0]) or ()
                if any(m.get_msgId() == mavlink2.MAVLINK_MSG_ID_HIL_ACTUATOR_CONTROLS and
                       m.time_usec == k + warm_up + 1 for m in msgs):
                    break
            if k >= 0:
                samples[k] = time.perf_counter() - t0
        return samples
    finally:
        sock.setblocking(True)
        sock.send(b"\0")
        sock.close()
        try:
            child.wait(5.0)
        except subprocess.TimeoutExpired:
            child.kill()
            child.wait()


def _zenoh_recv(sub, mode: str, window: PollWindow) -> bytes:
    """The next sample's payload from a FIFO-channel subscriber, waiting as `mode` says."""
    if mode == "blocking":
        return sub.recv().payload.to_bytes()
    while (sample := sub.try_recv()) is None:
        if mode == "busy":
            os.sched_yield()
        elif (sample := window.wait(sub.try_recv, float("inf"))) is not None:
            break
        else:
            return sub.recv().payload.to_bytes()
    return sample.payload.to_bytes()


def _zenoh_end(url: str, role: str):
    """(session, publisher, subscriber) of one end: the bus's session (settings and runtime) and
    publisher; the subscriber's FIFO channel stands for the bus's ring channel, which behaves the
    same with one frame in flight."""
    import zenoh

    from autopilot.links.zenoh_link import key_expressions, open_session, session_config

    state_key, actuators_key = key_expressions(1)
    pub_key, sub_key = (state_key, actuators_key) if role == "vehicle" else (actuators_key, state_key)
    session = open_session(session_config(url, role))
    pub = session.declare_publisher(pub_key, express=True, congestion_control=zenoh.CongestionControl.BLOCK)
    return session, pub, session.declare_subscriber(sub_key, zenoh.handlers.FifoChannel(256))


def zenoh_echo(url: str, mode: str) -> int:
    """Child: answer every state sample with an actuator sample of the same time_usec, until a
    payload of one byte."""
    from autopilot.frames import ActuatorFrame
    from autopilot.links.zenoh_link import decode_state, encode_actuators

    session, pub, sub = _zenoh_end(url, "autopilot")
    torque = np.array([0.1, -0.1, 0.0])
    window = PollWindow(POLL_WINDOW_US * 1e-6)
    try:
        while len(data := _zenoh_recv(sub, mode, window)) != 1:
            pub.put(encode_actuators(ActuatorFrame(decode_state(data).time_usec, 0.5, torque, True)))
    finally:
        session.close()
    return 0


def zenoh_ping_pong(mode: str, count: int, warm_up: int = 300) -> np.ndarray:
    """Round trips (s) of `count` state → actuator exchanges over Zenoh with a child."""
    from autopilot.frames import StateFrame
    from autopilot.links.zenoh_link import decode_actuators, encode_state

    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.bind(("127.0.0.1", 0))
        url = f"tcp/127.0.0.1:{probe.getsockname()[1]}"
    session, pub, sub = _zenoh_end(url, "vehicle")
    child = subprocess.Popen([sys.executable, __file__, "_zenoh_echo", url, mode])
    xi, q, zero = np.array([1.0, 2.0, 3.0]), np.array([1.0, 0.0, 0.0, 0.0]), np.zeros(3)

    def state(k: int) -> bytes:
        return encode_state(StateFrame(k, 7, xi, q, zero, zero, lockstep=True))

    try:
        deadline = time.monotonic() + 30.0
        while True:                         # until the child is up and answering
            pub.put(state(0))
            time.sleep(0.05)
            if sub.try_recv() is not None:
                break
            if time.monotonic() > deadline:
                raise RuntimeError("the Zenoh echo process did not answer within 30 s")
        while sub.try_recv() is not None:   # answers to the other start-up states
            pass
        samples = np.empty(count)
        window = PollWindow(POLL_WINDOW_US * 1e-6)
        for k in range(-warm_up, count):
            t0 = time.perf_counter()
            pub.put(state(k + warm_up + 1))
            while decode_actuators(_zenoh_recv(sub, mode, window)).time_usec != k + warm_up + 1:
                pass
            if k >= 0:
                samples[k] = time.perf_counter() - t0
        return samples
    finally:
        pub.put(b"\0")
        try:
            child.wait(5.0)
        except subprocess.TimeoutExpired:
            child.kill()
            child.wait()
        session.close()


def _odometry(mav, time_usec: int, q) -> bytes:
    return mav.odometry_encode(time_usec, mavlink2.MAV_FRAME_LOCAL_NED, mavlink2.MAV_FRAME_BODY_FRD,
                               1.0, 2.0, 3.0, q, 1.5, 0.0, 0.0, 0.0, 0.0, 0.0, NAN21, NAN21, 7, 0xF0,
                               100).pack(mav)


def floor(mode: str, count: int, rate: float = 100.0, link: str = "mavlink") -> dict:
    """p50 / p99 / mean (µs) of the ping-pong and the speed-up it allows at `rate` Hz: from the
    mean ("ratio"), as a lockstep's speed is the mean of its steps, and from the p50."""
    rt = (zenoh_ping_pong if link == "zenoh" else ping_pong)(mode, count) * 1e6
    p50, p99 = np.percentile(rt, [50, 99])
    mean = float(rt.mean())
    return {"link": link, "mode": mode, "p50_us": float(p50), "p99_us": float(p99), "mean_us": mean,
            "ratio": 1e6 / rate / mean, "ratio_p50": 1e6 / rate / float(p50)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--count", type=int, default=3000, help="round trips per mode (default 3000)")
    ap.add_argument("--mode", choices=MODES, action="append", help="blocking, window, busy (default all)")
    ap.add_argument("--link", choices=LINKS, action="append", help="mavlink, zenoh (default both)")
    ap.add_argument("--rate", type=float, default=100.0, help="lockstep rate the speed-up is given for (Hz)")
    args = ap.parse_args(argv)
    print("| link | floor | round trips | p50 µs | p99 µs | mean µs | lockstep ceiling at %g Hz (mean; p50) |\n"
          "|---|---|---|---|---|---|---|" % args.rate)
    for link in args.link or LINKS:
        for mode in args.mode or MODES:
            r = floor(mode, args.count, args.rate, link)
            print(f"| {link} | {mode} | {args.count} | {r['p50_us']:.0f} | {r['p99_us']:.0f} | {r['mean_us']:.0f} | "
                  f"×{r['ratio']:.0f}; ×{r['ratio_p50']:.0f} |", flush=True)
    return 0


if __name__ == "__main__":
    if len(sys.argv) == 4 and sys.argv[1] == "_echo":
        raise SystemExit(echo(int(sys.argv[2]), sys.argv[3]))
    if len(sys.argv) == 4 and sys.argv[1] == "_zenoh_echo":
        raise SystemExit(zenoh_echo(sys.argv[2], sys.argv[3]))
    raise SystemExit(main())

"""The Zenoh vehicle bus over real loopback TCP: frames cross bit-exact between two
processes, malformed payloads are dropped and counted, a taken port is a clear error, the
wake-up fd works with asyncio, the autopilot finds a late or restarted vehicle, and the bus's
low-latency settings still let an ordinary Zenoh peer in."""

import asyncio
import errno
import json
import math
import os
import select
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import zenoh

from autopilot.frames import ActuatorFrame, StateFrame
from autopilot.links import zenoh_link
from autopilot.links.zenoh_link import (ACTUATOR_STRUCT, STATE_STRUCT, ZenohTransport, encode_actuators,
                                        encode_state, seal, session_config)

sys.path.insert(0, str(Path(__file__).parent))
from zenoh_vehicle_peer import EDGE_VALUES, hex_fields, state_frames  # noqa: E402

PEER = Path(__file__).parent / "zenoh_vehicle_peer.py"


def free_url() -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


def wait_for(predicate, timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"{what} within {timeout} s")
        time.sleep(0.002)


def state(t_usec: int = 1000) -> StateFrame:
    return StateFrame(time_usec=t_usec, epoch=1, xi=np.array([1.0, 2.0, 3.0]), q=np.array([1.0, 0, 0, 0]),
                      V=np.array([1.5, 0, 0]), Omega=np.zeros(3))


def actuators(t_usec: int = 1000, thrust: float = 0.25) -> ActuatorFrame:
    return ActuatorFrame(time_usec=t_usec, thrust=thrust, torque=np.array([0.1, -0.2, 0.3]))


@pytest.fixture
def pair():
    yield from matched_pair()


def matched_pair(**options):
    """A vehicle and an autopilot end on a fresh endpoint, matched, closed afterwards."""
    url = free_url()
    vehicle = ZenohTransport(url, "vehicle", **options)
    autopilot = ZenohTransport(url, "autopilot", **options)
    wait_for(lambda: vehicle.matched() and autopilot.matched(), 5.0, "the two ends did not match")
    yield vehicle, autopilot
    autopilot.close()
    vehicle.close()


def test_frames_cross_two_processes_bit_exact_and_in_order():
    url = free_url()
    autopilot = ZenohTransport(url, "autopilot", vehicle_id=3)  # before the listener exists
    peer = subprocess.Popen([sys.executable, str(PEER), "--url", url, "--seed", "7", "--states", "20",
                             "--count", "20"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        got = []
        deadline = time.monotonic() + 15.0
        while len(got) < 20 and time.monotonic() < deadline:
            frame = autopilot.recv(0.1)
            if frame is not None:
                got.append(frame)
        assert len(got) == 20, f"received {len(got)} of 20 state frames from the vehicle process"
        sent = state_frames(7, 20)
        for i, (a, b) in enumerate(zip(sent, got)):
            assert hex_fields(b) == hex_fields(a), f"state frame {i} changed on the way: {b} != {a}"
        wait_for(autopilot.matched, 5.0, "the vehicle process did not subscribe to actuators")
        commands = [ActuatorFrame(time_usec=2**62 + i, thrust=EDGE_VALUES[i % len(EDGE_VALUES)],
                                  torque=np.array(np.roll(EDGE_VALUES, i)[:3]), armed=bool(i % 3))
                    for i in range(20)]
        for c in commands:
            autopilot.send(c)
        out, err = peer.communicate(timeout=15.0)
    finally:
        autopilot.close()
        if peer.poll() is None:
            peer.kill()
            peer.wait()
    assert peer.returncode == 0, f"vehicle process failed: {out}\n{err}"
    lines = [json.loads(line) for line in out.splitlines()]
    echoed = [line["actuators"] for line in lines if "actuators" in line]
    assert echoed == [hex_fields(c) for c in commands], "actuator frames changed on the way"
    stats = lines[-1]["stats"]
    assert stats["rx"] == 20 and stats["malformed"] == 0 and stats["tx"] == 20, stats


@pytest.mark.parametrize("receiver_role", ["vehicle", "autopilot"])
def test_malformed_payloads_are_dropped_and_counted(receiver_role):
    url = free_url()
    if receiver_role == "vehicle":
        link = ZenohTransport(url, "vehicle")
        raw = zenoh.open(session_config(url, "autopilot"))
        key, good, layout = "auv/1/actuators", encode_actuators(actuators()), ACTUATOR_STRUCT
    else:
        raw = zenoh.open(session_config(url, "vehicle"))
        link = ZenohTransport(url, "autopilot")
        key, good, layout = "auv/1/state", encode_state(state()), STATE_STRUCT
    pub = raw.declare_publisher(key)
    try:
        wait_for(lambda: pub.matching_status.matching, 5.0, "the link did not subscribe")
        fields = list(layout.unpack(good[:layout.size]))
        flag_index = 2 if receiver_role == "autopilot" else 1
        flipped = bytearray(good)
        flipped[20] ^= 0x04                        # one bit of a float: a valid-looking value, a wrong CRC
        bad = {
            "malformed_size": [good[:-1], good + b"\0", b"", good[:layout.size]],
            "malformed_crc": [bytes(flipped), good[:-1] + bytes([good[-1] ^ 1])],
            "malformed_version": [seal(layout.pack(1, *fields[1:]))],
            "malformed_flags": [seal(layout.pack(*fields[:flag_index], 0x80, *fields[flag_index + 1:]))],
            "malformed_nonfinite": [seal(layout.pack(*fields[:-1], math.nan)),
                                    seal(layout.pack(*fields[:-2], math.inf, 0.0)),
                                    seal(layout.pack(*fields[:-1], -math.inf))],
        }
        for payloads in bad.values():
            for p in payloads:
                pub.put(p)
        pub.put(good)
        frame = link.recv(5.0)
        assert frame is not None, "the valid payload after the malformed ones did not arrive"
        assert link.recv(0.05) is None, "a malformed payload came out of recv()"
        for reason, payloads in bad.items():
            assert link.stats[reason] == len(payloads), f"{reason}: {link.stats}"
        assert link.stats["malformed"] == sum(len(p) for p in bad.values())
        assert link.stats["rx"] == 1
    finally:
        pub.undeclare()
        link.close()
        raw.close()


def test_listening_on_a_taken_endpoint_is_a_clear_error():
    url = free_url()
    with ZenohTransport(url, "vehicle"):
        with pytest.raises(OSError, match="address already in use") as info:
            ZenohTransport(url, "vehicle")
    assert info.value.errno == errno.EADDRINUSE
    assert url in str(info.value)


def test_bad_arguments_are_rejected_with_sentences():
    with pytest.raises(ValueError, match="role must be"):
        ZenohTransport("tcp/127.0.0.1:7447", "gcs")
    with pytest.raises(ValueError, match="<proto>/<address>"):
        ZenohTransport("127.0.0.1:7447", "vehicle")
    with pytest.raises(ValueError, match="vehicle_id"):
        ZenohTransport("tcp/127.0.0.1:7447", "vehicle", vehicle_id=-1)


def test_fileno_is_readable_exactly_while_frames_are_queued(pair):
    vehicle, autopilot = pair
    fd = autopilot.fileno()
    assert select.select([fd], [], [], 0)[0] == [], "readable before anything was sent"
    for t in (1, 2, 3):
        vehicle.send(state(t))
    assert select.select([fd], [], [], 5.0)[0] == [fd], "not readable after frames were sent"
    wait_for(lambda: autopilot.stats["rx"] == 3, 5.0, "three frames did not arrive")
    assert [autopilot.recv(0).time_usec for _ in range(3)] == [1, 2, 3]
    assert select.select([fd], [], [], 0)[0] == [], "still readable after the queue was drained"
    assert autopilot.recv(0) is None


def test_asyncio_reader_wakes_on_each_frame_without_polling(pair):
    vehicle, autopilot = pair

    async def main():
        loop = asyncio.get_running_loop()
        got: list[int] = []
        done = asyncio.Event()

        def on_readable():
            while (frame := autopilot.recv(0)) is not None:
                got.append(frame.time_usec)
            if len(got) >= 5:
                done.set()

        loop.add_reader(autopilot.fileno(), on_readable)
        try:
            for t in range(5):
                vehicle.send(state(t))
                await asyncio.sleep(0.001)
            await asyncio.wait_for(done.wait(), 5.0)
        finally:
            loop.remove_reader(autopilot.fileno())
        return got

    assert asyncio.run(main()) == [0, 1, 2, 3, 4]


def test_actuators_reach_the_vehicle_and_recv_times_out_empty(pair):
    vehicle, autopilot = pair
    t0 = time.monotonic()
    assert vehicle.recv(0.05) is None
    assert time.monotonic() - t0 >= 0.045, "recv returned before its timeout with nothing to read"
    autopilot.send(actuators(42, thrust=-1.0))
    frame = vehicle.recv(5.0)
    assert frame is not None and frame.time_usec == 42 and frame.thrust == -1.0 and frame.armed
    with pytest.raises(TypeError, match="sends StateFrame"):
        vehicle.send(actuators())


def test_autopilot_finds_a_late_vehicle_and_a_restarted_one():
    url = free_url()
    autopilot = ZenohTransport(url, "autopilot")
    try:
        time.sleep(0.6)  # longer than the retry period cap: the autopilot is already backing off
        for epoch in (0, 1):
            t0 = time.monotonic()
            with ZenohTransport(url, "vehicle") as vehicle:
                wait_for(vehicle.matched, 3.0, f"epoch {epoch}: the autopilot did not connect")
                connect_time = time.monotonic() - t0
                vehicle.send(state(epoch))
                frame = autopilot.recv(5.0)
                assert frame is not None and frame.time_usec == epoch, f"epoch {epoch}: got {frame}"
            assert connect_time < 2.0, f"epoch {epoch}: connecting took {connect_time:.2f} s"
    finally:
        autopilot.close()


def test_close_is_idempotent_and_a_closed_link_refuses_to_send():
    url = free_url()
    link = ZenohTransport(url, "vehicle")
    link.close()
    link.close()
    with pytest.raises(OSError, match="closed"):
        link.send(state())
    with ZenohTransport(url, "vehicle"):  # the endpoint was released
        pass


def test_the_bus_asks_for_the_low_latency_transport_and_a_peer_without_it_still_connects(tmp_path):
    base = tmp_path / "zenoh.json5"
    base.write_text('{ transport: { unicast: { qos: { enabled: true } } } }')
    for config in (session_config("tcp/127.0.0.1:7447", "vehicle"),
                   session_config("tcp/127.0.0.1:7447", "autopilot", base)):
        assert json.loads(config.get_json("transport/unicast/lowlatency")) is True
        assert json.loads(config.get_json("transport/unicast/qos/enabled")) is False, \
            "Zenoh's low-latency transport refuses to start with QoS on"
    url = free_url()
    plain = zenoh.Config()                  # an ordinary Zenoh peer: QoS on, no low latency
    plain.insert_json5("mode", '"peer"')
    plain.insert_json5("scouting/multicast/enabled", "false")
    plain.insert_json5("connect/endpoints", json.dumps([url]))
    with ZenohTransport(url, "vehicle") as link:
        peer = zenoh.open(plain)
        try:
            sub = peer.declare_subscriber("auv/1/state", zenoh.handlers.FifoChannel(16))
            wait_for(link.matched, 5.0, "the ordinary peer did not subscribe")
            link.send(state(4242))
            got = []
            wait_for(lambda: (sample := sub.try_recv()) is not None and got.append(sample.payload.to_bytes()) is None,
                     5.0, "the state did not reach the ordinary peer")
            assert got == [encode_state(state(4242))]
        finally:
            peer.close()


def test_open_session_gives_zenoh_one_rx_thread_unless_the_user_chose(monkeypatch):
    opened = []
    monkeypatch.setattr(zenoh_link.zenoh, "open", opened.append)
    monkeypatch.delenv("ZENOH_RUNTIME", raising=False)
    zenoh_link.open_session("config")
    assert os.environ["ZENOH_RUNTIME"] == zenoh_link.ZENOH_RUNTIME == "(rx: (worker_threads: 1))"
    monkeypatch.setenv("ZENOH_RUNTIME", "(rx: (worker_threads: 3))")
    zenoh_link.open_session("config")
    assert os.environ["ZENOH_RUNTIME"] == "(rx: (worker_threads: 3))", "the user's runtime was overwritten"
    assert opened == ["config", "config"]


@pytest.fixture
def window_pair():
    """Both ends poll a lockstep window (500 µs) before they sleep."""
    yield from matched_pair(poll_window=5e-4)


def test_in_a_poll_window_frames_wait_in_zenoh_until_the_owner_is_about_to_sleep(window_pair):
    vehicle, autopilot = window_pair
    fd = autopilot.fileno()
    vehicle.send(state(1))                  # before the owner first polls it counts as asleep
    assert select.select([fd], [], [], 5.0)[0] == [fd], "the first frame did not wake fileno()"
    assert autopilot.recv(0).time_usec == 1 and autopilot.stats["woken"] == 1
    vehicle.send(state(2))                  # not asked again: the frame stays in Zenoh's channel
    wait_for(lambda: (frame := autopilot.recv(0)) is not None and frame.time_usec == 2, 5.0,
             "the frame in the channel was not taken by recv")
    assert select.select([fd], [], [], 0)[0] == [], "a frame taken from the channel woke fileno()"
    assert autopilot.stats["rx"] == 2 and autopilot.stats["woken"] == 1
    autopilot.before_wait()                 # the owner sleeps on fileno() now: a reader thread takes the next
    vehicle.send(state(3))
    assert select.select([fd], [], [], 5.0)[0] == [fd], "before_wait: the next frame did not wake fileno()"
    assert autopilot.recv(0).time_usec == 3 and autopilot.stats["woken"] == 2
    assert select.select([fd], [], [], 0)[0] == [] and autopilot.recv(0) is None


def test_in_a_poll_window_frames_come_in_order_whether_caught_or_slept_for(window_pair):
    vehicle, autopilot = window_pair
    got, sent = [], 0
    for burst in range(20):                 # bursts caught in the window, gaps the reader thread waits out
        for _ in range(burst % 4 + 1):
            sent += 1
            vehicle.send(state(sent))
        if burst % 2:
            time.sleep(0.002)
        while (frame := autopilot.recv(0.2)) is not None:
            got.append(frame.time_usec)
            if len(got) == sent:
                break
    assert got == list(range(1, sent + 1))
    assert autopilot.stats["rx"] == sent and autopilot.stats["malformed"] == 0


def test_in_a_poll_window_the_reader_thread_reads_past_a_malformed_sample_and_close_ends_it():
    url = free_url()
    raw = zenoh.open(session_config(url, "vehicle"))
    link = ZenohTransport(url, "autopilot", poll_window=5e-4)
    pub = raw.declare_publisher("auv/1/state")
    try:
        wait_for(lambda: pub.matching_status.matching, 5.0, "the link did not subscribe")
        pub.put(b"not a frame")             # the reader thread reads for an owner that has not polled yet
        pub.put(encode_state(state(7)))
        assert select.select([link.fileno()], [], [], 5.0)[0], "the good frame after a malformed one woke nothing"
        assert link.recv(0).time_usec == 7 and link.stats["malformed_size"] == 1
        link.before_wait()                  # the reader thread now sits in the channel's recv
        time.sleep(0.05)
        t0 = time.monotonic()
        link.close()
        assert time.monotonic() - t0 < 2.0 and not link._reader.is_alive()
    finally:
        pub.undeclare()
        link.close()
        raw.close()


def test_a_zenoh_runtime_zenoh_cannot_read_is_a_clear_error():
    env = {**os.environ, "ZENOH_RUNTIME": "nonsense", "RUST_BACKTRACE": "0"}
    auv_sim = Path(sys.executable).with_name("auv-sim")
    done = subprocess.run([str(auv_sim), "run", "--transport", "zenoh", "--link", free_url(), "--lockstep",
                           "--duration", "1"], env=env, capture_output=True, text=True, timeout=60)
    assert done.returncode == 2, done.stderr
    assert "Zenoh would not start with ZENOH_RUNTIME='nonsense' from the environment" in done.stderr, done.stderr

"""The client's wait for the vehicle: the spinner of a vehicle command appears only when the
vehicle is slow to answer (rich's import would otherwise be most of `auv arm`'s start-up), and
a timeout names the whole wait."""

from __future__ import annotations

import contextlib
import socket
import threading
import time

import pytest

from auv_tools.gcs import client as client_module
from auv_tools.gcs.client import QUIET_WAIT, GcsClient, GcsTimeout
from autopilot.mav import mavlink2, mavutil

pytestmark = pytest.mark.unit


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Spinner:
    def __init__(self):
        self.made = 0
        self.entered_at = None

    def __call__(self):
        self.made += 1

        @contextlib.contextmanager
        def cm():
            self.entered_at = time.monotonic()
            yield
        return cm()


def heartbeat_after(port: int, delay: float) -> threading.Thread:
    def send():
        time.sleep(delay)
        vehicle = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=1, source_component=1)
        vehicle.mav.heartbeat_send(mavlink2.MAV_TYPE_SUBMARINE, mavlink2.MAV_AUTOPILOT_GENERIC, 0, 0, 0)
        vehicle.close()
    thread = threading.Thread(target=send, daemon=True)
    thread.start()
    return thread


@pytest.fixture
def client_port():
    port = free_udp_port()
    client = GcsClient(f"udpin:127.0.0.1:{port}", timeout=2.0)
    yield client, port
    client.close()


def test_a_prompt_vehicle_gets_no_spinner(client_port):
    client, port = client_port
    heartbeat_after(port, 0.0).join()
    spinner = Spinner()
    assert client.wait_heartbeat(while_slow=spinner).get_type() == "HEARTBEAT"
    assert spinner.made == 0


def test_a_slow_vehicle_gets_the_spinner_after_the_quiet_wait_and_is_still_found(client_port):
    client, port = client_port
    sender = heartbeat_after(port, QUIET_WAIT + 0.4)
    spinner = Spinner()
    t0 = time.monotonic()
    assert client.wait_heartbeat(while_slow=spinner).get_type() == "HEARTBEAT"
    sender.join()
    assert spinner.made == 1
    assert spinner.entered_at - t0 >= QUIET_WAIT


def test_a_timeout_names_the_whole_wait_and_counts_it_from_the_start(client_port, monkeypatch):
    """After the quiet wait, the spinner's wait is the whole timeout counted from when the wait
    began (not QUIET_WAIT plus the timeout again), and its error names the whole timeout."""
    monkeypatch.setattr(client_module, "QUIET_WAIT", 0.2)
    client, _ = client_port
    calls = []
    wait_for = GcsClient.wait_for

    def recorded(self, types, timeout, what, condition=None, hint="", since=None):
        calls.append((timeout, since, time.monotonic()))
        return wait_for(self, types, timeout, what, condition, hint, since)

    monkeypatch.setattr(GcsClient, "wait_for", recorded)
    spinner = Spinner()
    before = time.monotonic()
    with pytest.raises(GcsTimeout, match=r"no HEARTBEAT from system 1 within 0\.5 s .*is the autopilot running"):
        client.wait_heartbeat(0.5, while_slow=spinner)
    assert spinner.made == 1
    (quiet, quiet_since, first_call), (whole, whole_since, _) = calls
    assert (quiet, quiet_since) == (0.2, None), "the quiet wait is QUIET_WAIT from now"
    assert whole == 0.5 and before <= whole_since <= first_call, \
        f"the spinner's wait must be the whole 0.5 s from the start ({before}), not from {whole_since}"


def test_a_wait_shorter_than_the_quiet_wait_never_makes_a_spinner(client_port):
    client, _ = client_port
    spinner = Spinner()
    with pytest.raises(GcsTimeout, match=r"within 0\.1 s"):
        client.wait_heartbeat(0.1, while_slow=spinner)
    assert spinner.made == 0


def asked_buffer() -> int:
    """What this kernel grants a UDP socket that asks for RECV_BUFFER (capped by
    net.core.rmem_max; Linux reports twice the size it keeps): what the client's link must have."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, client_module.RECV_BUFFER)
        return s.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)


def test_a_udp_link_asks_for_the_large_receive_buffer(client_port):
    """Whatever the kernel's cap, a socket that asked reports another size than one that did not."""
    client, _port = client_port
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as plain:
        default = plain.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)
    asked = asked_buffer()
    assert asked != default, f"this kernel grants {asked} B asked and unasked alike: the check proves nothing"
    assert client.conn.port.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF) == asked


def test_a_udp_link_holds_a_burst_of_telemetry_while_the_command_is_not_reading(client_port):
    """A lockstep vehicle at x20 streams ~2000 datagrams a wall second: a command process
    starved for a moment must still find the one-off MISSION_ITEM_REACHED behind the burst. The
    burst is what the asked buffer holds (one small datagram takes well under 4 KiB of it): 2048
    where net.core.rmem_max allows 4 MiB, as here, against ~270 in the default 208 KiB, which is
    how this message was once lost."""
    client, port = client_port
    burst = asked_buffer() // 4096
    vehicle = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=1, source_component=1)
    try:
        vehicle.mav.heartbeat_send(mavlink2.MAV_TYPE_SUBMARINE, mavlink2.MAV_AUTOPILOT_GENERIC, 0, 0, 0)
        for k in range(burst):
            vehicle.mav.attitude_send(k, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        vehicle.mav.mission_item_reached_send(7)
        deadline = time.monotonic() + 10.0
        while 7 not in client.telemetry.reached and time.monotonic() < deadline:
            client.poll(0.5)
    finally:
        vehicle.close()
    assert client.telemetry.reached == [7], f"the MISSION_ITEM_REACHED behind {burst} datagrams was lost"

"""Unit tier: the vehicle bus's fault injector (autopilot/links/faults.py) and the state
input's refusal of frames the faults could let through."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from autopilot.frames import StateFrame
from autopilot.links.faults import FaultSpec, FaultyWire
from autopilot.vehicle.state_input import RESYNC_FRAMES, StateInput, Verdict


def wire():
    out: list[bytes] = []
    lock = threading.Lock()

    def put(payload: bytes) -> None:
        with lock:
            out.append(payload)
    return out, put


def payload(k: int) -> bytes:
    return k.to_bytes(4, "little") * 8


def test_a_spec_reads_any_subset_and_names_what_is_wrong():
    spec = FaultSpec.parse("loss=0.3, duplicate=0.05,reorder=0.05,delay_ms=50,jitter_ms=20,corrupt=0.01,seed=7")
    assert (spec.loss, spec.delay_ms, spec.jitter_ms, spec.seed) == (0.3, 50.0, 20.0, 7) and spec.active
    assert not FaultSpec.parse("seed=3").active
    for text, words in (("lose=0.3", "NAME one of"), ("loss=high", "not a number"), ("loss=1.5", "probability"),
                        ("delay_ms=10,jitter_ms=20", "jitter_ms <= delay_ms"), ("loss=0.1,loss=0.2", "twice"),
                        ("loss", "NAME=VALUE")):
        with pytest.raises(ValueError, match=words):
            FaultSpec.parse(text)


def test_the_same_seed_gives_the_same_faults_frame_by_frame():
    spec = FaultSpec(loss=0.3, duplicate=0.1, corrupt=0.05, seed=7)
    runs = []
    for _ in range(2):
        out, put = wire()
        stats: dict = {}
        w = FaultyWire(spec, put, stats)
        for k in range(2000):
            w.send(k * 10_000, payload(k))
        runs.append((out, stats))
    assert runs[0] == runs[1], "a seed must reproduce every fault"
    out, stats = runs[0]
    assert abs(stats["fault_lost"] / 2000 - 0.3) < 0.04 and abs(stats["fault_duplicated"] / 1400 - 0.1) < 0.03
    corrupted = [p for p in out if p not in {payload(k) for k in range(2000)}]
    assert len(corrupted) >= stats["fault_corrupted"] > 0, "corrupted payloads differ from every sent one"
    assert len(out) == 2000 - stats["fault_lost"] + stats["fault_duplicated"]


def test_a_resent_frame_gets_its_own_draw():
    """Lockstep recovers a lost frame by its re-send: the n-th transmission of a frame is drawn anew."""
    out, put = wire()
    w = FaultyWire(FaultSpec(loss=0.5, seed=1), put, {})
    delivered_after = []
    for k in range(200):
        for attempt in range(1, 30):
            before = len(out)
            w.send(k, payload(k))
            if len(out) > before:
                delivered_after.append(attempt)
                break
    assert len(delivered_after) == 200, "every frame gets through by re-sending"
    assert max(delivered_after) > 1 and delivered_after.count(1) < 150


def test_delay_and_jitter_hold_payloads_back():
    out, put = wire()
    stamps: list[float] = []

    def timed(p: bytes) -> None:
        stamps.append(time.monotonic())
        put(p)

    w = FaultyWire(FaultSpec(delay_ms=40, jitter_ms=10, seed=2), timed, {})
    sent = time.monotonic()
    for k in range(10):
        w.send(k, payload(k))
    assert out == [], "nothing goes out before its delay"
    time.sleep(0.2)
    w.close()
    assert len(out) == 10 and min(stamps) - sent >= 0.029 and max(stamps) - sent < 0.15


def test_jitter_keeps_the_order_as_a_link_queue_does():
    """Jitter larger than the frame period would reorder most frames if each were delayed on
    its own (at 100 Hz with ±30 ms, 85 % of the states came late and were dropped)."""
    out, put = wire()
    w = FaultyWire(FaultSpec(delay_ms=30, jitter_ms=30, seed=5), put, {})
    for k in range(50):
        w.send(k, payload(k))
        time.sleep(0.002)
    time.sleep(0.2)
    w.close()
    assert out == [payload(k) for k in range(50)], "a jittered link delivered out of order"


def test_reorder_lets_the_next_payload_overtake():
    out, put = wire()
    w = FaultyWire(FaultSpec(reorder=1.0, seed=3), put, {})
    w.send(0, payload(0))
    assert out == [], "held back"
    w.send(1, payload(1))
    assert out == [payload(1), payload(0)], "the next one overtakes the held one"
    w.close()


def state(t: float, epoch: int = 1, lockstep: bool = True) -> StateFrame:
    return StateFrame(int(round(t * 1e6)), epoch, np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]), np.zeros(3),
                      np.zeros(3), lockstep)


def test_future_stamped_frames_never_reach_the_controller():
    si = StateInput(period=0.01)
    assert si.classify(state(0.0))[0] is Verdict.ACCEPTED
    assert si.classify(state(5.0))[0] is Verdict.FUTURE, "lockstep steps one period per answer"
    assert si.classify(state(0.01))[0] is Verdict.ACCEPTED and si.counters.future == 1
    rt = StateInput(period=0.01)
    rt.classify(state(100.0, lockstep=False), now=10.0)
    assert rt.classify(state(103.0, lockstep=False), now=12.5)[0] is Verdict.ACCEPTED, "2.5 s of wall, 3 s ahead"
    assert rt.classify(state(110.0, lockstep=False), now=13.0)[0] is Verdict.FUTURE
    assert rt.classify(state(0.5, epoch=2, lockstep=False), now=13.1)[0] is Verdict.NEW_EPOCH, \
        "a restarted vehicle is a new epoch, not a stale frame"


def test_after_a_stall_longer_than_the_socket_buffer_the_fresh_frames_are_taken_again():
    """Stalled 5 s (SIGSTOP, a long computation on the loop), the autopilot first reads the
    old frames the socket kept, then fresh ones 5 s ahead of them: every fresh frame used to be
    'future' for ever (the reference never moved), with stale_state and link_lost failsafes
    alternating. A run of RESYNC_FRAMES consistent fresh frames moves the reference forward."""
    si = StateInput(period=0.01)
    wall = 0.0
    for k in range(100):                                  # 1 s of normal flight
        wall = 0.01 * k
        assert si.classify(state(wall, lockstep=False), now=wall)[0] is Verdict.ACCEPTED
    wall = 6.0                                            # back after a 5 s stall
    for k in range(1, 21):                                # what the socket kept: 0.2 s of old frames
        assert si.classify(state(0.99 + 0.01 * k, lockstep=False), now=wall + 1e-4 * k)[0] is Verdict.ACCEPTED
    verdicts = [si.classify(state(6.0 + 0.01 * k, lockstep=False), now=wall + 0.003 + 0.01 * k)[0]
                for k in range(10)]
    assert verdicts[:RESYNC_FRAMES - 1] == [Verdict.FUTURE] * (RESYNC_FRAMES - 1)
    assert set(verdicts[RESYNC_FRAMES - 1:]) == {Verdict.ACCEPTED}, verdicts


def test_a_lone_frame_stamped_ahead_never_moves_the_reference():
    si = StateInput(period=0.01)
    for k in range(50):
        si.classify(state(0.01 * k, lockstep=False), now=0.01 * k)
    for k in range(50, 80):                    # a far-future frame between each two real ones
        assert si.classify(state(1e3 + k, lockstep=False), now=0.01 * k)[0] is Verdict.FUTURE
        assert si.classify(state(0.01 * k, lockstep=False), now=0.01 * k + 1e-4)[0] is Verdict.ACCEPTED
    for k in range(RESYNC_FRAMES + 2):         # inconsistent future frames (jumping about) neither
        assert si.classify(state(5e3 * (1 + k % 2) + k, lockstep=False), now=0.8 + 1e-3 * k)[0] is Verdict.FUTURE


def test_a_lone_stale_frame_never_resets_the_controller():
    """A frame of the same epoch stamped seconds back (held in a queue, replayed) used to be
    taken for a restart: the controller and the mission clock reset on it. Alone, or one
    between each two real frames, it is out of order and nothing else changes."""
    si = StateInput(period=0.01)
    for k in range(300):
        assert si.classify(state(0.01 * k, lockstep=False), now=0.01 * k)[0] is Verdict.ACCEPTED
    for k in range(300, 330):
        assert si.classify(state(0.01 * k - 2.5, lockstep=False), now=0.01 * k)[0] is Verdict.OUT_OF_ORDER
        assert si.classify(state(0.01 * k, lockstep=False), now=0.01 * k + 1e-4)[0] is Verdict.ACCEPTED
    assert si.counters.epochs == 0 and si.counters.out_of_order == 30


@pytest.mark.parametrize("lockstep", [False, True])
def test_a_restart_that_keeps_its_epoch_is_a_new_epoch_once_its_frames_agree(lockstep):
    """A vehicle that does not count its resets (the same ODOMETRY.reset_counter) restarts its
    clock: RESYNC_FRAMES frames in a row on the new clock make the new epoch; in lockstep the
    vehicle re-sends its first state until answered, and the re-sends count."""
    si = StateInput(period=0.01)
    for k in range(300):
        si.classify(state(0.01 * k, lockstep=lockstep), now=0.01 * k)
    if lockstep:
        stamps, walls = [0.0] * RESYNC_FRAMES, [3.0 + 0.1 * k for k in range(RESYNC_FRAMES)]
    else:
        stamps = walls = [0.01 * k for k in range(RESYNC_FRAMES)]
    verdicts = [si.classify(state(t, lockstep=lockstep), now=3.0 + w)[0] for t, w in zip(stamps, walls)]
    assert verdicts == [Verdict.OUT_OF_ORDER] * (RESYNC_FRAMES - 1) + [Verdict.NEW_EPOCH], verdicts
    assert si.counters.epochs == 1
    assert si.classify(state(0.01 * RESYNC_FRAMES, lockstep=lockstep), now=4.0)[0] is Verdict.ACCEPTED

"""Unit tier: the signing policy around pymavlink's MAVLink 2 signing (docs/gcs.md, "Signing"):
key files and passphrases, the persisted timestamp, and the codec that checks a signature
before it believes a frame's timestamp. Frames are built with pymavlink's own signing."""

from __future__ import annotations

import hashlib
import json
import os
import stat

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as M  # noqa: E402

from autopilot.links.gcs.signing import (BOOT_MARGIN, EPOCH_2015, SignedMAVLink, SigningError,  # noqa: E402
                                         TimestampStore, allow_unsigned, is_disable_key, key_from_text, load_key,
                                         now_timestamp, write_key)

KEY = bytes(range(32))


class _Sink:
    def write(self, buf):
        pass


def sender(key: bytes | None, timestamp: int, sysid: int = 255, link_id: int = 0) -> M.MAVLink:
    mav = M.MAVLink(_Sink(), srcSystem=sysid, srcComponent=190)
    if key is not None:
        mav.signing.secret_key = key
        mav.signing.sign_outgoing = True
        mav.signing.timestamp = timestamp
        mav.signing.link_id = link_id
    return mav


def receiver(timestamp: int) -> SignedMAVLink:
    mav = SignedMAVLink(_Sink(), srcSystem=1, srcComponent=1)
    mav.signing.secret_key = KEY
    mav.signing.timestamp = timestamp
    mav.signing.allow_unsigned_callback = allow_unsigned
    mav.robust_parsing = True
    return mav


def frame(mav: M.MAVLink, msg) -> bytes:
    return bytes(msg.pack(mav))


def heartbeat():
    return M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3)


def accepted(rx: SignedMAVLink, buf: bytes) -> list[str]:
    return [m.get_type() for m in rx.parse_buffer(buf) or [] if m.get_type() != "BAD_DATA"]


def test_hex_keys_and_passphrases():
    assert key_from_text(KEY.hex()) == KEY
    assert key_from_text("  " + KEY.hex().upper() + "\n") == KEY
    assert key_from_text("my passphrase") == hashlib.sha256(b"my passphrase").digest()   # MAVProxy's `signing key`
    assert key_from_text(KEY.hex()[:-1]) == hashlib.sha256(KEY.hex()[:-1].encode()).digest(), \
        "63 hex digits are a passphrase, not a truncated key"
    with pytest.raises(SigningError, match="empty"):
        key_from_text(" \n")


def test_key_files_must_be_private_and_readable(tmp_path):
    path = tmp_path / "k"
    write_key(path, KEY)
    assert stat.S_IMODE(path.stat().st_mode) == 0o600 and load_key(path) == KEY
    path.chmod(0o640)
    with pytest.raises(SigningError, match=r"readable by others \(mode 640\); chmod 600") as err:
        load_key(path)
    assert str(path) in str(err.value)
    with pytest.raises(SigningError, match="cannot read"):
        load_key(tmp_path / "missing")
    binary = tmp_path / "b"
    binary.write_bytes(b"\xff\xfe\x00")
    binary.chmod(0o600)
    with pytest.raises(SigningError, match="not text"):
        load_key(binary)


def test_timestamps_start_at_the_clock_or_past_what_was_saved(tmp_path):
    store = TimestampStore(tmp_path / "signing.json")
    unix = EPOCH_2015 + 1000.0
    now = now_timestamp(unix)
    assert now == 1000 * 100_000
    assert store.boot(unix) == (now, None), "no saved value: the clock"
    store.save(now - 5)
    assert store.boot(unix) == (now, None), "a clock past the saved value: the clock (no drift on quick restarts)"
    store.save(now + 10)
    assert store.boot(unix) == (now + 10 + BOOT_MARGIN, None), "a clock behind the saved value: a minute past it"
    assert store.load().value == now + 10


def test_a_damaged_timestamp_file_falls_back_to_its_previous_copy_never_stops_the_boot(tmp_path):
    """The timestamp is a state file like the others (statefile.py): a damaged one is kept aside,
    the previous copy put back; with none left the boot goes on a minute past the clock."""
    store = TimestampStore(tmp_path / "signing.json")
    unix = EPOCH_2015 + 1000.0
    now = now_timestamp(unix)
    store.save(now + 10)
    store.save(now + 20)                       # signing.json.bak holds now + 10
    store.path.write_text(store.path.read_text().replace(str(now + 20), str(now + 99)))   # checksum broken
    start, problem = store.boot(unix)
    assert start == now + 10 + BOOT_MARGIN, "the previous good copy decides"
    assert "checksum" in problem and "signing.json" in problem and "restored" in problem, problem
    assert list(tmp_path.glob("signing.json.damaged-*")), "the damaged bytes are kept"
    for broken in ("{broken", json.dumps({"timestamp": -1})):
        store.path.write_text(broken)
        store.path.with_name("signing.json.bak").unlink(missing_ok=True)
        start, problem = store.boot(unix)
        assert start == now + BOOT_MARGIN and "a minute past the clock" in problem, problem


def test_all_zero_key_and_timestamp_disable():
    assert is_disable_key(bytes(32), 0)
    assert not is_disable_key(bytes(32), 5) and not is_disable_key(KEY, 0)


def test_signed_frames_pass_unsigned_and_wrong_key_do_not_radio_status_does():
    rx = receiver(1_000)
    assert accepted(rx, frame(sender(KEY, 2_000), heartbeat())) == ["HEARTBEAT"]
    assert accepted(rx, frame(sender(None, 0), heartbeat())) == [], "an unsigned HEARTBEAT was accepted"
    assert accepted(rx, frame(sender(bytes(range(1, 33)), 3_000, sysid=254), heartbeat())) == [], \
        "a frame signed with another key was accepted"
    radio = M.MAVLink_radio_status_message(200, 180, 90, 10, 5, 0, 0)
    assert accepted(rx, frame(sender(None, 0, sysid=51), radio)) == ["RADIO_STATUS"], \
        "a telemetry radio's unsigned RADIO_STATUS was refused"
    assert rx.signing.goodsig_count == 1 and rx.signing.badsig_count == 1 and rx.signing.unsigned_count == 1


def test_replays_and_old_new_streams_are_refused():
    rx = receiver(10 * BOOT_MARGIN)
    tx = sender(KEY, 10 * BOOT_MARGIN + 1)
    first = frame(tx, heartbeat())
    assert accepted(rx, first) == ["HEARTBEAT"]
    assert accepted(rx, first) == [], "the same signed frame twice: a replay"
    assert accepted(rx, frame(tx, heartbeat())) == ["HEARTBEAT"], "the next frame of the stream"
    stale = sender(KEY, 10 * BOOT_MARGIN - BOOT_MARGIN - 10, sysid=77)
    assert accepted(rx, frame(stale, heartbeat())) == [], "a new stream more than a minute behind"
    recent = sender(KEY, 10 * BOOT_MARGIN - BOOT_MARGIN + 10, sysid=78)
    assert accepted(rx, frame(recent, heartbeat())) == ["HEARTBEAT"], "a new stream less than a minute behind"


def test_a_forged_late_timestamp_does_not_lock_out_the_genuine_stream():
    """pymavlink records a stream's timestamp before it compares the signature: one forged
    frame stamped far ahead would make every genuine frame after it 'old'."""
    rx = receiver(1_000)
    genuine = sender(KEY, 2_000)
    assert accepted(rx, frame(genuine, heartbeat())) == ["HEARTBEAT"]
    forged = bytearray(frame(sender(KEY, 2_000), heartbeat()))
    forged[-12:-6] = (2_000 + 10**9).to_bytes(6, "little")     # same stream, timestamp far ahead, signature stale
    assert accepted(rx, bytes(forged)) == []
    assert accepted(rx, frame(genuine, heartbeat())) == ["HEARTBEAT"], "the genuine stream was locked out"
    assert rx.signing.timestamp < 2_000 + 10**9, "the forged timestamp moved ours"

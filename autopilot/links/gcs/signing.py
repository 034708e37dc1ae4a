"""MAVLink 2 signing on the GCS links: the key, its file, the timestamp that never goes back.

pymavlink does the signing (`mavfile.setup_signing`, `MAVLinkSigning`); this module holds the
policy around it (docs/gcs.md, "Signing"):
- the key is 32 bytes, read from a file that only its owner may read (as ssh refuses a private
  key others can read): 64 hex digits, or any other text taken as a passphrase and hashed with
  SHA-256, as MAVProxy's `signing key` does;
- with a key, everything unsigned or badly signed is dropped and counted, except RADIO_STATUS,
  which telemetry radios inject unsigned (ArduPilot lets RADIO and RADIO_STATUS through; RADIO is
  not in the common dialect);
- the signing timestamp (10 µs units since 2015-01-01) follows the wall clock, persists in the
  state directory (every SAVE_PERIOD s and at exit) and never goes backwards: a boot starts at
  the clock, or a minute past the last saved value when the clock is behind it (no real-time
  clock, or one set back), so peers never take our frames for replays.

`SignedMAVLink` verifies a signature before it trusts the frame's timestamp: pymavlink records
a stream's timestamp before comparing the signature, so one forged frame with a late timestamp
would make every genuine frame of that stream "old" (the C library checks the signature first).
"""

from __future__ import annotations

import hashlib
import re
import stat
import time
from dataclasses import dataclass, field
from pathlib import Path

from autopilot.mav import mavlink2

from autopilot.statefile import (DamagedStateFile, Loaded, load_state, parse_json, read_text,
                                        sealed_json, unseal_json, write_atomic)

UNSIGNED_ALLOWED = frozenset({mavlink2.MAVLINK_MSG_ID_RADIO_STATUS})
"""Message ids accepted unsigned on a signed link."""
EPOCH_2015 = 1420070400             # s, Unix time of the signing timestamps' origin
BOOT_MARGIN = 60 * 100_000          # 1 min in 10 µs units: more than any progress since the last save
SAVE_PERIOD = 30.0                  # s wall between saves of the timestamp
_HEX_KEY = re.compile(r"^[0-9a-fA-F]{64}$")


class SigningError(ValueError):
    """A signing key that cannot be used (the message names the file)."""


def key_from_text(text: str) -> bytes:
    """64 hex digits are the key; anything else is a passphrase, SHA-256 hashed (MAVProxy's way)."""
    text = text.strip()
    if _HEX_KEY.match(text):
        return bytes.fromhex(text)
    if not text:
        raise SigningError("the signing key is empty")
    return hashlib.sha256(text.encode("utf-8")).digest()


def load_key(path: str | Path) -> bytes:
    """The key in `path`; SigningError when it is missing, unreadable, empty or readable by others."""
    path = Path(path)
    try:
        mode = path.stat().st_mode
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise SigningError(f"{path}: cannot read the signing key ({exc.strerror or exc})") from None
    except UnicodeDecodeError:
        raise SigningError(f"{path}: the signing key file is not text (hex digits or a passphrase)") from None
    if mode & (stat.S_IRWXG | stat.S_IRWXO):
        raise SigningError(f"{path}: the signing key file is readable by others (mode {stat.S_IMODE(mode):o}); "
                           f"chmod 600 {path}")
    try:
        return key_from_text(text)
    except SigningError as exc:
        raise SigningError(f"{path}: {exc}") from None


def write_key(path: str | Path, key: bytes) -> None:
    """Store a key (hex) readable by its owner only (mkstemp makes it 0600), atomically; no
    previous copy is kept: a replaced key must not linger on disk."""
    write_atomic(Path(path), key.hex() + "\n", keep_previous=False)


def now_timestamp(unix: float | None = None) -> int:
    """The signing timestamp of a Unix time (10 µs units since 2015-01-01)."""
    unix = time.time() if unix is None else unix
    return int(max(unix - EPOCH_2015, 0.0) * 100_000)


_WHAT = "signing timestamp file"


class TimestampStore:
    """The last signing timestamp, persisted as the other state files are
    (autopilot/statefile.py: atomic, the previous copy kept, sealed by a checksum):
    `boot()` is where this boot starts, `save(ts)` records progress."""

    FORMAT, VERSION = "auv-signing-timestamp", 1

    def __init__(self, path: str | Path):
        self.path = Path(path)

    def _read(self, path: Path) -> int:
        data = parse_json(path, read_text(path, _WHAT), _WHAT)
        if not isinstance(data, dict) or data.get("format") != self.FORMAT or data.get("version") != self.VERSION:
            raise DamagedStateFile(f"{path}: not a signing timestamp file ({self.FORMAT} version {self.VERSION})")
        ts = unseal_json(path, data, _WHAT).get("timestamp")
        if not isinstance(ts, int) or isinstance(ts, bool) or ts < 0:
            raise DamagedStateFile(f"{path}: the signing timestamp must be a non-negative integer")
        return ts

    def load(self) -> Loaded[int]:
        """The saved timestamp; a damaged file is kept aside and its previous copy used."""
        return load_state(self.path, self._read)

    def boot(self, unix: float | None = None) -> tuple[int, str | None]:
        """(where this boot's timestamps start, a warning or None). The clock when it is past the
        saved value (what we sent after the last save was stamped before now), else a minute
        past the saved value; with the file damaged beyond its previous copy, a minute past the
        clock, and a warning: peers that saw later timestamps refuse ours until they catch up."""
        loaded = self.load()
        now = now_timestamp(unix)
        problem = loaded.problem("signing timestamp restored",
                                 "signing timestamps start a minute past the clock and may be behind "
                                 "what ground stations saw")
        if loaded.value is None:
            return (now + BOOT_MARGIN if loaded.lost else now), problem
        return (now if now > loaded.value else loaded.value + BOOT_MARGIN), problem

    def save(self, timestamp: int) -> None:
        write_atomic(self.path, sealed_json({"format": self.FORMAT, "version": self.VERSION,
                                             "timestamp": int(timestamp)}))


def is_disable_key(key: bytes, initial_timestamp: int) -> bool:
    """SETUP_SIGNING with an all-zero key and timestamp turns signing off (ArduPilot's convention)."""
    return not any(key) and initial_timestamp == 0


@dataclass(frozen=True)
class SigningSetup:
    """Signing on the GCS links of one process: the key (None: no signing until a SETUP_SIGNING
    arrives on a trusted link), where a new key persists, the timestamp store, and the links
    (connection strings) that take unsigned frames."""

    key: bytes | None = None
    key_path: Path | None = None
    timestamps: TimestampStore | None = None
    boot_timestamp: int | None = None   # where this boot's timestamps start (None: the clock)
    trusted: frozenset[str] = field(default_factory=frozenset)


def allow_unsigned(mav, msg_id: int) -> bool:
    """pymavlink's allow_unsigned_callback: RADIO_STATUS only."""
    return msg_id in UNSIGNED_ALLOWED


class SignedMAVLink(mavlink2.MAVLink):
    """pymavlink's codec with the signature checked before the frame's timestamp is believed."""

    def check_signature(self, msgbuf: bytearray, srcSystem: int, srcComponent: int) -> bool:
        signing = self.signing
        h = hashlib.new("sha256")
        h.update(signing.secret_key)
        h.update(msgbuf[:-6])
        if h.digest()[:6] != msgbuf[-6:]:
            return False
        tlow, thigh = self.mav_sign_unpacker.unpack(msgbuf[-12:-6])
        timestamp = tlow + (thigh << 32)
        stream = (msgbuf[-13], srcSystem, srcComponent)
        last = signing.stream_timestamps.get(stream)
        if last is not None and timestamp <= last:
            return False                                     # a replay, or an old frame
        if last is None and timestamp + BOOT_MARGIN < signing.timestamp:
            return False                                     # a new stream more than a minute behind
        signing.stream_timestamps[stream] = timestamp
        signing.timestamp = max(signing.timestamp, timestamp)
        return True

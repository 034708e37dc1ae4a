"""State files: written atomically, the previous good copy kept, checked when read back.

What the autopilot learns at run time (saved parameters, the stored mission, later the signing
timestamp) must survive `kill -9` or a power cut at any instant. Every state file is written
the same way (`write_atomic`):

1. the new content goes to a temporary file in the same directory, which is fsynced;
2. the file in force gets a second name, `<name>.bak` (a hard link: there is no moment
   without a `<name>`), so the previous good copy is kept;
3. the temporary file is renamed over `<name>` (atomic on POSIX), and the directory is
   fsynced so the renames themselves are durable.

A crash leaves `<name>` either old or new, never half of one; at worst a `.<name>.*.tmp`
is left behind, removed at the next start (`load_state`, under the state directory's lock).

Reading back (`load_state`) goes through the file's own check (`read`: JSON, format, version,
checksum), which raises `DamagedStateFile` with a sentence naming the file and, for broken
JSON, the line. A damaged `<name>` is never deleted: it is kept as
`<name>.damaged-<its mtime, UTC>` and the previous good copy `<name>.bak` is put back in
force; with no good copy the caller starts from its defaults and says so loudly. A missing
`<name>` means "nothing stored" even when a `.bak` exists (deleting the file is how an
operator returns to the configuration).

No clock is read here (the mission layer may not): the damaged copy is named after the
file's own modification time.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import tempfile
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Callable, Generic, TypeVar

T = TypeVar("T")
BACKUP_SUFFIX = ".bak"
DAMAGED_SUFFIX = ".damaged-"


class DamagedStateFile(ValueError):
    """A state file that cannot be read back (unreadable, truncated, not JSON, wrong format or
    version, checksum mismatch). The message is a sentence naming the file (and line)."""


def backup_path(path: Path) -> Path:
    """Where the previous good copy of `path` is kept."""
    return path.with_name(path.name + BACKUP_SUFFIX)


# -- writing ---------------------------------------------------------------------------------------
def fsync_directory(directory: Path) -> None:
    """Make the renames in `directory` durable (a no-op where directories cannot be opened)."""
    try:
        fd = os.open(directory, os.O_DIRECTORY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _temporary(path: Path) -> tuple[int, str]:
    """A new temporary file beside `path`, named `.<name>.*.tmp` (what `remove_temporaries` finds)."""
    return tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)


def _unlink_quietly(name: str | Path) -> None:
    try:
        os.unlink(name)
    except FileNotFoundError:
        pass


def _second_name(source: Path, target: Path) -> None:
    """`target` becomes another name of `source`'s content, atomically replacing what it held:
    a hard link where the file system has them, else a fsynced copy."""
    fd, tmp = _temporary(target)
    os.close(fd)
    os.unlink(tmp)
    try:
        try:
            os.link(source, tmp)
        except FileNotFoundError:
            raise
        except OSError:                       # no hard links here (FAT, some network file systems)
            shutil.copyfile(source, tmp)
            with open(tmp, "rb+") as f:
                os.fsync(f.fileno())
        os.replace(tmp, target)
    except BaseException:
        _unlink_quietly(tmp)
        raise


def write_atomic(path: str | Path, content: str | bytes, *, keep_previous: bool = True) -> None:
    """Replace `path` by `content` atomically and durably; with `keep_previous`, the file in
    force (if any) becomes `<name>.bak` first. OSError when the directory cannot be written
    (the file in force is then untouched)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    data = content.encode("utf-8") if isinstance(content, str) else content
    fd, tmp = _temporary(path)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        if keep_previous:
            try:
                _second_name(path, backup_path(path))
            except FileNotFoundError:         # nothing in force yet: no previous copy to keep
                pass
        os.replace(tmp, path)
    except BaseException:
        _unlink_quietly(tmp)
        raise
    fsync_directory(path.parent)


# -- a checksum inside a JSON document -------------------------------------------------------------------
CHECKSUM_KEY = "sha256"


def _digest(document: dict) -> str:
    canonical = json.dumps(document, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(canonical.encode("utf-8")).hexdigest()


def sealed_json(document: dict) -> str:
    """`document` as indented JSON with a `sha256` entry over its canonical form, so a torn or
    bit-rotted file is told from a good one (`unseal_json`)."""
    if CHECKSUM_KEY in document:
        raise ValueError(f"a sealed document may not have its own {CHECKSUM_KEY!r} key")
    return json.dumps({**document, CHECKSUM_KEY: _digest(document)}, indent=1, allow_nan=False) + "\n"


def parse_json(path: Path, text: str, what: str):
    """JSON of a state file; DamagedStateFile naming the file and line when it is not JSON."""
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise DamagedStateFile(f"{path}:{exc.lineno}: {what} is not valid JSON ({exc.msg}; "
                               f"truncated or damaged)") from None


def unseal_json(path: Path, data: dict, what: str) -> dict:
    """The document without its checksum; DamagedStateFile when the checksum is missing or
    does not match the content."""
    digest = data.get(CHECKSUM_KEY)
    body = {k: v for k, v in data.items() if k != CHECKSUM_KEY}
    if not isinstance(digest, str):
        raise DamagedStateFile(f"{path}: {what} has no {CHECKSUM_KEY} checksum (damaged)")
    try:
        actual = _digest(body)
    except ValueError:                        # NaN or infinity: never written by us
        actual = ""
    if actual != digest:
        raise DamagedStateFile(f"{path}: {what} does not match its {CHECKSUM_KEY} checksum "
                               "(damaged, or edited by hand)")
    return body


def read_text(path: Path, what: str) -> str:
    """The file's text; FileNotFoundError when absent, DamagedStateFile when unreadable."""
    try:
        return path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise
    except UnicodeDecodeError:
        raise DamagedStateFile(f"{path}: {what} is not UTF-8 text (damaged)") from None
    except OSError as exc:
        raise DamagedStateFile(f"{path}: cannot read the {what} ({exc.strerror or exc})") from None


# -- reading back ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Loaded(Generic[T]):
    """What `load_state` found. `value` None: nothing stored (the caller's default applies)."""

    value: T | None
    source: Path | None = None        # the file the value came from (None: nothing stored)
    damaged: str | None = None        # why `<name>` could not be used
    kept_as: Path | None = None       # where the damaged `<name>` was kept
    backup_problem: str | None = None  # why `<name>.bak` could not be used either
    notes: list[str] = field(default_factory=list)   # what else was done (moves that failed)

    @property
    def restored(self) -> bool:
        """The damaged file was replaced by its previous good copy."""
        return self.damaged is not None and self.value is not None

    @property
    def lost(self) -> bool:
        """The file was damaged and no good copy was left: the defaults apply."""
        return self.damaged is not None and self.value is None

    def problem(self, restored: str, lost: str) -> str | None:
        """One sentence for the operator, or None when the file was fine (or absent).
        `restored`: what now holds (the previous copy); `lost`: what the vehicle starts with."""
        if self.damaged is None:
            return None
        kept = f"kept as {self.kept_as.name}" if self.kept_as is not None else "could not be kept aside"
        extra = "".join(f"; {n}" for n in self.notes)
        if self.value is not None:
            return f"{self.damaged}; {kept}; {restored} from the previous good copy {self.source.name}{extra}"
        return f"{self.damaged}; {kept}; no good previous copy ({self.backup_problem}){extra}: {lost}"


def remove_temporaries(path: Path) -> list[Path]:
    """Delete the `.<name>.*.tmp` a crash mid-write left beside `path` (only ever done by
    the process that holds the state directory's lock)."""
    removed = []
    try:
        candidates = list(path.parent.glob(f".{path.name}.*.tmp"))
    except OSError:
        return removed
    for tmp in candidates:
        try:
            tmp.unlink()
            removed.append(tmp)
        except OSError:
            pass
    return removed


def _damaged_name(path: Path) -> Path:
    try:
        mtime = path.stat().st_mtime
        stamp = datetime.fromtimestamp(mtime, timezone.utc).strftime("%Y%m%dT%H%M%SZ")
    except (OSError, OverflowError, ValueError):
        stamp = "unknown"
    candidate = path.with_name(f"{path.name}{DAMAGED_SUFFIX}{stamp}")
    n = 1
    while candidate.exists():
        candidate = path.with_name(f"{path.name}{DAMAGED_SUFFIX}{stamp}-{n}")
        n += 1
    return candidate


def load_state(path: str | Path, read: Callable[[Path], T]) -> Loaded[T]:
    """Read `path` with `read` (FileNotFoundError when absent, DamagedStateFile when damaged).
    A damaged file is kept aside (never deleted) and its previous good copy put back in force;
    see the module's docstring. Never raises DamagedStateFile."""
    path = Path(path)
    remove_temporaries(path)
    try:
        return Loaded(read(path), path)
    except FileNotFoundError:
        return Loaded(None)
    except DamagedStateFile as exc:
        damaged = str(exc)
    notes = []
    kept: Path | None = _damaged_name(path)
    try:
        _second_name(path, kept)                  # the damaged bytes under a name of their own
    except OSError as exc:
        notes.append(f"the damaged file could not be kept aside ({exc.strerror or exc})")
        kept = None
    backup = backup_path(path)
    try:
        value = read(backup)
    except FileNotFoundError:
        problem = f"no {backup.name}"
    except DamagedStateFile as exc:
        problem = str(exc)
    else:
        try:
            write_atomic(path, backup.read_bytes(), keep_previous=False)    # the good copy in force again
        except OSError as exc:
            notes.append(f"{path.name} could not be rewritten ({exc.strerror or exc})")
        return Loaded(value, backup, damaged, kept, notes=notes)
    if kept is not None:                          # nothing stored from now on; the bytes are kept
        try:
            path.unlink()
            fsync_directory(path.parent)
        except OSError as exc:
            notes.append(f"{path.name} could not be removed ({exc.strerror or exc})")
    return Loaded(None, None, damaged, kept, problem, notes)

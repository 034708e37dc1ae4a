"""Typed reading of TOML configuration with errors that name the file, line and key.

Every loader in the project (vehicle truth, scenarios, autopilot parameters, missions)
reads its tables through `Table`, so a misspelt or out-of-range key fails at start with
a sentence such as ``config/autopilot.toml:12: gains.k_p1 must be > 0, got -1``.

numpy is imported by the two readers that build arrays: every `auv` command catches
`ConfigError`, and the ones that only talk to the vehicle must not wait for numpy.
"""

from __future__ import annotations

import math
import re
import tomllib
from pathlib import Path
from typing import TYPE_CHECKING, Any, Iterable

if TYPE_CHECKING:
    import numpy as np


class ConfigError(ValueError):
    """A configuration file is missing, unreadable or holds an invalid value."""


def _key_line(text: str, table: str, key: str) -> int | None:
    """Line number (1-based) of `key = ...` inside `[table]`, or of the `[table]` header itself
    when `key` is empty, found by scanning the text."""
    current = ""
    header = re.compile(r"^\s*\[+\s*([^\]]+?)\s*\]+")
    assign = re.compile(r"^\s*([A-Za-z0-9_\-\"']+)\s*=")
    for number, line in enumerate(text.splitlines(), start=1):
        m = header.match(line)
        if m:
            current = m.group(1)
            if current == (f"{table}.{key}" if table and key else table or key):
                return number       # the table itself, or a subtable named `key`
            continue
        m = assign.match(line)
        if m and current == table and m.group(1).strip("\"'") == key:
            return number
    return None


class Table:
    """One TOML table with typed, validated accessors; tracks which keys were read."""

    def __init__(self, data: dict[str, Any], source: str, text: str, path: str = ""):
        self._data = data
        self._source = source
        self._text = text
        self._path = path
        self._used: set[str] = set()

    @classmethod
    def load(cls, file: str | Path) -> "Table":
        file = Path(file)
        try:
            text = file.read_text(encoding="utf-8")
        except OSError as exc:
            raise ConfigError(f"{file}: cannot read configuration file ({exc.strerror})") from None
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"{file}: invalid TOML: {exc}") from None
        return cls(data, str(file), text)

    @classmethod
    def from_dict(cls, data: dict[str, Any], source: str = "<dict>") -> "Table":
        return cls(data, source, "")

    # -- error reporting ---------------------------------------------------------------
    @property
    def path(self) -> str:
        """Dotted path of this table in its file ("" for the root, "gcs.rates" for [gcs.rates])."""
        return self._path

    @property
    def source(self) -> str:
        return self._source

    def keys(self) -> list[str]:
        return list(self._data)

    def _name(self, key: str) -> str:
        if not key:
            return f"[{self._path}]"
        return f"{self._path}.{key}" if self._path else key

    def error(self, key: str, message: str) -> ConfigError:
        """A ConfigError naming file, line and key (key "" names this table at its header)."""
        line = _key_line(self._text, self._path, key) if self._text else None
        where = f"{self._source}:{line}" if line else self._source
        return ConfigError(f"{where}: {self._name(key)} {message}")

    def has(self, key: str) -> bool:
        return key in self._data

    def raw(self, key: str, default: Any = None) -> Any:
        """The value of `key` as TOML gave it, marked as read; REQUIRED as default makes a
        missing key an error (for loaders that check types themselves, autopilot.config.schema)."""
        return self._raw(key, default)

    def _raw(self, key: str, default: Any) -> Any:
        self._used.add(key)
        if key not in self._data:
            if default is _REQUIRED:
                # the line of the table that should hold it ([table] header), when there is one
                line = _key_line(self._text, self._path, "") if self._text and self._path else None
                where = f"{self._source}:{line}" if line else self._source
                raise ConfigError(f"{where}: missing key {self._name(key)}")
            return default
        return self._data[key]

    # -- accessors ---------------------------------------------------------------------
    def table(self, key: str, required: bool = True) -> "Table":
        raw = self._raw(key, _REQUIRED if required else {})
        if not isinstance(raw, dict):
            raise self.error(key, f"must be a table, got {type(raw).__name__}")
        return Table(raw, self._source, self._text, self._name(key))

    def number(self, key: str, default: Any = None, *, min: float | None = None,
               max: float | None = None, positive: bool = False, nonneg: bool = False) -> float:
        raw = self._raw(key, _REQUIRED if default is None else default)
        return self._check_number(key, raw, min, max, positive, nonneg)

    def _check_number(self, key, raw, lo, hi, positive, nonneg) -> float:
        if isinstance(raw, bool) or not isinstance(raw, (int, float)):
            raise self.error(key, f"must be a number, got {raw!r}")
        value = float(raw)
        if not math.isfinite(value):
            raise self.error(key, f"must be finite, got {raw!r}")
        if positive and not value > 0:
            raise self.error(key, f"must be > 0, got {raw!r}")
        if nonneg and value < 0:
            raise self.error(key, f"must be >= 0, got {raw!r}")
        if lo is not None and value < lo:
            raise self.error(key, f"must be >= {lo}, got {raw!r}")
        if hi is not None and value > hi:
            raise self.error(key, f"must be <= {hi}, got {raw!r}")
        return value

    def integer(self, key: str, default: Any = None, *, min: int | None = None,
                max: int | None = None) -> int:
        raw = self._raw(key, _REQUIRED if default is None else default)
        if isinstance(raw, bool) or not isinstance(raw, int):
            raise self.error(key, f"must be an integer, got {raw!r}")
        if (min is not None and raw < min) or (max is not None and raw > max):
            raise self.error(key, f"must be in [{min}, {max}], got {raw!r}")
        return raw

    def boolean(self, key: str, default: Any = None) -> bool:
        raw = self._raw(key, _REQUIRED if default is None else default)
        if not isinstance(raw, bool):
            raise self.error(key, f"must be true or false, got {raw!r}")
        return raw

    def string(self, key: str, default: Any = None, *, choices: Iterable[str] | None = None) -> str:
        raw = self._raw(key, _REQUIRED if default is None else default)
        if not isinstance(raw, str):
            raise self.error(key, f"must be a string, got {raw!r}")
        if choices is not None and raw not in tuple(choices):
            raise self.error(key, f"must be one of {', '.join(choices)}; got {raw!r}")
        return raw

    def vector(self, key: str, n: int = 3, default: Any = None, *, positive: bool = False,
               nonneg: bool = False) -> np.ndarray:
        raw = self._raw(key, _REQUIRED if default is None else default)
        if not isinstance(raw, (list, tuple)) or len(raw) != n:
            raise self.error(key, f"must be a list of {n} numbers, got {raw!r}")
        import numpy as np

        return np.array([self._check_number(key, v, None, None, positive, nonneg) for v in raw])

    def matrix3(self, key: str, *, symmetric: bool = False, positive_definite: bool = False) -> np.ndarray:
        raw = self._raw(key, _REQUIRED)
        if (not isinstance(raw, list) or len(raw) != 3
                or any(not isinstance(row, list) or len(row) != 3 for row in raw)):
            raise self.error(key, f"must be a 3×3 matrix (three rows of three numbers), got {raw!r}")
        import numpy as np

        A = np.array([[self._check_number(key, v, None, None, False, False) for v in row] for row in raw])
        if symmetric and not np.allclose(A, A.T):
            raise self.error(key, "must be symmetric")
        if positive_definite and np.any(np.linalg.eigvalsh(0.5 * (A + A.T)) <= 0):
            raise self.error(key, "must be positive definite")
        return A

    def finish(self) -> None:
        """Reject keys nobody read: a misspelt key must not pass silently."""
        unknown = sorted(set(self._data) - self._used)
        if unknown:
            raise self.error(unknown[0], "is not a known key here" + (
                f" (also unknown: {', '.join(unknown[1:])})" if len(unknown) > 1 else ""))


_REQUIRED = object()
REQUIRED = _REQUIRED
"""Default meaning "this key must be present" (Table.raw)."""

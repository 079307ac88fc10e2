"""Strict reading of TOML tables: every key typed, every unknown key an error.

A :class:`Table` wraps one TOML table, hands out typed values and remembers which
keys were read; :meth:`Table.done` refuses any key nobody asked for. Errors are
:class:`~qdd_appliance.errors.ConfigError` (or a subclass) naming the file and
the dotted key, so a user sees exactly what to fix.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any, TypeVar

from ..errors import ConfigError

E = TypeVar("E", bound=ConfigError)
T = TypeVar("T")


def load_toml(path: Path, error: type[ConfigError] = ConfigError) -> dict[str, Any]:
    """Parse a TOML file; a missing or malformed file raises ``error`` naming it."""
    try:
        with path.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError as exc:
        raise error("file not found", source=str(path)) from exc
    except tomllib.TOMLDecodeError as exc:
        raise error(f"not valid TOML: {exc}", source=str(path)) from exc
    except UnicodeDecodeError as exc:  # tomllib decodes the bytes itself: TOML is UTF-8
        raise error(f"not valid TOML (not UTF-8): {exc}", source=str(path)) from exc
    except OSError as exc:
        raise error(f"cannot read: {exc}", source=str(path)) from exc


class Table:
    """A typed, strict view of one TOML table."""

    def __init__(
        self,
        data: Mapping[str, Any],
        *,
        source: str,
        prefix: str = "",
        error: type[ConfigError] = ConfigError,
    ) -> None:
        self._data = data
        self._source = source
        self._prefix = prefix
        self._error = error
        self._seen: set[str] = set()

    def key(self, name: str) -> str:
        return f"{self._prefix}.{name}" if self._prefix else name

    def fail(self, name: str, message: str) -> ConfigError:
        return self._error(message, source=self._source, key=self.key(name))

    def has(self, name: str) -> bool:
        return name in self._data

    def raw(self, name: str, default: Any) -> Any:
        """The value of ``name`` as stored (marked as read), ``default`` when absent: for
        readers of their own (lists of several types)."""
        return self._get(name, default)

    def _get(self, name: str, default: Any) -> Any:
        self._seen.add(name)
        if name in self._data:
            return self._data[name]
        if default is _REQUIRED:
            raise self.fail(name, "required key is missing")
        return default

    def table(self, name: str, *, optional: bool = False) -> Table:
        value = self._get(name, {} if optional else _REQUIRED)
        if not isinstance(value, Mapping):
            raise self.fail(name, f"must be a table, got {type(value).__name__}")
        return Table(value, source=self._source, prefix=self.key(name), error=self._error)

    def tables(self) -> dict[str, Table]:
        """All sub-tables, by name (marks them read)."""
        out: dict[str, Table] = {}
        for name in self._data:
            out[name] = self.table(name)
        return out

    def items(self) -> dict[str, Any]:
        """All raw items (marks them read)."""
        self._seen.update(self._data)
        return dict(self._data)

    def number(
        self,
        name: str,
        default: Any = None,
        *,
        min: float | None = None,
        max: float | None = None,
        positive: bool = False,
    ) -> float:
        value = self._get(name, _REQUIRED if default is None else default)
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.fail(name, f"must be a number, got {value!r}")
        v = float(value)
        if not math.isfinite(v):
            raise self.fail(name, f"must be finite, got {value!r}")
        if positive and v <= 0:
            raise self.fail(name, f"must be > 0, got {value!r}")
        if min is not None and v < min:
            raise self.fail(name, f"must be >= {min}, got {value!r}")
        if max is not None and v > max:
            raise self.fail(name, f"must be <= {max}, got {value!r}")
        return v

    def integer(
        self, name: str, default: Any = None, *, min: int | None = None, max: int | None = None
    ) -> int:
        value = self._get(name, _REQUIRED if default is None else default)
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.fail(name, f"must be an integer, got {value!r}")
        if min is not None and value < min:
            raise self.fail(name, f"must be >= {min}, got {value!r}")
        if max is not None and value > max:
            raise self.fail(name, f"must be <= {max}, got {value!r}")
        return value

    def boolean(self, name: str, default: Any = None) -> bool:
        value = self._get(name, _REQUIRED if default is None else default)
        if not isinstance(value, bool):
            raise self.fail(name, f"must be true or false, got {value!r}")
        return value

    def string(self, name: str, default: Any = None, *, choices: tuple[str, ...] = ()) -> str:
        value = self._get(name, _REQUIRED if default is None else default)
        if not isinstance(value, str):
            raise self.fail(name, f"must be a string, got {value!r}")
        if choices and value not in choices:
            raise self.fail(name, f"must be one of {', '.join(choices)}; got {value!r}")
        return value

    def int_list(self, name: str, *, min: int = 0, max: int = 255) -> tuple[int, ...]:
        value = self._get(name, _REQUIRED)
        if not isinstance(value, list) or not all(
            isinstance(v, int) and not isinstance(v, bool) and min <= v <= max for v in value
        ):
            raise self.fail(name, f"must be a list of integers {min}-{max}, got {value!r}")
        return tuple(value)

    def done(self) -> None:
        """Refuse any key that was never read: unknown keys are errors."""
        unknown = sorted(set(self._data) - self._seen)
        if unknown:
            raise self.fail(unknown[0], "unknown key" + (
                f" (also unknown: {', '.join(unknown[1:])})" if len(unknown) > 1 else ""))


_REQUIRED: Any = object()

"""Configuration layers: a TOML file, then environment variables, then ``--set`` options.

An override is text with an origin (``environment QDD_CONTROL_FORCE_N`` or
``--set``). It is put into the file's data at its dotted key and typed when the
schema reads it: the accessor that asks for the key (number, integer, boolean,
string) decides how the text is read, so ``QDD_CONTROL_FORCE_N=7.5`` is a float
and ``QDD_BUS_CHANNEL=can0`` a string. An error about an overridden key names the
override, not the file.

:class:`LayeredTable` is a :class:`~qdd_appliance.config.tomlread.Table` that collects
problems instead of raising at the first: a bad value is recorded and the default
stands in for it, so a parse reports every problem in one pass.
"""

from __future__ import annotations

import tomllib
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any, Literal, TypeVar

from ..errors import ConfigError
from .tomlread import Table

ENV_PREFIX = "QDD_"
#: Sections an environment variable can name, longest first (``sim.plant`` before ``sim``).
ENV_SECTIONS = ("sim.plant", "bus", "motor", "geometry", "control", "sim", "model", "ft300",
                "safety", "link")

Kind = Literal["number", "integer", "boolean", "string", "table"]
T = TypeVar("T")

_TRUE = ("true", "yes", "on", "1")
_FALSE = ("false", "no", "off", "0")


@dataclass(frozen=True, slots=True)
class Override:
    """One value from outside the file: the text, where it came from, and its dotted key."""

    key: str
    text: str
    origin: str  # "environment QDD_CONTROL_FORCE_N" or "--set"

    def typed(self, kind: Kind) -> Any:
        """The text read as ``kind``; the text itself when it does not read, so the
        schema's own check reports it (``must be a number, got 'abc'``)."""
        text = self.text.strip()
        try:
            if kind == "number":
                return float(text)
            if kind == "integer":
                return _integer(text)
            if kind == "boolean":
                low = text.lower()
                return True if low in _TRUE else False if low in _FALSE else self.text
            if kind == "string" and len(text) >= 2 and text[0] == text[-1] and text[0] in "\"'":
                return tomllib.loads(f"v = {text}")["v"]  # a TOML-quoted string
        except (ValueError, tomllib.TOMLDecodeError):
            return self.text
        return text


def _integer(text: str) -> int:
    """Decimal, or 0x / 0o / 0b prefixed (``0x68``); ``010`` reads as ten."""
    try:
        return int(text, 0)
    except ValueError:
        return int(text)


@dataclass(slots=True)
class Problems:
    """Every configuration problem found, in the order found, without repeats."""

    items: list[ConfigError] = field(default_factory=list)
    keys: set[str] = field(default_factory=set)

    def add(self, exc: ConfigError) -> None:
        if all(str(e) != str(exc) for e in self.items):
            self.items.append(exc)
            if exc.key:
                self.keys.add(exc.key)

    def any_of(self, *keys: str) -> bool:
        """A problem was recorded at one of ``keys`` (then a cross-check on it is moot)."""
        return any(k in self.keys for k in keys)

    def __len__(self) -> int:
        return len(self.items)


def env_overrides(env: Mapping[str, str]) -> list[Override]:
    """``QDD_<SECTION>_<KEY>=value`` for every section in :data:`ENV_SECTIONS`.

    Variables whose name does not continue with a section name (``QDD_PROFILE_DIR``)
    are not configuration and are left alone.
    """
    out: list[Override] = []
    for name in sorted(env):
        if not name.startswith(ENV_PREFIX):
            continue
        rest = name[len(ENV_PREFIX):]
        for section in ENV_SECTIONS:
            head = section.upper().replace(".", "_") + "_"
            if rest.startswith(head) and len(rest) > len(head):
                key = f"{section}.{rest[len(head):].lower()}"
                out.append(Override(key, env[name], f"environment {name}"))
                break
    return out


def set_overrides(items: Iterable[str], origin: str = "--set"
                  ) -> tuple[list[Override], list[ConfigError]]:
    """``section.key=value`` strings (the CLI's repeatable ``--set``)."""
    out: list[Override] = []
    errors: list[ConfigError] = []
    for item in items:
        key, sep, text = item.partition("=")
        key = key.strip()
        parts = key.split(".")
        if not sep or len(parts) < 2 or not all(parts):
            errors.append(ConfigError(f"expected SECTION.KEY=VALUE, got {item!r}", source=origin))
            continue
        out.append(Override(key, text, origin))
    return out, errors


def apply_overrides(data: Mapping[str, Any], overrides: Iterable[Override],
                    problems: Problems) -> dict[str, Any]:
    """A copy of ``data`` with each override at its dotted key (later ones win)."""
    root: dict[str, Any] = dict(data)
    for ov in overrides:
        *path, leaf = ov.key.split(".")
        node = root
        for i, part in enumerate(path):
            child = node.get(part, {})
            if not isinstance(child, Mapping):
                where = ".".join(path[: i + 1])
                problems.add(ConfigError(f"cannot set {ov.key}: {where} is not a table",
                                         source=ov.origin, key=ov.key))
                break
            node[part] = dict(child)  # copy on the way down: the file's data stays as read
            node = node[part]
        else:
            node[leaf] = ov
    return root


class LayeredTable(Table):
    """A strict table over file data with overrides in it; collects every problem."""

    def __init__(self, data: Mapping[str, Any], *, source: str, problems: Problems,
                 prefix: str = "", error: type[ConfigError] = ConfigError) -> None:
        super().__init__(data, source=source, prefix=prefix, error=error)
        self._raw = data
        self._problems = problems
        self._kind: Kind = "string"

    @property
    def problems(self) -> Problems:
        return self._problems

    def origin(self, dotted: str) -> Override | None:
        """The override at a key relative to this table (``control.force_n``), if any."""
        node: Any = self._raw
        for part in dotted.split("."):
            if isinstance(node, Override) or not isinstance(node, Mapping) or part not in node:
                return None
            node = node[part]
        return node if isinstance(node, Override) else None

    def fail(self, name: str, message: str) -> ConfigError:
        ov = self.origin(name)
        if ov is not None:
            return self._error(message, source=ov.origin, key=self.key(name))
        return super().fail(name, message)

    def report(self, name: str, message: str) -> None:
        """Record a problem at ``name`` (a cross-check) without raising."""
        self._problems.add(self.fail(name, message))

    def _get(self, name: str, default: Any) -> Any:
        value = super()._get(name, default)
        return value.typed(self._kind) if isinstance(value, Override) else value

    def _read(self, kind: Kind, fallback: T, read: Callable[[], T]) -> T:
        self._kind = kind
        try:
            return read()
        except ConfigError as exc:
            self._problems.add(exc)
            return fallback

    def table(self, name: str, *, optional: bool = False) -> LayeredTable:
        def read() -> Mapping[str, Any]:
            Table.table(self, name, optional=optional)  # the checks, and marks it read
            value = self._raw.get(name, {})
            return value if isinstance(value, Mapping) else {}

        empty: Mapping[str, Any] = {}
        data = self._read("table", empty, read)
        return LayeredTable(data, source=self._source, problems=self._problems,
                            prefix=self.key(name), error=self._error)

    def number(self, name: str, default: Any = None, *, min: float | None = None,
               max: float | None = None, positive: bool = False) -> float:
        return self._read("number", 0.0 if default is None else float(default),
                          lambda: Table.number(self, name, default, min=min, max=max,
                                               positive=positive))

    def integer(self, name: str, default: Any = None, *, min: int | None = None,
                max: int | None = None) -> int:
        return self._read("integer", 0 if default is None else int(default),
                          lambda: Table.integer(self, name, default, min=min, max=max))

    def boolean(self, name: str, default: Any = None) -> bool:
        return self._read("boolean", bool(default),
                          lambda: Table.boolean(self, name, default))

    def string(self, name: str, default: Any = None, *, choices: tuple[str, ...] = ()) -> str:
        fallback = default if isinstance(default, str) else (choices[0] if choices else "")
        return self._read("string", fallback,
                          lambda: Table.string(self, name, default, choices=choices))

    def done(self) -> None:
        """Every key nobody read is a problem of its own, named where it came from."""
        for name in sorted(set(self._raw) - self._seen):
            ov = _first_override(self._raw[name])
            if ov is not None:  # a whole unknown section made by an override
                self._problems.add(self._error("unknown key", source=ov.origin, key=ov.key))
            else:
                self._problems.add(self.fail(name, "unknown key"))


def _first_override(node: Any) -> Override | None:
    if isinstance(node, Override):
        return node
    if isinstance(node, Mapping):
        for value in node.values():
            found = _first_override(value)
            if found is not None:
                return found
    return None


__all__ = ["ENV_SECTIONS", "LayeredTable", "Override", "Problems", "apply_overrides",
           "env_overrides", "set_overrides"]
